#!/usr/bin/env python3
"""The rule that picks stage S2's SAC+H arm from stage S1, as code (the rule's text:
benchmarks/sac/README.md, "The rule that picks S2's SAC+H arm", written before any SAC+H
point trained):

    python benchmarks/sac/pick_s2.py [--write-spec benchmarks/sac/s2_hopper.toml]

Reads S1's finished points from the archive of ``--spec`` (default
``benchmarks/sac/s1_halfcheetah.toml``; every point of it must be there, finished), or from
the directories given instead (each point's ``config.json`` and ``eval.json``, as data),
prints per SAC+H arm its mean over seeds (of each seed's mean test return) against 95% of
SAC's and its std over seeds (ddof 1), then the decision:

1. an arm is eligible if its mean is at least 95% of SAC's;
2. among the eligible arms the smallest std wins; a tie (equal once rounded to 0.1) goes to
   the smaller lam (the smaller change to SAC);
3. no eligible arm: the arm with the highest mean goes on, and the decision says that on
   HalfCheetah no lam of the grid kept SAC's return (S2 runs either way);
4. S2 carries the arm's H settings (lam, h_reward_norm, h_gamma, k) unchanged.

With ``--write-spec FILE``, writes S2's sweep spec (Hopper-v5, S1's seeds, steps, test
episodes, seed groups and preset; SAC and the picked arm) and checks that it parses. Exit
status 0 with a decision, 2 on bad input (no SAC point, an unfinished point, points on other
seeds).
"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # benchmarks/: stage_rule
import stage_rule as rule  # noqa: E402
from stage_rule import Arm, Decision  # noqa: E402

from kspin.deep.results import lam_of  # noqa: E402

TOLERANCE = 0.95
"""An arm is eligible if its mean is at least this share of SAC's."""
S2_ENV = "Hopper-v5"
S1_SPEC = Path(__file__).resolve().parent / "s1_halfcheetah.toml"
BASE_KEYS = ("seed_groups", "total_steps", "eval_episodes", "checkpoint_every")
"""S1's run settings S2 keeps (with its seeds and preset)."""


def read_s1(paths: list[Path]) -> tuple[Arm, list[Arm]]:
    """S1's SAC point and its SAC+H points, every one finished and on the same seeds."""
    return rule.read_stage(paths, "sac", "s1", ("SAC", "SAC+H"))


def decide(sac: Arm, candidates: list[Arm]) -> Decision:
    """The rule (module docstring) on S1's arms; it always picks an arm."""
    eligible = rule.eligible_arms(sac, candidates, TOLERANCE)
    if not eligible:
        best = max(candidates, key=lambda a: a.mean)
        return Decision(sac, candidates, [], best.name,
                        f"no SAC+H arm has a mean of at least {TOLERANCE:.0%} of SAC's "
                        f"{sac.mean:.1f} (i.e. {TOLERANCE * sac.mean:.1f}): on HalfCheetah no "
                        f"lam of the grid kept SAC's return; the highest mean, {best.name}'s "
                        f"{best.mean:.1f}, goes on to S2")
    return rule.smallest_std_decision(sac, candidates, eligible,
                                      lambda tied: min(tied, key=lambda a: lam_of(a.config)),
                                      "to the smaller lam")


def s2_spec(d: Decision, preset: str) -> str:
    """S2's sweep spec (TOML text) for the decision's arm; ``preset``: S1's."""
    c = d.arm.config
    return rule.spec_text(
        d, ["SAC and SAC+H, stage S2: Hopper-v5, SAC and the SAC+H arm that the rule of",
            "benchmarks/sac/README.md picked from S1, its H settings unchanged",
            f"({d.reason}).", "Written by benchmarks/sac/pick_s2.py.",
            "  python -m kspin.deep.sweep benchmarks/sac/s2_hopper.toml --jobs 1"],
        "sac/s2_hopper",
        ['algo = "sac"', f"preset = {rule.toml_value(preset)}", f'env = "{S2_ENV}"',
         *(f"{k} = {int(c[k])}" for k in BASE_KEYS), f"k = {int(c.get('k', 16))}"], "sac")


def s1_preset(spec_path: Path) -> str:
    """The preset S1's spec trains under (its ``[base]`` ``preset``, which no arm changes)."""
    from kspin.deep.sweep_spec import parse_spec

    raw = parse_spec(spec_path).raw
    preset = raw.get("base", {}).get("preset")
    if not isinstance(preset, str) or any("preset" in arm for arm in raw.get("arms", [])):
        raise ValueError(f"spec: got {spec_path} with preset {preset!r} in [base] and "
                         "arms that set their own, accepted: one preset in [base] for every "
                         "point")
    return preset


def main(argv: list[str] | None = None) -> int:
    return rule.cli(argv, description=__doc__.splitlines()[0], stage="s1", next_stage="s2",
               default_spec=S1_SPEC, read=read_s1, decide=decide, base_name="SAC",
               tolerance=TOLERANCE, spec_of=lambda d, spec: s2_spec(d, s1_preset(spec)))


if __name__ == "__main__":
    sys.exit(main())
