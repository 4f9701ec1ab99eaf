"""The paper's empirical claims checked against this project's runs: one audit row each.

Rows in the format of ``claims_report.py`` (``id``, ``section``, ``paper``,
``computed``, ``numbers``, ``summary``, ``verdict``, ``status``); ``paper_figs/claims.py
--results PATH...`` appends them to ``docs/claims.md`` after the theoretical rows. Inputs:
run directories, sweep directories or folders of either (the campaign's archives under
``docs/results/table2/``), read by :func:`kspin.deep.results.find_runs`; the per-arm numbers
are :func:`table2.build_table`'s, so on the same runs they are those of
``docs/results/table2.md``.

The claims (the paper's words in each row's "paper" cell):

* ``table2_std_<task>`` (Sec. 5.3, Table 2): PPO+H (K = 16) reduces the across-seed std of
  the test return against PPO (by 65.2-85.6% over six tasks). "PPO+H" is the arm
  ``arms.PPO_H`` (stage 2's pick, ``benchmarks/campaign/README.md``). The verdict reads the
  std ratio's BCa 95% CI: below 1 -> a reduction; above 1 -> the spread grows; containing 1
  -> no reduction shown, and whether the paper's own ratio is inside the CI says whether
  the data exclude the paper's size of effect. Then the family-wise reading of the same
  test over the tasks (``table2.std_family``: Bonferroni-adjusted CIs at ``1 - 0.05 / m``
  for m tasks, the same bootstrap); a per-task reduction that the family-wise CI does not
  confirm "holds only per task".
* The regime rule (both Table 2 rows of a task): where this project's PPO mean is under
  :data:`PAPER_REGIME_SHARE` of the paper's PPO mean on the task, the verdict is "not
  tested in the paper's regime", with that share and what the data show.
* ``table2_gaits_<task>`` (Sec. 5.4, Table 2): PPO+H converges to the task's stationary
  gait in "a substantially higher ratio" of seeds than PPO (the paper's K = 16 counts: 20,
  20, 16, 20, 20, 16 of 20): a one-sided Fisher exact test of the two shares, alpha 0.05;
  "does not hold" where PPO+H's share is not higher at all.
* ``fig4_ddpg_<task>`` (Sec. 5.3, Fig. 4): DDPG+H has the highest return of the DDPG family
  and a smaller spread than DDPG and DDPG+PER. Each DDPG+H reading that ran (raw or min-max
  rewards) is judged against both: "holds" needs the mean difference's CI above 0 and the
  std ratio's CI below 1 against each; a CI on the wrong side refutes it.
* ``fig6_hvalue`` (App. H.2, Fig. 6): the H value falls during training (trained agents
  reach small H values): per seed, the mean of ``charts/hvalue`` over the last tenth of the
  logged iterations against the first tenth (once D2 holds windows); per arm, whether most
  seeds fell.
* ``sec53_stationary_low_h`` (Sec. 5.3): "the stationary policies have relatively lower
  H-values": per arm with raw-reward H values (min-max and scaled ones are relative to each
  seed's own statistics), the final H value of the seeds whose test episodes show the
  stationary gait against the other seeds, Bonferroni-corrected bootstrap CIs.
* ``sac_std_<task>`` (not in the paper; this project's question, :func:`sac_rows`): SAC+H
  spreads less over seeds than SAC without a lower return, per task and family-wise over
  HalfCheetah and Hopper (stages S1 and S2, ``benchmarks/sac/``); rows appear once SAC runs
  are given.

A claim whose runs do not exist yet gets a row marked ``not computed`` naming what is missing.
"""

from __future__ import annotations

import math
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))  # arms, claims_report, paper_numbers, table2

from arms import PPO_H, arm_label, is_baseline, matches_arm, paper_arms  # noqa: E402
from claims_report import claim_row  # noqa: E402
from paper_numbers import (  # noqa: E402
    GYM_IDS,
    POLICIES,
    STD_REDUCTION_QUOTED,
    TASKS,
    paper_entry,
    paper_task,
)
from scipy.stats import fisher_exact  # noqa: E402
from table2 import (  # noqa: E402
    CONFIDENCE,
    NOT_CLASSIFIED,
    RNG,
    build_table,
    ci_side,
    common_arm,
    policies_text,
    setup_phrase,
)

from kspin.deep.results import RunRecord, algo_of, curves, lam_of  # noqa: E402
from kspin.deep.stats import (  # noqa: E402
    DEFAULT_RESAMPLES,
    bonferroni_confidence,
    compare,
    std_ratio_ci,
)
from kspin.validation import invalid  # noqa: E402

#: "DDPG+H" in the verdicts: Table 7's DDPG (no PER) with the H-term at the paper's lam =
#: 2^-3, K = 16, in whichever readings of the H-term's rewards were run (each judged).
DDPG_H: dict[str, Any] = {"algo": "ddpg", "lam": 0.125, "k": 16, "prioritized_replay": False}
#: The regime rule of Table 2's rows: where this project's PPO mean test return on a task is
#: under this fraction of the paper's PPO mean (Table 2), the runs do not test the paper's
#: claim on that task (the policies there are not the ones the paper compares: e.g. Ant's
#: PPO at 17%, Humanoid's at 7%, falling early in every episode), and the row's verdict is
#: "not tested in the paper's regime" rather than "holds" / "does not hold".
PAPER_REGIME_SHARE = 0.5
#: The fraction of logged iterations (with a finite H value) averaged at each end.
H_END_FRACTION = 0.1
#: The significance level of the one-sided gait test and (Bonferroni-split) of the H tests.
ALPHA = 0.05
DDPG_TASKS = ("HalfCheetah", "Hopper")  # the DDPG family's stage of the campaign
SAC_TASKS = ("HalfCheetah", "Hopper")  # stages S1 and S2 (benchmarks/sac/)
#: The tests the SAC verdict's family-wise level counts: S1's three SAC+H arms on
#: HalfCheetah (the judged arm is the one of them with the smallest spread there, so its
#: HalfCheetah interval is one of three looks) and S2's one arm on Hopper. Bonferroni over
#: these 4 covers the pick; over the 2 tasks alone the picked arm's HalfCheetah interval
#: would lean towards a reduction (benchmarks/sac/README.md, amended before any SAC+H run).
SAC_FAMILY_TESTS = 4


