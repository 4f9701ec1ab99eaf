"""Time one PPO update (``kspin.deep.ppo_update.ppo_update``) on synthetic data, per seed.

The paper preset's sizes (Hopper-v5: 11 observations, 3 actions; 3 x 256 tanh actor and
critic; 2048 samples per seed, minibatches of 32, 10 epochs; fused Adam), one thread,
``S`` seeds in one process. Two questions:

- How does the cost of one seed's update depend on how many seeds share the process? (It
  decides how many seeds a seed group should hold.) ``--seeds 1 2 5 10 20``.
- Is this checkout's update loop faster than the one at git revision ``--against REV``, and
  does it compute the same parameters and statistics bit for bit? The revision's ``ppo_update.py`` and
  ``networks.py`` are read with ``git show`` into a temporary package and timed in the same
  process, interleaved, on the same data and initial weights.

Run it with the project's background runs paused::

    .venv/bin/python benchmarks/bench_update_loop.py \\
        --seeds 10 20 --lam 0 0.125 --against 2f5d6c4 --out docs/results/update_loop.json
"""

from __future__ import annotations

import argparse
import importlib.util
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from types import ModuleType

import numpy as np
import torch

import kspin.deep.ppo_update as current
from kspin.deep.checkpoint import atomic_write_json
from kspin.deep.d2_buffer import HBatch
from kspin.deep.networks import StackedActorCritic

OBS, ACT, N, MB, K, B_PRIME = 11, 3, 2048, 32, 16, 2
ROOT = Path(__file__).resolve().parents[1]


def _load_revision(rev: str, where: Path) -> ModuleType:
    """``kspin/deep/ppo_update.py`` of ``rev``, importing ``networks.py`` of ``rev``."""
    pkg = where / "kspin_ref"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    for name in ("ppo_update", "networks"):
        src = subprocess.run(["git", "-C", str(ROOT), "show", f"{rev}:kspin/deep/{name}.py"],
                             check=True, capture_output=True, text=True).stdout
        if name == "ppo_update":
            if "from kspin.deep.networks import" not in src:
                raise SystemExit(f"--against {rev}: its ppo_update.py does not import "
                                 "kspin.deep.networks; cannot load it beside this checkout's")
            src = src.replace("from kspin.deep.networks import", "from kspin_ref.networks import")
        (pkg / f"{name}.py").write_text(src)
    sys.path.insert(0, str(where))
    spec = importlib.util.find_spec("kspin_ref.ppo_update")
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _workload(n_seeds: int, epochs: int, lam: float, batch_cls: type) -> tuple:
    g = torch.Generator().manual_seed(0)
    batch = batch_cls(torch.randn(n_seeds, N, OBS, generator=g),
                      torch.randn(n_seeds, N, ACT, generator=g),
                      -3 * torch.rand(n_seeds, N, generator=g),
                      *(torch.randn(n_seeds, N, generator=g) for _ in range(3)))
    rng = np.random.default_rng(0)
    perms = np.stack([np.stack([rng.permutation(N) for _ in range(n_seeds)])
                      for _ in range(epochs)])
    m = epochs * N // MB
    hb = HBatch(torch.randn(n_seeds, m, B_PRIME * K, OBS, generator=g),
                torch.randn(n_seeds, m, B_PRIME * K, ACT, generator=g),
                torch.rand(n_seeds, m, B_PRIME, K, generator=g), torch.ones(n_seeds),
                0.99) if lam > 0 else None
    return batch, perms, hb


def _run(mod: ModuleType, n_seeds: int, epochs: int, lam: float) -> tuple[float, torch.Tensor]:
    """Seconds of one update, and the parameters after it and its statistics, flattened."""
    batch, perms, hb = _workload(n_seeds, epochs, lam, mod.RolloutBatch)
    model = StackedActorCritic(n_seeds, OBS, ACT, (256, 256, 256), "tanh", list(range(n_seeds)))
    opt = torch.optim.Adam(model.parameters(), lr=3e-4, eps=1e-5, fused=True)
    t = time.perf_counter()
    stats = mod.ppo_update(model, opt, batch, perms, MB, 0.2, True, 0.0, 0.5, 0.5, True, lam, hb)
    elapsed = time.perf_counter() - t
    return elapsed, torch.cat([p.detach().flatten() for p in model.parameters()]
                              + [stats[k] for k in sorted(stats)])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 5, 10, 20])
    ap.add_argument("--epochs", type=int, default=10, help="update epochs (paper preset: 10)")
    ap.add_argument("--lam", type=float, nargs="+", default=[0.0],
                    help="H-term temperatures to time (> 0: two random D2 windows per minibatch)")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--against", default=None, metavar="REV",
                    help="also time the update loop of this git revision, interleaved")
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args()
    for name, vals, lo in (("--seeds", args.seeds, 1), ("--epochs", [args.epochs], 1),
                           ("--repeats", [args.repeats], 1)):
        if min(vals) < lo:
            ap.error(f"{name} must be >= {lo}, got {min(vals)}")
    if min(args.lam) < 0:
        ap.error(f"--lam must be >= 0, got {min(args.lam)}")
    torch.set_num_threads(1)
    tmp = tempfile.TemporaryDirectory()
    mods = {"current": current}
    if args.against is not None:
        mods["against"] = _load_revision(args.against, Path(tmp.name))
    out: dict[str, object] = {
        "time_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "torch": torch.__version__, "machine": platform.processor() or platform.machine(),
        "threads": 1, "epochs": args.epochs, "against": args.against, "results": {}}
    for lam in args.lam:
        for s in args.seeds:
            times: dict[str, list[float]] = {k: [] for k in mods}
            params: dict[str, list[torch.Tensor]] = {k: [] for k in mods}
            for mod in mods.values():  # warm-up: allocator, oneDNN kernels
                _run(mod, s, 1, lam)
            for rep in range(args.repeats):  # the order alternates: neither always runs first
                order = list(mods.items())
                for key, mod in order if rep % 2 == 0 else order[::-1]:
                    t, p = _run(mod, s, args.epochs, lam)
                    times[key].append(t)
                    params[key].append(p)
            row: dict[str, object] = {
                "seeds": s, "lam": lam, "seconds": times,
                "seconds_per_seed": {k: [t / s for t in v] for k, v in times.items()}}
            line = (f"lam={lam:g} {s:2d} seeds: s per seed per update "
                    + ", ".join(f"{t / s:.3f}" for t in times["current"]))
            if "against" in mods:
                ratio = float(np.median(times["against"]) / np.median(times["current"]))
                same = all(torch.equal(a, b) for a, b in
                           zip(params["against"], params["current"], strict=True))
                row.update(against_over_current=ratio, identical_parameters_and_stats=same)
                line += (f"; {args.against} / current {ratio:.3f}, identical parameters and "
                         f"stats {same}")
            out["results"][f"lam{lam:g}_{s}seeds"] = row  # type: ignore[index]
            print(line, flush=True)
    if args.out is not None:
        atomic_write_json(args.out, out)


if __name__ == "__main__":
    main()
