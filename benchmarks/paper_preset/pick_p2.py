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

import math
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # benchmarks/: stage_rule
import stage_rule as rule  # noqa: E402
from stage_rule import Arm, Decision  # noqa: E402

from kspin.deep.results import lam_of  # noqa: E402

TOLERANCE = 0.95
"""An arm is eligible if its mean is at least this share of PPO's."""
TIE_LAM = 2.0 ** -3
"""A tie goes to Table 6's lam."""
P2_ENV = "HalfCheetah-v5"
P1_SPEC = Path(__file__).resolve().parent / "p1_hopper.toml"


def read_p1(paths: list[Path]) -> tuple[Arm, list[Arm]]:
    """P1's PPO point and its PPO+H points, every one finished and on the same seeds."""
    return rule.read_stage(paths, "ppo", "p1", ("PPO", "PPO+H"))


def decide(ppo: Arm, candidates: list[Arm]) -> Decision:
    """The rule (module docstring) on P1's arms."""
    eligible = rule.eligible_arms(ppo, candidates, TOLERANCE)
    if not eligible:
        return Decision(ppo, candidates, [], None,
                        f"no PPO+H arm has a mean of at least {TOLERANCE:.0%} of PPO's "
                        f"{ppo.mean:.1f} (i.e. {TOLERANCE * ppo.mean:.1f}): P2 is not run")

    def table6(tied: list[Arm]) -> Arm:  # Table 6's lam if it is among the tied
        return next((a for a in tied if math.isclose(lam_of(a.config), TIE_LAM)),
                    min(tied, key=lambda a: a.std))
    return rule.smallest_std_decision(ppo, candidates, eligible, table6, "to lam = 2^-3")


def p2_spec(d: Decision) -> str:
    """P2's sweep spec for a decision with a picked arm (TOML text)."""
    c = d.arm.config
    return rule.spec_text(
        d, ["Table 2 in the paper's own PPO settings, stage P2: HalfCheetah-v5, PPO and the "
            "PPO+H", "arm that the rule of benchmarks/paper_preset/README.md picked from P1, "
            "its H settings", f"unchanged ({d.reason}). Written by "
            "benchmarks/paper_preset/pick_p2.py.",
            "  python -m kspin.deep.sweep benchmarks/paper_preset/p2_halfcheetah.toml --jobs 1"],
        "paper_preset/p2_halfcheetah",
        ["seed_groups = 2", 'preset = "paper"', f'env = "{P2_ENV}"',
         f"total_steps = {int(c['total_steps'])}", f"eval_episodes = {int(c['eval_episodes'])}",
         f"k = {int(c.get('k', 16))}", "checkpoint_every = 10"], "ppo")


def spec_archive(spec_path: Path) -> tuple[Path, list[str]]:
    """The archive of P1's spec and the names of its points, each archived there."""
    return rule.spec_archive(spec_path, "p1")


def main(argv: list[str] | None = None) -> int:
    return rule.cli(argv, description=__doc__.splitlines()[0], stage="p1", next_stage="p2",
               default_spec=P1_SPEC, read=read_p1, decide=decide, base_name="PPO",
               tolerance=TOLERANCE, spec_of=lambda d, _: p2_spec(d) if d.picked else None)


if __name__ == "__main__":
    sys.exit(main())