def _is_plain(config: Mapping[str, Any], algo: str) -> bool:
    """The baseline arm of ``algo`` (``arms.is_baseline``: no H-term, no PER)."""
    return algo_of(config) == algo and is_baseline(config)


def _is_per(config: Mapping[str, Any]) -> bool:
    """DDPG+PER: a DDPG run with prioritized replay and no H-term (``--algo ddpg-per`` is
    recorded as ``algo: ddpg`` with ``prioritized_replay: true``)."""
    return (algo_of(config) in ("ddpg", "ddpg-per") and lam_of(config) == 0.0
            and bool(config.get("prioritized_replay")))


def _f(x: float | None, nd: int = 1, sign: bool = False) -> str:
    """A number or "n/a" (None, NaN)."""
    if x is None or not math.isfinite(float(x)):
        return "inf" if x is not None and float(x) == math.inf else "n/a"
    return f"{float(x):+.{nd}f}" if sign else f"{float(x):.{nd}f}"


def _bounds(ci: Mapping[str, Any] | None) -> tuple[float, float] | None:
    """An interval's bounds, ``None`` where it is undefined (``method`` None: too few seeds,
    a zero std). A defined interval's missing bound is infinite (strict JSON has no inf)."""
    if not ci or ci.get("method") is None:
        return None
    lo, hi = ci.get("low"), ci.get("high")
    return (-math.inf if lo is None else float(lo), math.inf if hi is None else float(hi))


def _fmt_ci(ci: Mapping[str, Any] | None, nd: int = 2) -> str:
    b = _bounds(ci)
    return "undefined" if b is None else f"{_f(b[0], nd)} to {_f(b[1], nd)}"


def _find(rows: list[dict[str, Any]], env: str, pred: Any, what: str
          ) -> tuple[dict[str, Any] | None, str]:
    """The one table row of ``env`` whose config satisfies ``pred``, or why there is none."""
    found = [r for r in rows if r["env"] == env and pred(r["config"])]
    if len(found) == 1:
        return found[0], ""
    if not found:
        return None, f"no finished {env} run of {what} yet"
    return None, (f"{len(found)} {env} arms match {what} ({'; '.join(r['arm'] for r in found)}): "
                  "give the runs of one setup")


# ---------------------------------------------------------------------------------------
# Table 2: spread and gaits


def _regime(task: str, ppo: Mapping[str, Any]) -> tuple[float | None, str | None]:
    """PPO's mean over the paper's PPO mean on ``task``, and the verdict's opening where it
    is under :data:`PAPER_REGIME_SHARE` (None where the claim is tested in the regime)."""
    paper = paper_entry(task, None)
    if paper is None or ppo.get("mean") is None:
        return None, None
    share = float(ppo["mean"]) / paper["mean"]
    if share >= PAPER_REGIME_SHARE:
        return share, None
    return share, (f"not tested in the paper's regime: PPO here reaches {share:.0%} of the "
                   f"paper's PPO return ({_f(ppo['mean'])} against {paper['mean']:.1f}; the "
                   f"rule: under {PAPER_REGIME_SHARE:.0%})")


_READING = {"below": "a reduction", "above": "the spread grows",
            "contains": "no reduction shown", "undefined": "undefined"}


def _family_clause(pph: Mapping[str, Any], family: Mapping[str, Any] | None) -> str:
    """The family-wise reading of PPO+H's std ratio (``table2.std_family``)."""
    fci = pph.get("std_ratio_ci_familywise")
    if family is None or fci is None:
        return "family-wise: not computed"
    m = family["n_tests"]
    return (f"family-wise (Bonferroni over the {m} task{'s' if m != 1 else ''}, "
            f"{100 * family['per_test_confidence']:.2f}% CI {_fmt_ci(fci)}): "
            f"{_READING[ci_side(fci)]}")



