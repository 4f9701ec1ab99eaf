"""Where one kspin iteration's time goes, by category, for PPO, DDPG or SAC.

Builds a run (``kspin.deep.run.Run``) of ``--seeds`` seeds with the given flags, runs
``--warmup`` iterations unmeasured, then ``--iterations`` iterations with timers around the
environment stepping (and MuJoCo's own ``mj_step`` inside it) and the torch profiler over
the whole iteration. Categories (seconds per iteration, and share of its wall time):

* ``env stepping: MuJoCo``: ``mujoco.mj_step`` and ``mj_rnePostConstraint`` (the physics);
* ``env stepping: Python``: the rest of ``EnvSet.step`` (Gymnasium's reward and observation
  code, resets, our bookkeeping);
* ``matmuls``: ``bmm``/``baddbmm``/``mm``/``addmm`` and their backward kernels;
* ``optimizer``: the fused Adam kernel and gradient clipping;
* ``data movement``: gathers, concatenations, copies, ``index*``, ``take_along_dim``;
* ``elementwise and reductions``: every other torch operator (activations, losses,
  norms, autograd bookkeeping kernels);
* ``Python and other``: the wall time no torch operator and no env step accounts for (the
  interpreter running the loop, numpy work such as the normalisers and the D2 buffer).

Operator times are the profiler's self CPU times on the calling thread (with
``torch_threads > 1`` an operator's time is its wall time while the pool works). The
profiler adds a few microseconds per operator; the unprofiled wall time of the same
iterations is printed beside, and the category shares are scaled to it.

    .venv/bin/python benchmarks/profile_iteration.py --algo ppo --seeds 20 --threads 1
    .venv/bin/python benchmarks/profile_iteration.py --algo ddpg --env HalfCheetah-v5 \
        --seeds 8 --threads 2 --iteration-steps 200
    .venv/bin/python benchmarks/profile_iteration.py --algo sac --preset sb3 \
        --env HalfCheetah-v5 --seeds 8 --threads 2 --iteration-steps 100
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from collections import defaultdict
from pathlib import Path
from typing import Any

import mujoco
from torch.profiler import ProfilerActivity, profile

from kspin.deep.envs import EnvSet
from kspin.deep.registry import algorithm_for
from kspin.deep.run import Run

MATMUL = ("bmm", "baddbmm", "mm", "addmm", "matmul", "linear")
OPTIM = ("_fused_adam", "_foreach", "lerp")
MOVE = ("take_along_dim", "gather", "index", "cat", "copy_", "clone", "contiguous", "stack",
        "to", "_to_copy", "empty_strided", "scatter", "narrow", "slice", "select",
        "as_strided", "reshape", "view", "transpose", "permute", "expand", "split", "unbind")


def category(op: str) -> str:
    name = op.removeprefix("aten::").removeprefix("autograd::engine::evaluate_function: ")
    base = name.split(".")[0].lstrip("_") if not name.startswith("_fused") else name
    if any(base == m or base.startswith(m + "_") for m in MATMUL) or "Mm" in name or "Bmm" in name:
        return "matmuls"
    if any(name.startswith(m) for m in OPTIM) or "Optimizer.step" in name:
        return "optimizer"
    if any(base == m.lstrip("_") for m in MOVE) or "Gather" in name or "Cat" in name:
        return "data movement"
    return "elementwise and reductions"


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--algo", default="ppo", help="kspin.deep algorithm (ppo, ddpg, sac)")
    p.add_argument("--env", default="Hopper-v5", help="Gymnasium id")
    p.add_argument("--seeds", type=int, default=8, help="seeds trained together (>= 1)")
    p.add_argument("--threads", type=int, default=1, help="torch_threads (>= 1)")
    p.add_argument("--iterations", type=int, default=1, help="profiled iterations (>= 1)")
    p.add_argument("--warmup", type=int, default=1, help="unprofiled iterations first (>= 0)")
    p.add_argument("--iteration-steps", type=int, default=0,
                   help="DDPG, SAC: env steps per iteration (its checkpoint_every unit; 0: default)")
    p.add_argument("--preset", default="paper", help="the algorithm's preset (PPO, DDPG: paper, cleanrl; SAC: sb3, cleanrl)")
    p.add_argument("--set", nargs="*", default=[], metavar="FIELD=VALUE",
                   help="config fields (JSON values), e.g. precision='\"bf16\"' lam=0.125")
    p.add_argument("--out", type=Path, default=None, help="also write the table as JSON")
    a = p.parse_args()
    for name, val, lo in (("--seeds", a.seeds, 1), ("--iterations", a.iterations, 1),
                          ("--threads", a.threads, 1), ("--warmup", a.warmup, 0)):
        if val < lo:
            raise SystemExit(f"{name}: got {val}, accepted: an int >= {lo}")
    try:
        cls = algorithm_for(a.algo).config_class
        fields: dict[str, Any] = {k: json.loads(v) for k, v in (s.split("=", 1) for s in a.set)}
    except (ValueError, json.JSONDecodeError) as exc:
        raise SystemExit(f"--algo / --set: {exc}; accepted: a kspin.deep algorithm and "
                         "FIELD=JSON_VALUE pairs") from None
    fields = {k: tuple(v) if isinstance(v, list) else v for k, v in fields.items()}
    if a.algo != "ppo" and a.iteration_steps:
        fields["steps_per_iteration"] = a.iteration_steps
    probe = cls.preset(a.preset, env_id=a.env, seeds=tuple(range(a.seeds)), total_steps=10**7, **fields)
    it_steps = probe.validate().iteration_steps
    total = it_steps * (a.warmup + a.iterations)
    if a.algo != "ppo":
        fields.setdefault("learning_starts", 1)
    cfg = cls.preset(a.preset, env_id=a.env, seeds=tuple(range(a.seeds)), total_steps=total, eval_episodes=0,
              quiet=True, torch_threads=a.threads, **fields).validate()

    env_t = [0.0]
    mj_t = [0.0]
    plain_step = EnvSet.step
    plain_mj_step, plain_rne = mujoco.mj_step, mujoco.mj_rnePostConstraint

    def step(self, actions):  # noqa: ANN001, ANN202
        t0 = time.perf_counter()
        out = plain_step(self, actions)
        env_t[0] += time.perf_counter() - t0
        return out

    def mj_step(*args, **kw):  # noqa: ANN002, ANN003, ANN202
        t0 = time.perf_counter()
        out = plain_mj_step(*args, **kw)
        mj_t[0] += time.perf_counter() - t0
        return out

    def rne(*args, **kw):  # noqa: ANN002, ANN003, ANN202
        t0 = time.perf_counter()
        out = plain_rne(*args, **kw)
        mj_t[0] += time.perf_counter() - t0
        return out

    EnvSet.step = step  # type: ignore[method-assign]
    mujoco.mj_step, mujoco.mj_rnePostConstraint = mj_step, rne
    try:
        with tempfile.TemporaryDirectory() as tmp:
            run = Run(cfg.resolved(tmp), Path(tmp))
            for _ in range(a.warmup):
                run.step()
            # unprofiled wall time of the measured iterations: run them on a copy of the state
            # (an off-policy run's replay files written first, as before a checkpoint)
            run.algo.before_checkpoint(False)
            state = run.state_dict()
            env_t[0] = mj_t[0] = 0.0
            t0 = time.perf_counter()
            for _ in range(a.iterations):
                run.step()
            wall_plain = time.perf_counter() - t0
            env_plain, mj_plain = env_t[0], mj_t[0]
            replay = getattr(run.algo, "replay", None)
            if replay is not None:  # its files were created by this run: reloading is safe
                replay.created = []
            run.load_state_dict(state)
            env_t[0] = mj_t[0] = 0.0
            with profile(activities=[ProfilerActivity.CPU]) as prof:
                t0 = time.perf_counter()
                for _ in range(a.iterations):
                    run.step()
                wall_prof = time.perf_counter() - t0
            run.close()
    finally:
        EnvSet.step = plain_step  # type: ignore[method-assign]
        mujoco.mj_step, mujoco.mj_rnePostConstraint = plain_mj_step, plain_rne

    cats: dict[str, float] = defaultdict(float)
    top: dict[str, float] = defaultdict(float)
    for ev in prof.key_averages():
        if ev.key.startswith("ProfilerStep") or ev.key.startswith("Optimizer.zero_grad"):
            continue
        self_s = ev.self_cpu_time_total / 1e6
        if ev.key.startswith("Optimizer.step"):
            continue  # its kernels are counted themselves
        cats[category(ev.key)] += self_s
        top[ev.key] += self_s
    n = a.iterations
    rows = {
        "env stepping: MuJoCo": mj_t[0],
        "env stepping: Python": env_t[0] - mj_t[0],
        **{k: cats[k] for k in ("matmuls", "optimizer", "data movement",
                                "elementwise and reductions")},
    }
    rows["Python and other"] = max(0.0, wall_prof - sum(rows.values()))
    scale = wall_plain / wall_prof
    print(f"# {a.algo} --preset {a.preset} {a.env}, {a.seeds} seeds, torch_threads={a.threads}, "
          f"{it_steps} env steps per seed per iteration, {n} iteration(s) after {a.warmup} "
          f"warm-up; fields {fields}")
    print(f"# unprofiled: {wall_plain / n:.3f} s per iteration "
          f"({it_steps * a.seeds * n / wall_plain:.0f} env steps/s; env stepping "
          f"{env_plain / n:.3f} s, MuJoCo {mj_plain / n:.3f} s); profiled: {wall_prof / n:.3f} s")
    print("| category | s per iteration (profiled) | share | s per iteration (scaled to "
          "unprofiled) |")
    print("|---|---:|---:|---:|")
    for k, v in rows.items():
        print(f"| {k} | {v / n:.3f} | {v / wall_prof:.1%} | {v * scale / n:.3f} |")
    print("\ntop operators (self CPU s per iteration):")
    for k, v in sorted(top.items(), key=lambda kv: -kv[1])[:15]:
        print(f"  {v / n:8.3f}  {k}  [{category(k)}]")
    if a.out is not None:
        a.out.write_text(json.dumps({
            "algo": a.algo, "preset": a.preset, "env": a.env, "seeds": a.seeds, "threads": a.threads,
            "fields": fields, "iteration_steps": it_steps, "iterations": n,
            "wall_s_per_iteration": wall_plain / n, "profiled_s_per_iteration": wall_prof / n,
            "env_steps_per_s": it_steps * a.seeds * n / wall_plain,
            "categories_s_per_iteration_profiled": {k: v / n for k, v in rows.items()},
        }, indent=1) + "\n")


if __name__ == "__main__":
    main()
