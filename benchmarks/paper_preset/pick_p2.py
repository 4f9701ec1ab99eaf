#!/usr/bin/env python3
"""The rule that picks stage P2's PPO+H arm from stage P1, as code (the rule's text:
benchmarks/paper_preset/README.md, "The rule that picks P2's PPO+H arm", written before P1
ran):

    python benchmarks/paper_preset/pick_p2.py \\
        [--write-spec benchmarks/paper_preset/p2_halfcheetah.toml]

Reads P1's finished points from the archive of ``--spec`` (default
``benchmarks/paper_preset/p1_hopper.toml``; every point of it must be there, finished), or
from the directories given instead (each point's ``config.json`` and ``eval.json``, as data), prints
per PPO+H arm its mean over seeds (of each seed's mean test return) against 95% of PPO's and
its std over seeds (ddof 1), then the decision:

1. an arm is eligible if its mean is at least 95% of PPO's;
2. among the eligible arms the smallest std wins; a tie (equal once rounded to 0.1) goes to
   lam = 2^-3, Table 6's value;
3. no eligible arm: P2 is not run.

With ``--write-spec FILE`` and a picked arm, writes P2's sweep spec (HalfCheetah-v5, the
seeds and settings of P1, PPO and the picked arm with its H settings unchanged) and checks
that it parses. Exit status 0 with a decision (an arm, or "P2 is not run"; no spec is
written then), 2 on bad input (no PPO point, an unfinished point, points on other seeds).
"""

from __future__ import annotations

import argparse
import math
import statistics
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from kspin.deep.checkpoint import atomic_write_text
from kspin.deep.results import RunRecord, algo_of, find_runs, lam_of
from kspin.deep.stats import seed_means
from kspin.deep.sweep_spec import parse_spec

TOLERANCE = 0.95
"""An arm is eligible if its mean is at least this share of PPO's."""
TIE_LAM = 2.0 ** -3
"""A tie goes to Table 6's lam."""
P2_ENV = "HalfCheetah-v5"
H_KEYS = ("lam", "h_reward_norm", "h_gamma", "k")
"""The H settings P2 carries unchanged."""


@dataclass(frozen=True)
class Arm:
    """One P1 point: its name (the point's directory), config and per-seed means."""

    name: str
    config: dict[str, Any]
    seed_means: list[float]

    @property
    def mean(self) -> float:
        return statistics.fmean(self.seed_means)

    @property
    def std(self) -> float:
        return statistics.stdev(self.seed_means)


@dataclass(frozen=True)
class Decision:
    """The rule's outcome: ``picked`` (an arm's name, or None: P2 is not run) and why."""

    ppo: Arm
    candidates: list[Arm]
    eligible: list[str]
    picked: str | None
    reason: str


def _arm(rec: RunRecord) -> Arm:
    assert rec.eval is not None
    try:
        seeds, means = seed_means(rec.eval)  # each seed's mean of its test returns
    except ValueError as exc:
        raise ValueError(f"p1: {rec.path / 'eval.json'}: {exc}") from None
    if sorted(seeds) != sorted(rec.seeds) or len(seeds) < 2:
        raise ValueError(f"p1: got {rec.path / 'eval.json'} with seeds {seeds}, accepted: "
                         f"the run's seeds {list(rec.seeds)}, at least 2")
    return Arm(rec.path.name, dict(rec.config), [float(m) for m in means])


def read_p1(paths: list[Path]) -> tuple[Arm, list[Arm]]:
    """P1's PPO point and its PPO+H points, every one finished and on the same seeds."""
    recs = find_runs(paths)
    unfinished = [str(r.path) for r in recs if not r.finished]
    if unfinished:
        raise ValueError(f"p1: got unfinished points {unfinished}, accepted: every P1 point "
                         "finished (the rule reads all of them)")
    ppo = [r for r in recs if algo_of(r.config) == "ppo" and lam_of(r.config) == 0.0]
    pph = [r for r in recs if algo_of(r.config) == "ppo" and lam_of(r.config) > 0.0]
    if len(ppo) != 1 or not pph:
        raise ValueError(f"p1: got {len(ppo)} PPO and {len(pph)} PPO+H points under "
                         f"{[str(p) for p in paths]}, accepted: one PPO point and at least "
                         "one PPO+H point")
    seeds = {tuple(r.seeds) for r in (*ppo, *pph)}
    if len(seeds) != 1:
        raise ValueError(f"p1: got points on different seeds {sorted(seeds)}, accepted: "
                         "every point on the same seeds")
    return _arm(ppo[0]), [_arm(r) for r in pph]