def std_row(task: str, rows: list[dict[str, Any]], family: Mapping[str, Any] | None = None
            ) -> dict[str, Any]:
    """``table2_std_<task>``: PPO+H's across-seed std against PPO's (Sec. 5.3, Table 2);
    ``family``: ``table2.std_family``'s result on the same rows (the family-wise clause)."""
    env = GYM_IDS[task]
    ppo, why_ppo = _find(rows, env, lambda c: _is_plain(c, "ppo"), "PPO")
    pph, why_pph = _find(rows, env, lambda c: matches_arm(c, PPO_H), f"PPO+H ({arm_label(PPO_H)})")
    paper = pph["paper"] if pph is not None else None
    lo_q, hi_q = STD_REDUCTION_QUOTED
    t2 = paper_entry(task, 16)
    says = (f"PPO+H (K = 16, lam = 2^-3, raw rewards) reduces the across-seed std of the test "
            f"return against PPO on {task}"
            + (f" by {100 * (1 - t2['std'] / paper_entry(task, None)['std']):.1f}% (Table 2: "
               f"std {paper_entry(task, None)['std']:.1f} -> {t2['std']:.1f})" if t2 else "")
            + f"; by {lo_q}-{hi_q}% over the six tasks (Sec. 5.3)")
    cid, sec = f"table2_std_{task.lower()}", "Sec. 5.3, Table 2"
    if ppo is None or pph is None:
        return claim_row(cid, sec, says, "-", {}, "-", "-",
                         status=f"not computed: {why_ppo or why_pph}")
    ratio, ci = pph["std_ratio_vs_ppo"], pph["std_ratio_ci"]
    p_ratio = t2["std"] / paper_entry(task, None)["std"] if t2 else None
    others = [r for r in rows if r["env"] == env and not r["is_baseline"]
              and algo_of(r["config"]) == "ppo" and r is not pph]
    share, regime = _regime(task, ppo)
    fci = pph.get("std_ratio_ci_familywise")
    summ = (f"{env}, {pph['n_seeds']} vs {ppo['n_seeds']} seeds: PPO {_f(ppo['mean'])} ± "
            f"{_f(ppo['std'])}"
            + (f" ({share:.0%} of the paper's PPO mean)" if share is not None else "")
            + f"; PPO+H {_f(pph['mean'])} ± {_f(pph['std'])}; std ratio "
            f"{_f(ratio, 2)} (95% CI {_fmt_ci(ci)}"
            + (f"; Bonferroni {100 * family['per_test_confidence']:.2f}% CI {_fmt_ci(fci)}"
               if family is not None and fci is not None else "") + ")"
            + (f", the paper's {p_ratio:.2f}" if p_ratio is not None else "")
            + f"; mean difference {_f(pph['mean_diff'], sign=True)} (CI "
            f"{_fmt_ci(pph['mean_diff_ci'], 1)})"
            + "".join(f"; {r['arm']}: ratio {_f(r['std_ratio_vs_ppo'], 2)} "
                      f"(CI {_fmt_ci(r['std_ratio_ci'])})" for r in others))
    b = _bounds(ci)
    if b is None or ratio is None:
        verdict = "not shown: the std ratio or its interval is undefined (too few seeds, or a zero std)"
    elif b[1] < 1.0:
        verdict = (f"holds (ratio {ratio:.2f}, 95% CI {_fmt_ci(ci)})"
                   if p_ratio is None or b[0] <= p_ratio else
                   f"holds only when read as 'a smaller spread': the ratio {ratio:.2f} "
                   f"(95% CI {_fmt_ci(ci)}) is above the paper's {p_ratio:.2f}")
    elif b[0] > 1.0:
        verdict = f"does not hold: the spread grows (ratio {ratio:.2f}, 95% CI {_fmt_ci(ci)})"
    elif p_ratio is not None and p_ratio < b[0]:
        verdict = (f"does not hold: no reduction shown (ratio {ratio:.2f}, 95% CI "
                   f"{_fmt_ci(ci)} contains 1), and the paper's ratio {p_ratio:.2f} is below "
                   "the interval")
    else:
        verdict = (f"not shown: the ratio's 95% CI {_fmt_ci(ci)} contains 1"
                   + (f" and the paper's {p_ratio:.2f}" if p_ratio is not None else ""))
    side = ci_side(ci)
    if regime is not None:
        verdict = (f"{regime}; per task the ratio {_f(ratio, 2)} (95% CI {_fmt_ci(ci)}): "
                   f"{_READING[side]}")
    elif side == "below" and ci_side(fci) != "below":
        verdict = "holds only per task" + verdict[len("holds"):].replace(
            " only when read as", " and when read as", 1)
    verdict += "; " + _family_clause(pph, family)
    if paper is not None and not paper.get("same_h_setting", False):
        verdict += f" (PPO+H here: {pph['arm']}, not the paper's H setting)"
    nums = {"env": env, "ppo": {k: ppo[k] for k in ("n_seeds", "mean", "std")},
            "ppo_h": {k: pph[k] for k in ("arm", "n_seeds", "mean", "std", "std_ratio_vs_ppo",
                                          "std_ratio_ci", "mean_diff", "mean_diff_ci")},
            "paper_std_ratio": p_ratio,
            "ppo_share_of_paper": share, "paper_regime_share": PAPER_REGIME_SHARE,
            "std_ratio_ci_familywise": fci,
            "familywise": None if family is None else {
                k: family[k] for k in ("method", "confidence", "per_test_confidence",
                                       "n_tests")},
            "other_arms": {r["arm"]: {"std_ratio_vs_ppo": r["std_ratio_vs_ppo"],
                                      "std_ratio_ci": r["std_ratio_ci"]} for r in others}}
    hid = "x".join(str(h) for h in pph["config"].get("hidden_sizes", []))
    computed = (f"{pph['n_seeds']} seeds x {pph['config'].get('total_steps')} steps, "
                f"{hid} {pph['config'].get('activation')} networks; PPO+H = {pph['arm']} "
                "(stage 2's pick); std ddof 1, BCa bootstrap CI over seeds (the numbers of "
                "paper_figs/table2.py on the same runs); family-wise: Bonferroni over the "
                "tasks' std ratios (the same bootstrap); 'not tested in the paper's regime' "
                f"where PPO's mean is under {PAPER_REGIME_SHARE:.0%} of the paper's")
    return claim_row(cid, sec, says, computed, nums, summ, verdict)


