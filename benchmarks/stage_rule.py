"""What the rules that pick a later stage's H-term arm from an earlier stage share
(``paper_preset/pick_p2.py``, P1 -> P2 for PPO; ``sac/pick_s2.py``, S1 -> S2 for SAC): the
stage's finished points read as data (each point's ``config.json`` and ``eval.json``), the
eligibility test against the baseline's mean, the smallest std with its rounded tie, the
printed report and the spec written atomically and parsed back. Each rule keeps its own
decision (its tie-break, what happens when no arm is eligible) and its own spec text.
"""

from __future__ import annotations

import argparse
import statistics
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from kspin.deep.checkpoint import atomic_write_text
from kspin.deep.results import RunRecord, algo_of, find_runs, lam_of
from kspin.deep.stats import seed_means
from kspin.deep.sweep_spec import parse_spec

H_KEYS = ("lam", "h_reward_norm", "h_gamma", "k")
"""The H settings a later stage carries unchanged."""
STD_DIGITS = 1
"""Stds equal once rounded to this many decimals are a tie."""


@dataclass(frozen=True)
class Arm:
    """One finished point: its name (the point's directory), config and per-seed means."""

    name: str
    config: dict[str, Any]
    seed_means: list[float]

    @property
    def mean(self) -> float:
        return statistics.fmean(self.seed_means)

    @property
    def std(self) -> float:
        return statistics.stdev(self.seed_means)

    def h_settings(self) -> dict[str, Any]:
        """The arm's :data:`H_KEYS` that are set."""
        return {k: self.config[k] for k in H_KEYS if self.config.get(k) is not None}


@dataclass(frozen=True)
class Decision:
    """A rule's outcome: ``picked`` (an arm's name, or None: the next stage is not run) and
    why; ``base`` is the stage's plain point (PPO or SAC)."""

    base: Arm
    candidates: list[Arm]
    eligible: list[str]
    picked: str | None
    reason: str

    @property
    def arm(self) -> Arm:
        """The picked arm (a decision that picked one)."""
        return next(a for a in self.candidates if a.name == self.picked)


def _arm(rec: RunRecord, stage: str) -> Arm:
    assert rec.eval is not None
    try:
        seeds, means = seed_means(rec.eval)  # each seed's mean of its test returns
    except ValueError as exc:
        raise ValueError(f"{stage}: {rec.path / 'eval.json'}: {exc}") from None
    if sorted(seeds) != sorted(rec.seeds) or len(seeds) < 2:
        raise ValueError(f"{stage}: got {rec.path / 'eval.json'} with seeds {seeds}, accepted: "
                         f"the run's seeds {list(rec.seeds)}, at least 2")
    return Arm(rec.path.name, dict(rec.config), [float(m) for m in means])


def read_stage(paths: Sequence[Path], algo: str, stage: str, names: tuple[str, str]
               ) -> tuple[Arm, list[Arm]]:
    """The stage's plain ``algo`` point (lam = 0) and its H-term points (lam > 0), every one
    finished and on the same seeds; ``ValueError`` starting with ``stage`` otherwise.
    ``names``: the plain and the H-term arm as the messages call them ("PPO", "PPO+H")."""
    recs = find_runs(list(paths))
    unfinished = [str(r.path) for r in recs if not r.finished]
    if unfinished:
        raise ValueError(f"{stage}: got unfinished points {unfinished}, accepted: every "
                         f"{stage.upper()} point finished (the rule reads all of them)")
    base = [r for r in recs if algo_of(r.config) == algo and lam_of(r.config) == 0.0]
    h = [r for r in recs if algo_of(r.config) == algo and lam_of(r.config) > 0.0]
    if len(base) != 1 or not h:
        raise ValueError(f"{stage}: got {len(base)} {names[0]} and {len(h)} {names[1]} points "
                         f"under {[str(p) for p in paths]}, accepted: one {names[0]} point "
                         f"and at least one {names[1]} point")
    seeds = {tuple(r.seeds) for r in (*base, *h)}
    if len(seeds) != 1:
        raise ValueError(f"{stage}: got points on different seeds {sorted(seeds)}, accepted: "
                         "every point on the same seeds")
    return _arm(base[0], stage), [_arm(r, stage) for r in h]


def eligible_arms(base: Arm, candidates: Sequence[Arm], tolerance: float) -> list[Arm]:
    """The candidates whose mean is at least ``tolerance`` times the base's."""
    return [a for a in candidates if a.mean >= tolerance * base.mean]


def smallest_std(arms: Sequence[Arm], tie_break: Callable[[list[Arm]], Arm]
                 ) -> tuple[Arm, bool]:
    """The arm with the smallest std over seeds, and whether that was a tie (stds equal once
    rounded to :data:`STD_DIGITS` decimals), which ``tie_break`` settles among the tied."""
    best = min(round(a.std, STD_DIGITS) for a in arms)
    tied = [a for a in arms if round(a.std, STD_DIGITS) == best]
    return (tie_break(tied), True) if len(tied) > 1 else (tied[0], False)