def decide(ppo: Arm, candidates: list[Arm]) -> Decision:
    """The rule (module docstring) on P1's arms."""
    eligible = [a for a in candidates if a.mean >= TOLERANCE * ppo.mean]
    if not eligible:
        return Decision(ppo, candidates, [], None,
                        f"no PPO+H arm has a mean of at least {TOLERANCE:.0%} of PPO's "
                        f"{ppo.mean:.1f} (i.e. {TOLERANCE * ppo.mean:.1f}): P2 is not run")
    best = min(round(a.std, 1) for a in eligible)
    tied = [a for a in eligible if round(a.std, 1) == best]
    pick = next((a for a in tied if math.isclose(lam_of(a.config), TIE_LAM)), None) \
        if len(tied) > 1 else None
    pick = pick or min(tied, key=lambda a: a.std)
    why = (f"eligible: {', '.join(a.name for a in eligible)}; the smallest std over seeds is "
           f"{pick.name}'s {pick.std:.1f}"
           + (" (a tie once rounded to 0.1, to lam = 2^-3)" if len(tied) > 1 else ""))
    return Decision(ppo, candidates, [a.name for a in eligible], pick.name, why)


def p2_spec(decision: Decision) -> str:
    """P2's sweep spec for a decision with a picked arm (TOML text)."""
    assert decision.picked is not None
    arm = next(a for a in decision.candidates if a.name == decision.picked)
    c, seeds = arm.config, decision.ppo.config["seeds"]
    h = {k: c[k] for k in H_KEYS if k in c and c[k] is not None}
    lines = [
        "# Table 2 in the paper's own PPO settings, stage P2: HalfCheetah-v5, PPO and the PPO+H",
        "# arm that the rule of benchmarks/paper_preset/README.md picked from P1, its H settings",
        f"# unchanged ({decision.reason}). Written by benchmarks/paper_preset/pick_p2.py.",
        "#   python -m kspin.deep.sweep benchmarks/paper_preset/p2_halfcheetah.toml --jobs 1",
        'out = "runs/paper_preset/p2_halfcheetah"',
        'archive = "docs/results/paper_preset/p2_halfcheetah"',
        "archive_policies = true",
        f"seeds = [{', '.join(str(int(s)) for s in seeds)}]",
        "",
        "[base]",
        "seed_groups = 2",
        'preset = "paper"',
        f'env = "{P2_ENV}"',
        f"total_steps = {int(c['total_steps'])}",
        f"eval_episodes = {int(c['eval_episodes'])}",
        f"k = {int(h.pop('k', 16))}",
        "checkpoint_every = 10",
        "",
        "[[arms]]",
        'name = "ppo"',
        "lam = 0.0",
        "",
        "[[arms]]",
        f'name = "{arm.name}"',
        *(f"{k} = {v!r}" if isinstance(v, float) else f'{k} = "{v}"' for k, v in h.items()),
    ]
    return "\n".join(lines) + "\n"


def report(d: Decision) -> str:
    out = [f"PPO ({d.ppo.name}): {d.ppo.mean:.1f} ± {d.ppo.std:.1f} over "
           f"{len(d.ppo.seed_means)} seeds; {TOLERANCE:.0%} of its mean: "
           f"{TOLERANCE * d.ppo.mean:.1f}"]
    for a in d.candidates:
        out.append(f"{a.name}: {a.mean:.1f} ± {a.std:.1f} ({a.mean / d.ppo.mean:.1%} of PPO's "
                   f"mean): {'eligible' if a.name in d.eligible else 'not eligible'}")
    out.append(f"decision: {d.picked or 'none'}; {d.reason}")
    return "\n".join(out)


P1_SPEC = Path(__file__).resolve().parent / "p1_hopper.toml"


def spec_archive(spec_path: Path) -> tuple[Path, list[str]]:
    """The archive of P1's spec and the names of its points, each archived there."""
    spec = parse_spec(spec_path)
    if spec.archive is None:
        raise ValueError(f"spec: got {spec_path}, accepted: a spec with an archive")
    names = [pt.name for pt in spec.points]
    missing = [n for n in names if not (spec.archive / n / "eval.json").is_file()]
    if missing:
        raise ValueError(f"p1: got points {missing} not finished and archived in "
                         f"{spec.archive}, accepted: every point of {spec_path.name} archived "
                         "(python -m kspin.deep.sweep SPEC --archive)")
    return spec.archive, names


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("p1", nargs="*", type=Path,
                   help="P1's archive (or sweep) directories (default: --spec's archive)")
    p.add_argument("--spec", type=Path, default=P1_SPEC, help="P1's sweep spec")
    p.add_argument("--write-spec", type=Path, default=None, metavar="FILE",
                   help="write P2's sweep spec here when an arm is picked")
    a = p.parse_args(argv)
    try:
        paths = a.p1 or [spec_archive(a.spec)[0]]
        d = decide(*read_p1(paths))
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(report(d))
    if a.write_spec is not None and d.picked is not None:
        atomic_write_text(a.write_spec, p2_spec(d))
        spec = parse_spec(a.write_spec)  # what the sweep will read
        print(f"wrote {a.write_spec}: {len(spec.points)} points")
    return 0


if __name__ == "__main__":
    sys.exit(main())