def gait_row(task: str, rows: list[dict[str, Any]]) -> dict[str, Any]:
    """``table2_gaits_<task>``: PPO+H converges to the stationary gait in more seeds than
    PPO (Sec. 5.4: "a substantially higher ratio"; Table 2's K = 16 counts)."""
    env = GYM_IDS[task]
    stationary = POLICIES[task][0]
    ppo, why_ppo = _find(rows, env, lambda c: _is_plain(c, "ppo"), "PPO")
    pph, why_pph = _find(rows, env, lambda c: matches_arm(c, PPO_H), f"PPO+H ({arm_label(PPO_H)})")
    t2, t0 = paper_entry(task, 16), paper_entry(task, None)
    says = (f"PPO+H (K = 16) converges to the stationary gait '{stationary}' in a "
            f"substantially higher share of seeds than PPO on {task}"
            + (f" (Table 2: {t2['counts'][0]}/20 against PPO's {t0['counts'][0]}/20)"
               if t2 and t0 else ""))
    cid, sec = f"table2_gaits_{task.lower()}", "Sec. 5.4, Table 2"
    if ppo is None or pph is None:
        return claim_row(cid, sec, says, "-", {}, "-", "-",
                         status=f"not computed: {why_ppo or why_pph}")
    for r in (ppo, pph):
        if not r.get("gait_counts") or NOT_CLASSIFIED in r["gait_counts"]:
            return claim_row(cid, sec, says, "-", {}, "-", "-", status="not computed: seeds "
                             f"of {r['arm']} on {env} without a gait label (kspin.deep.gaits)")
    n_h, n_p = pph["n_seeds"], ppo["n_seeds"]
    k_h, k_p = pph["gait_counts"].get(stationary, 0), ppo["gait_counts"].get(stationary, 0)
    p = float(fisher_exact([[k_h, n_h - k_h], [k_p, n_p - k_p]], alternative="greater")[1])
    fmt = lambda c: ", ".join(f"{k} {v}" for k, v in c.items())  # noqa: E731
    summ = (f"PPO+H: {fmt(pph['gait_counts'])} of {n_h}; PPO: {fmt(ppo['gait_counts'])} of "
            f"{n_p}; one-sided Fisher exact test (PPO+H's share higher): p = {p:.3g}")
    share = f"{k_h}/{n_h} {stationary} against PPO's {k_p}/{n_p}"
    if p < ALPHA:
        verdict = f"holds ({share}, p = {p:.3g})"
    elif k_h / n_h <= k_p / n_p:
        verdict = f"does not hold: {share}"
    else:
        verdict = f"not shown: {share}, p = {p:.3g}"
    if k_h == n_h:
        verdict += "; every PPO+H seed is stationary"
    share, regime = _regime(task, ppo)
    if regime is not None:
        verdict = f"{regime}; on these runs: {verdict}"
    nums = {"env": env, "stationary": stationary, "ppo_h": pph["gait_counts"],
            "ppo": ppo["gait_counts"], "fisher_p_one_sided": p,
            "ppo_share_of_paper": share, "paper_regime_share": PAPER_REGIME_SHARE,
            "paper": ({"ppo_h_k16": dict(zip(t2["policies"], t2["counts"], strict=True)),
                       "ppo": dict(zip(t0["policies"], t0["counts"], strict=True))}
                      if t2 and t0 else None)}
    return claim_row(cid, sec, says, "gait of each seed's test episodes (kspin.deep.gaits, "
                     f"majority label); one-sided Fisher exact test, alpha {ALPHA}; 'not "
                     "tested in the paper's regime' where PPO's mean is under "
                     f"{PAPER_REGIME_SHARE:.0%} of the paper's", nums, summ, verdict)


def _setup_mix(arm: str, env: str, pooled: list[dict[str, Any]]) -> str:
    """``"pooled from runs of different setups: seeds 0-4 under MuJoCo 4.0.1 and 1 torch
    thread, ..."`` for an arm so pooled (``table2.pooled_setups``), else ``""``."""
    for note in pooled:
        if note["env"] == env and note["arm"] == arm:
            return "pooled from runs of different setups: " + ", ".join(
                setup_phrase(r) for r in note["runs"]) + f" ({note['runs'][0]['provenance']})"
    return ""


def ddpg_row(task: str, rows: list[dict[str, Any]],
             pooled: list[dict[str, Any]] | None = None,
             n_resamples: int = DEFAULT_RESAMPLES) -> dict[str, Any]:
    """``fig4_ddpg_<task>``: DDPG+H highest return and smallest spread of the DDPG family.
    ``pooled``: ``table2.build_table``'s ``pooled_setups``; an arm pooled from runs of
    different setups says so beside its numbers."""
    pooled = pooled or []
    env = GYM_IDS[task]
    says = ("DDPG+H achieves the highest cumulative rewards (of DDPG, DDPG+PER, DDPG+H) with "
            f"variances much smaller than DDPG's and DDPG+PER's (Fig. 4; {task})")
    cid, sec = f"fig4_ddpg_{task.lower()}", "Sec. 5.3, Fig. 4"
    ddpg, why_d = _find(rows, env, lambda c: _is_plain(c, "ddpg"), "DDPG")
    per, why_p = _find(rows, env, _is_per, "DDPG+PER")
    dh = [r for r in rows if r["env"] == env and matches_arm(r["config"], DDPG_H)]
    if ddpg is None or per is None or not dh:
        why = why_d or why_p or f"no finished {env} run of DDPG+H (lam 2^-3, K 16) yet"
        return claim_row(cid, sec, says, "-", {}, "-", "-", status=f"not computed: {why}")
    parts: list[str] = []
    outcome: dict[str, str] = {}
    nums: dict[str, Any] = {"env": env, "ddpg_h": {}}
    for key, name, r in (("ddpg", "DDPG", ddpg), ("ddpg_per", "DDPG+PER", per)):
        mix = _setup_mix(r["arm"], env, pooled)
        parts.append(f"{name} {_f(r['mean'])} ± {_f(r['std'])} ({r['n_seeds']} seeds"
                     + (f"; {mix})" if mix else ")"))
        nums[key] = {k: r[k] for k in ("mean", "std", "n_seeds")}
    for r in dh:
        vs = {}
        for name, base in (("DDPG", ddpg), ("DDPG+PER", per)):
            c = compare(base["per_seed_means"], r["per_seed_means"], CONFIDENCE,
                        n_resamples, rng=RNG)
            vs[name] = {"mean_diff": c.mean_diff, "mean_diff_ci": c.mean_diff_ci.to_dict(),
                        "std_ratio": c.std_ratio, "std_ratio_ci": c.std_ratio_ci.to_dict()}
        nums["ddpg_h"][r["arm"]] = {"mean": r["mean"], "std": r["std"],
                                    "n_seeds": r["n_seeds"], "against": vs}
        mix = _setup_mix(r["arm"], env, pooled)
        parts.append(f"{r['arm']} {_f(r['mean'])} ± {_f(r['std'])}"
                     + (f" ({mix})" if mix else "") + ": " + "; ".join(
            f"vs {n} mean {_f(v['mean_diff'], sign=True)} (CI {_fmt_ci(v['mean_diff_ci'], 1)}),"
            f" std ratio {_f(v['std_ratio'], 2)} (CI {_fmt_ci(v['std_ratio_ci'])})"
            for n, v in vs.items()))
        mb = [_bounds(v["mean_diff_ci"]) for v in vs.values()]
        sb = [_bounds(v["std_ratio_ci"]) for v in vs.values()]
        if any(b is None for b in mb + sb):
            outcome[r["arm"]] = "not shown (an interval is undefined)"
        elif any(b[1] < 0 for b in mb) or any(b[0] > 1 for b in sb):
            outcome[r["arm"]] = "does not hold (" + ", ".join(
                [f"lower return than {n}" for n, b in zip(vs, mb, strict=True) if b[1] < 0]
                + [f"wider spread than {n}" for n, b in zip(vs, sb, strict=True) if b[0] > 1]
            ) + ")"
        elif all(b[0] > 0 for b in mb) and all(b[1] < 1 for b in sb):
            outcome[r["arm"]] = "holds"
        else:
            outcome[r["arm"]] = "not shown (an interval contains 0 or 1)"
    held = [a for a, o in outcome.items() if o == "holds"]
    detail = "; ".join(f"{a}: {o}" for a, o in outcome.items())
    if len(held) == len(outcome):
        verdict = f"holds ({detail})"
    elif held:
        verdict = f"holds only when DDPG+H is {' or '.join(held)} ({detail})"
    elif any(o.startswith("does not hold") for o in outcome.values()):
        verdict = f"does not hold ({detail})"
    else:
        verdict = f"not shown ({detail})"
    return claim_row(cid, sec, says, "each DDPG+H reading against DDPG and DDPG+PER: mean "
                     "difference and std ratio, BCa bootstrap 95% CIs, seeds resampled "
                     "independently per arm; holds = higher mean and smaller std against "
                     "both", nums, "; ".join(parts), verdict)