def smallest_std_decision(base: Arm, candidates: list[Arm], eligible: list[Arm],
                          tie_break: Callable[[list[Arm]], Arm], tie_words: str) -> Decision:
    """The decision that picks the eligible arm with the smallest std (:func:`smallest_std`),
    its reason naming the eligible arms, the winner's std and, on a tie, ``tie_words``."""
    pick, tie = smallest_std(eligible, tie_break)
    why = (f"eligible: {', '.join(a.name for a in eligible)}; the smallest std over seeds is "
           f"{pick.name}'s {pick.std:.1f}"
           + (f" (a tie once rounded to {10.0 ** -STD_DIGITS:g}, {tie_words})" if tie else ""))
    return Decision(base, candidates, [a.name for a in eligible], pick.name, why)


def report(d: Decision, base_name: str, tolerance: float) -> str:
    """Each arm's mean and std against ``tolerance`` of the base's mean, then the decision."""
    b = d.base
    out = [f"{base_name} ({b.name}): {b.mean:.1f} ± {b.std:.1f} over {len(b.seed_means)} seeds; "
           f"{tolerance:.0%} of its mean: {tolerance * b.mean:.1f}"]
    for a in d.candidates:
        out.append(f"{a.name}: {a.mean:.1f} ± {a.std:.1f} ({a.mean / b.mean:.1%} of "
                   f"{base_name}'s mean): {'eligible' if a.name in d.eligible else 'not eligible'}")
    out.append(f"decision: {d.picked or 'none'}; {d.reason}")
    return "\n".join(out)


def spec_archive(spec_path: Path, stage: str) -> tuple[Path, list[str]]:
    """The archive of a stage's spec and the names of its points, each archived there
    (``ValueError`` naming the points that are not)."""
    spec = parse_spec(spec_path)
    if spec.archive is None:
        raise ValueError(f"spec: got {spec_path}, accepted: a spec with an archive")
    names = [pt.name for pt in spec.points]
    missing = [n for n in names if not (spec.archive / n / "eval.json").is_file()]
    if missing:
        raise ValueError(f"{stage}: got points {missing} not finished and archived in "
                         f"{spec.archive}, accepted: every point of {spec_path.name} archived "
                         "(python -m kspin.deep.sweep SPEC --archive)")
    return spec.archive, names


def toml_value(v: Any) -> str:
    """A float, int or string setting as TOML (floats by repr, so they read back equal)."""
    if isinstance(v, bool):
        return "true" if v else "false"
    return repr(v) if isinstance(v, (int, float)) else f'"{v}"'


def spec_text(d: Decision, comments: Sequence[str], stage_dir: str, base: Sequence[str],
              base_arm: str) -> str:
    """A later stage's sweep spec (TOML text) for ``d``'s picked arm: ``comments`` (each a
    ``#`` line), its run directory ``runs/<stage_dir>`` and archive
    ``docs/results/<stage_dir>`` (with the policies), the earlier stage's seeds, the
    ``[base]`` lines, then two arms: ``base_arm`` at lam = 0 and the picked arm with its H
    settings (``k`` excepted, which ``base`` sets) unchanged."""
    h = {k: v for k, v in d.arm.h_settings().items() if k != "k"}
    return "\n".join([
        *(f"# {c}" for c in comments),
        f'out = "runs/{stage_dir}"',
        f'archive = "docs/results/{stage_dir}"',
        "archive_policies = true",
        f"seeds = [{', '.join(str(int(s)) for s in d.base.config['seeds'])}]",
        "",
        "[base]",
        *base,
        "",
        "[[arms]]",
        f'name = "{base_arm}"',
        "lam = 0.0",
        "",
        "[[arms]]",
        f'name = "{d.arm.name}"',
        *(f"{k} = {toml_value(v)}" for k, v in h.items()),
    ]) + "\n"


def write_spec(path: Path, text: str) -> int:
    """Write a sweep spec atomically and parse it back (what the sweep will read); its
    number of points."""
    atomic_write_text(path, text)
    return len(parse_spec(path).points)


def cli(argv: list[str] | None, *, description: str, stage: str, next_stage: str,
        default_spec: Path, read: Callable[[list[Path]], tuple[Arm, list[Arm]]],
        decide: Callable[[Arm, list[Arm]], Decision], base_name: str, tolerance: float,
        spec_of: Callable[[Decision, Path], str | None]) -> int:
    """A rule's command line: read ``stage``'s points (the directories given, or
    ``--spec``'s archive), print the report, and with ``--write-spec FILE`` write
    ``next_stage``'s spec (``spec_of(decision, spec)``; ``None``: not run, nothing written).
    Exit status 0 with a decision, 2 on bad input (the message on stderr)."""
    s, n = stage.upper(), next_stage.upper()
    p = argparse.ArgumentParser(description=description)
    p.add_argument(stage, nargs="*", type=Path,
                   help=f"{s}'s archive (or sweep) directories (default: --spec's archive)")
    p.add_argument("--spec", type=Path, default=default_spec, help=f"{s}'s sweep spec")
    p.add_argument("--write-spec", type=Path, default=None, metavar="FILE",
                   help=f"write {n}'s sweep spec here (when {n} is run)")
    a = p.parse_args(argv)
    try:
        d = decide(*read(getattr(a, stage) or [spec_archive(a.spec, stage)[0]]))
        text = spec_of(d, a.spec) if a.write_spec is not None else None
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(report(d, base_name, tolerance))
    if a.write_spec is not None and text is not None:
        print(f"wrote {a.write_spec}: {write_spec(a.write_spec, text)} points")
    return 0