# ---------------------------------------------------------------------------------------
# SAC and SAC+H (this project's question, not a claim of the paper; benchmarks/sac/)


def _sac_h_arms(rows: list[dict[str, Any]], env: str) -> list[dict[str, Any]]:
    return [r for r in rows if r["env"] == env and algo_of(r["config"]) == "sac"
            and lam_of(r["config"]) > 0.0]


def sac_rows(rows: list[dict[str, Any]], n_resamples: int = DEFAULT_RESAMPLES
             ) -> list[dict[str, Any]]:
    """``sac_std_<task>`` for the tasks of :data:`SAC_TASKS`: does SAC+H (the H-term of eq.
    (17) on SAC's own actor) spread less over seeds than SAC, without a lower return?

    Written before any SAC+H run trained (with ``benchmarks/sac/README.md``'s rule). The
    SAC+H arm is the one every task with SAC+H runs has (stage S2's pick, which S1 has too);
    where tasks share none, a task's only SAC+H arm. Per task: the std ratio and the mean
    difference against SAC with BCa 95% CIs; family-wise: the same at ``1 - 0.05 / m`` with
    ``m`` = :data:`SAC_FAMILY_TESTS` (Bonferroni over S1's three arms and S2's one, since the
    judged arm was picked on HalfCheetah by its spread; also while a task has no runs yet). The verdict: **holds** when the std
    ratio's family-wise CI is below 1 and the mean difference's 95% CI is not below 0;
    **holds only per task** when only the 95% CI is below 1; **does not hold** when the
    spread grows (std ratio CI above 1) or the return drops (mean difference CI below 0, a
    smaller spread at a lower return included, as DDPG+H's on Hopper); else **not shown**.
    """
    envs = [GYM_IDS[t] for t in SAC_TASKS]
    common = common_arm([r for e in envs for r in _sac_h_arms(rows, e)])
    picked: dict[str, dict[str, Any] | None] = {}
    for env in envs:
        arms = _sac_h_arms(rows, env)
        mine = [r for r in arms if r["arm"] == common] if common is not None else arms
        picked[env] = mine[0] if len(mine) == 1 else None
    bases = {e: _find(rows, e, lambda c: _is_plain(c, "sac"), "SAC") for e in envs}
    # the family is the pre-registered one, even while a task has no runs yet: a partial
    # result is read at the level the full one will be (benchmarks/sac/README.md)
    n_tests = SAC_FAMILY_TESTS
    conf_fw = bonferroni_confidence(CONFIDENCE, n_tests)
    out = []
    for task, env in zip(SAC_TASKS, envs, strict=True):
        cid, sec = f"sac_std_{task.lower()}", "kspin: SAC+H (not in the paper)"
        says = ("(this project's question, not a claim of the paper) SAC+H, the H-term of "
                f"eq. (17) on SAC's stochastic actor, reduces SAC's across-seed std of the test "
                f"return on {task} without lowering its mean, as Table 2 says of PPO+H")
        how = ("SAC+H (the arm both tasks have) against SAC: std ratio and mean difference, "
               "BCa bootstrap 95% CIs, seeds resampled independently per arm; family-wise: "
               f"Bonferroni over the {n_tests} looks of the question (S1's three SAC+H arms, "
               "one picked by its spread, and S2's one), whichever have runs")
        base, why = bases[env]
        arm = picked[env]
        if base is None or arm is None:
            why = why or (f"no single SAC+H arm on {env} (arms: "
                          f"{sorted(r['arm'] for r in _sac_h_arms(rows, env)) or 'none'})")
            out.append(claim_row(cid, sec, says, how, {}, "-", "-",
                                 status=f"not computed: {why}"))
            continue
        a, b = base["per_seed_means"], arm["per_seed_means"]
        c = compare(a, b, CONFIDENCE, n_resamples, rng=RNG)
        ci, dci = c.std_ratio_ci.to_dict(), c.mean_diff_ci.to_dict()
        fci = std_ratio_ci(a, b, conf_fw, n_resamples, rng=RNG).to_dict()
        sb, fb, db = _bounds(ci), _bounds(fci), _bounds(dci)
        summ = (f"{env}, {arm['n_seeds']} vs {base['n_seeds']} seeds: SAC {_f(base['mean'])} "
                f"± {_f(base['std'])}; {arm['arm']} {_f(arm['mean'])} ± {_f(arm['std'])}; std "
                f"ratio {_f(c.std_ratio, 2)} (95% CI {_fmt_ci(ci)}; Bonferroni "
                f"{100 * conf_fw:.2f}% CI {_fmt_ci(fci)}); mean difference "
                f"{_f(c.mean_diff, sign=True)} (CI {_fmt_ci(dci, 1)}); gaits: SAC "
                f"{policies_text(base.get('gait_counts'))}, SAC+H "
                f"{policies_text(arm.get('gait_counts'))}")
        if sb is None or db is None:
            verdict = "not shown: an interval is undefined (too few seeds, or a zero std)"
        elif db[1] < 0.0:
            verdict = ("does not hold: the return drops (mean difference "
                       f"{_f(c.mean_diff, sign=True)}, CI {_fmt_ci(dci, 1)})"
                       + ("; its smaller spread is seeds held low" if sb[1] < 1.0 else ""))
        elif sb[0] > 1.0:
            verdict = (f"does not hold: the spread grows (ratio {c.std_ratio:.2f}, 95% CI "
                       f"{_fmt_ci(ci)})")
        elif fb is not None and fb[1] < 1.0:
            verdict = (f"holds (ratio {c.std_ratio:.2f}, family-wise CI {_fmt_ci(fci)}; "
                       f"mean difference CI {_fmt_ci(dci, 1)})")
        elif sb[1] < 1.0:
            verdict = (f"holds only per task (ratio {c.std_ratio:.2f}, 95% CI {_fmt_ci(ci)}); "
                       f"family-wise ({100 * conf_fw:.2f}% CI {_fmt_ci(fci)}): no reduction shown")
        else:
            verdict = f"not shown: the ratio's 95% CI {_fmt_ci(ci)} contains 1"
        nums = {"env": env, "sac": {k: base[k] for k in ("n_seeds", "mean", "std")},
                "sac_h": {k: arm[k] for k in ("arm", "n_seeds", "mean", "std")},
                "std_ratio": c.std_ratio, "std_ratio_ci": ci, "std_ratio_ci_familywise": fci,
                "familywise_confidence": conf_fw, "n_tests": n_tests,
                "mean_diff": c.mean_diff, "mean_diff_ci": dci,
                "gait_counts": {"sac": base.get("gait_counts"), "sac_h": arm.get("gait_counts")}}
        out.append(claim_row(cid, sec, says, how, nums, summ, verdict))
    return out


# ---------------------------------------------------------------------------------------
# H values (Fig. 6, Sec. 5.3)


def _ends(values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per seed the mean over the first and the last :data:`H_END_FRACTION` of the logged
    iterations with a finite value (NaN for a seed with fewer than two)."""
    first, last = np.full(len(values), np.nan), np.full(len(values), np.nan)
    for s, row in enumerate(values):
        v = row[np.isfinite(row)]
        if len(v) >= 2:
            n = max(1, int(round(H_END_FRACTION * len(v))))
            first[s], last[s] = v[:n].mean(), v[-n:].mean()
    return first, last


def _labels(rec: RunRecord) -> list[str | None]:
    seeds = (rec.eval or {}).get("seeds", {})
    return [((seeds.get(str(s)) or {}).get("gait") or {}).get("label") for s in rec.seeds]


def _norm(config: Mapping[str, Any]) -> str:
    """The H-term's rewards in words: raw, scaled (the learner's) or min-max."""
    n = config.get("h_reward_norm") or "none"
    return {"none": "raw", "minmax": "min-max"}.get(n, str(n))


def hvalue_rows(records: Sequence[RunRecord]) -> list[dict[str, Any]]:
    """``fig6_hvalue`` and ``sec53_stationary_low_h`` from the runs' metrics and gaits."""
    per_arm: dict[tuple[str, str], dict[str, Any]] = {}
    for (env, label), recs in paper_arms([r for r in records if r.finished]).items():
        if algo_of(recs[0].config) not in ("ppo", "ddpg", "ddpg-per"):
            continue
        first, last, gaits = [], [], []
        for rec in recs:
            try:
                _, vals = curves(rec, "charts/hvalue")
            except ValueError:  # a run without the column
                continue
            f, la = _ends(vals)
            first.append(f)
            last.append(la)
            gaits += _labels(rec)
        if first:
            per_arm[(env, label)] = {"first": np.concatenate(first),
                                     "last": np.concatenate(last), "gaits": gaits,
                                     "lam": lam_of(recs[0].config), "norm": _norm(recs[0].config)}
    return [_falls_row(per_arm), _stationary_row(per_arm)]


def _falls_row(per_arm: dict[tuple[str, str], dict[str, Any]]) -> dict[str, Any]:
    says = ("The H value (eq. (7) on D2's windows) falls during training: the trained "
            "agents converge to policies with small H-values (Fig. 6, averaged over 20 runs)")
    cid, sec = "fig6_hvalue", "App. H.2, Fig. 6"
    nums: dict[str, Any] = {}
    parts: list[str] = []
    kind: dict[str, list[str]] = {"falls": [], "rises": [], "mixed": []}
    every = True
    for (env, label), a in sorted(per_arm.items()):
        if a["lam"] <= 0:
            continue
        ok = np.isfinite(a["first"]) & np.isfinite(a["last"])
        n = int(ok.sum())
        if n == 0:
            continue
        fell = int((a["last"][ok] < a["first"][ok]).sum())
        m0, m1 = float(np.mean(a["first"][ok])), float(np.mean(a["last"][ok]))
        name = f"{env} {label} ({a['norm']} rewards)"
        nums[f"{env} | {label}"] = {"seeds": n, "fell": fell, "mean_first": m0,
                                    "mean_last": m1, "h_rewards": a["norm"]}
        parts.append(f"{name}: {m0:.2f} -> {m1:.2f}, fell in {fell}/{n} seeds")
        kind["falls" if 2 * fell > n else "rises" if 2 * fell < n else "mixed"].append(name)
        every = every and fell == n
    if not nums:
        return claim_row(cid, sec, says, "-", {}, "-", "-", status="not computed: no "
                         "finished H-term run with finite charts/hvalue values")
    if every:
        verdict = "holds (in every seed of every H-term arm)"
    elif not kind["rises"] and not kind["mixed"]:
        verdict = "holds only when read as 'in most seeds' (see the numbers)"
    elif not kind["falls"] and not kind["rises"]:
        verdict = "not shown: as many seeds rise as fall in " + ", ".join(kind["mixed"])
    elif not kind["falls"]:
        verdict = ("does not hold: it rises in most seeds of " + ", ".join(kind["rises"])
                   + ("; no majority in " + ", ".join(kind["mixed"]) if kind["mixed"] else ""))
    else:
        verdict = ("holds only when the arm is " + " or ".join(kind["falls"])
                   + " (falls in most seeds); it rises in most seeds of "
                   + (", ".join(kind["rises"]) or "none")
                   + ("; no majority in " + ", ".join(kind["mixed"]) if kind["mixed"] else ""))
    computed = (f"per seed: mean of charts/hvalue over the first and the last "
                f"{H_END_FRACTION:.0%} of the logged iterations with a value; H in the "
                "H-term's own reward units. On raw rewards a falling H is the windows' "
                "discounted reward rising, i.e. learning itself; min-max and scaled rewards "
                "are rescaled by each seed's own statistics (D2's range, the running return "
                "std), so their H is relative")
    return claim_row(cid, sec, says, computed, nums, "; ".join(parts), verdict)


def _stationary_row(per_arm: dict[tuple[str, str], dict[str, Any]]) -> dict[str, Any]:
    says = "The stationary policies have relatively lower H-values (Sec. 5.3, App. H)"
    cid, sec = "sec53_stationary_low_h", "Sec. 5.3"
    cands = []
    for (env, label), a in sorted(per_arm.items()):
        task = paper_task(env)
        if task is None or a["norm"] != "raw":  # other H values are per-seed relative
            continue
        stationary = POLICIES[task][0]
        g = np.asarray([x == stationary for x in a["gaits"]], dtype=bool)
        known = np.asarray([x is not None for x in a["gaits"]], dtype=bool)
        ok = known & np.isfinite(a["last"])
        yes, no = a["last"][ok & g], a["last"][ok & ~g]
        if len(yes) >= 2 and len(no) >= 2:
            cands.append((env, label, stationary, yes, no))
    if not cands:
        return claim_row(cid, sec, says, "-", {}, "-", "-", status="not computed: no arm with "
                         "raw-reward H values and at least two seeds of the stationary gait "
                         "and two of others")
    conf = 1.0 - ALPHA / len(cands)  # Bonferroni over the arms tested
    nums: dict[str, Any] = {}
    parts, verdicts = [], []
    for env, label, stationary, yes, no in cands:
        c = compare(no, yes, conf, DEFAULT_RESAMPLES, rng=RNG)
        ci = c.mean_diff_ci.to_dict()
        b = _bounds(ci)
        nums[f"{env} | {label}"] = {"stationary": stationary, "n_stationary": len(yes),
                                    "n_other": len(no), "h_stationary": float(yes.mean()),
                                    "h_other": float(no.mean()), "diff": c.mean_diff,
                                    "diff_ci": ci, "confidence": conf}
        parts.append(f"{env} {label}: {stationary} {yes.mean():.2f} ({len(yes)} seeds), "
                     f"others {no.mean():.2f} ({len(no)}), difference {c.mean_diff:+.2f} "
                     f"(CI {_fmt_ci(ci)})")
        verdicts.append("same" if b is None else "lower" if b[1] < 0
                        else "higher" if b[0] > 0 else "same")
    computed = ("arms whose H-term rewards are raw (min-max and scaled H values are relative "
                "to each seed's own range), with >= 2 seeds on each side: the final H value "
                f"(last {H_END_FRACTION:.0%} of iterations) of the seeds whose test episodes "
                "are the stationary gait minus that of the others; BCa bootstrap CIs, "
                f"Bonferroni over the {len(cands)} arm(s): {conf:.1%}")
    counts = (f"lower in {verdicts.count('lower')}, higher in {verdicts.count('higher')}, "
              f"no difference shown in {verdicts.count('same')} of {len(verdicts)} arm(s)")
    if all(v == "lower" for v in verdicts):
        verdict = f"holds ({counts})"
    elif "lower" not in verdicts and "higher" in verdicts:
        verdict = f"does not hold ({counts})"
    else:
        verdict = f"not shown ({counts})"
    return claim_row(cid, sec, says, computed, nums, "; ".join(parts), verdict)


# ---------------------------------------------------------------------------------------


def agreement_row(task: str, rows: list[dict[str, Any]]) -> dict[str, Any]:
    """``table2_agreement_<task>``: with the H-term the seeds converge to one policy (the
    paper's central claim: "help a policy network stably find a stationary policy",
    Abstract; Sec. 1; Sec. 4.1), measured directly: the cross-seed disagreement of PPO+H's
    final deterministic policies on a probe set shared with PPO's, and its ratio to PPO's
    (``kspin.deep.agreement``; the rows' ``agreement_ratio_vs_baseline`` from
    ``table2.attach_agreement``)."""
    env = GYM_IDS[task]
    ppo, why_ppo = _find(rows, env, lambda c: _is_plain(c, "ppo"), "PPO")
    pph, why_pph = _find(rows, env, lambda c: matches_arm(c, PPO_H), f"PPO+H ({arm_label(PPO_H)})")
    says = (f"with the H-term, training converges to one stationary policy whatever the seed "
            f"(Abstract; Sec. 1; Sec. 4.1): on {task}, PPO+H's seeds end at more nearly the "
            "same policy than PPO's")
    cid, sec = f"table2_agreement_{task.lower()}", "Abstract, Sec. 1, Sec. 4.1"
    computed = ("each seed's final deterministic action on probe states drawn from test "
                "episode 0 of every seed of every arm compared (one probe set for all); "
                "disagreement: mean over pairs of seeds of the mean over probe states of the "
                "RMS action difference in units of each dimension's range; ratio PPO+H / PPO "
                "with a bootstrap 95% CI over seeds (kspin.deep.agreement, docs/results.md)")
    if ppo is None or pph is None:
        return claim_row(cid, sec, says, "-", {}, "-", "-",
                         status=f"not computed: {why_ppo or why_pph}")
    ratio, ci = pph.get("agreement_ratio_vs_baseline"), pph.get("agreement_ratio_ci")
    if ratio is None:
        return claim_row(cid, sec, says, "-", {}, "-", "-",
                         status="not computed: no cross-seed agreement measured against this "
                                "PPO (python -m kspin.deep.agreement --out DIR ...)")
    others = [r for r in rows if r["env"] == env and not r["is_baseline"] and r is not pph
              and r.get("agreement_ratio_vs_baseline") is not None]
    summ = (f"{env}, {pph['n_seeds']} vs {ppo['n_seeds']} seeds, "
            f"{pph['agreement_probe_states']} probe states: seed disagreement PPO "
            f"{_f(ppo['disagreement'], 3)}, PPO+H {_f(pph['disagreement'], 3)} (fractions of "
            "the action range" + ("" if pph.get("agreement_uniform") is None else
                                  f"; random actions: {_f(pph['agreement_uniform'], 3)}")
            + f"); ratio {_f(ratio, 2)} (95% CI {_fmt_ci(ci)})"
            + "".join(f"; {r['arm']}: {_f(r['disagreement'], 3)}, ratio "
                      f"{_f(r['agreement_ratio_vs_baseline'], 2)} (CI "
                      f"{_fmt_ci(r['agreement_ratio_ci'])})" for r in others))
    b = _bounds(ci)
    if b is None:
        verdict = "not shown: the ratio's interval is undefined (too few seeds)"
    elif b[1] < 1.0:
        verdict = (f"holds only when read as 'the seeds agree more': ratio {ratio:.2f} (95% CI "
                   f"{_fmt_ci(ci)}), while PPO+H's seeds still differ by "
                   f"{_f(pph['disagreement'], 3)} of the action range (one policy would be 0)")
    elif b[0] > 1.0:
        verdict = (f"does not hold: PPO+H's seeds agree less than PPO's (ratio {ratio:.2f}, 95% "
                   f"CI {_fmt_ci(ci)})")
    else:
        verdict = (f"not shown: the ratio's 95% CI {_fmt_ci(ci)} contains 1 (PPO+H's seeds "
                   "neither agree more nor less than PPO's)")
    nums = {"env": env, "ppo": {k: ppo[k] for k in ("n_seeds", "disagreement")},
            "ppo_h": {k: pph[k] for k in ("arm", "n_seeds", "disagreement",
                                          "agreement_ratio_vs_baseline", "agreement_ratio_ci",
                                          "agreement_probe_states")},
            "other_arms": {r["arm"]: {"disagreement": r["disagreement"],
                                      "agreement_ratio_vs_baseline": r["agreement_ratio_vs_baseline"],
                                      "agreement_ratio_ci": r["agreement_ratio_ci"]}
                           for r in others}}
    return claim_row(cid, sec, says, computed, nums, summ, verdict)


def check_stage_name(name: str) -> str:
    """``name`` if it can suffix a claim id (letters, digits and underscores), else
    ``ValueError`` naming it."""
    if not name.replace("_", "").isalnum():
        raise invalid("name", name, "letters, digits and underscores (a claim id suffix)")
    return name


def stage_rows(name: str, table: Mapping[str, Any]) -> list[dict[str, Any]]:
    """Table 2's std and gait rows of another stage's runs (the paper-preset stage, say),
    from ``table``, that stage's table of its own (its arms against its own PPO, with its
    cross-seed agreement attached: :func:`table2.section`, what ``table2.py --section``
    prints), for the tasks where that stage has a PPO run: ids ``table2_std_<task>_<name>``
    and ``table2_gaits_<task>_<name>``, the section naming the stage; and where the stage's
    directories held an ``agreement.json`` for a task, its cross-seed agreement row
    ``table2_agreement_<task>_<name>`` (:func:`agreement_row`)."""
    check_stage_name(name)
    rows, family = table["rows"], table.get("std_ratio_family")
    tasks = [t for t in TASKS if any(r["env"] == GYM_IDS[t] and r["is_baseline"]
                                     and algo_of(r["config"]) == "ppo" for r in rows)]
    out = [std_row(t, rows, family) for t in tasks] + [gait_row(t, rows) for t in tasks]
    out += [agreement_row(t, rows) for t in tasks
            if any(r["env"] == GYM_IDS[t] and r.get("disagreement") is not None for r in rows)]
    return [{**r, "id": f"{r['id']}_{name}", "section": f"{r['section']} (stage {name})"}
            for r in out]


def empirical_rows(records: Sequence[RunRecord], n_resamples: int = DEFAULT_RESAMPLES
                   ) -> list[dict[str, Any]]:
    """Every empirical row, Table 2's task order; rows without runs marked not computed."""
    table = build_table(records, n_resamples) if records else {"rows": []}
    rows, family = table["rows"], table.get("std_ratio_family")
    out = [std_row(t, rows, family) for t in TASKS]
    out += [gait_row(t, rows) for t in TASKS]
    out += [ddpg_row(t, rows, table.get("pooled_setups"), n_resamples) for t in DDPG_TASKS]
    if any(algo_of(r["config"]) == "sac" for r in rows):  # SAC's rows once it has runs
        out += sac_rows(rows, n_resamples)
    out += hvalue_rows(records)
    return out
