"""The paper's empirical claims checked against this project's runs: one audit row each.

Rows in the format of :mod:`kspin.exact.claims` (``id``, ``section``, ``paper``,
``computed``, ``numbers``, ``summary``, ``verdict``, ``status``); ``paper_figs/claims.py
--results PATH...`` appends them to ``docs/claims.md`` after the theoretical rows. Inputs:
run directories, sweep directories or folders of either (the campaign's archives under
``docs/results/table2/``), read by :func:`kspin.deep.results.find_runs`; the per-arm numbers
are :func:`table2.build_table`'s, so they are the numbers of ``docs/results/table2.md``.

The claims (the paper's words in each row's "paper" cell):

* ``table2_std_<task>`` (Sec. 5.3, Table 2): PPO+H (K = 16) reduces the across-seed std of
  the test return against PPO (by 65.2-85.6% over six tasks). "PPO+H" is the arm
  :data:`PPO_H` (stage 2's pick, ``benchmarks/campaign/README.md``). The verdict reads the
  std ratio's BCa 95% CI: below 1 -> a reduction; above 1 -> the spread grows; containing 1
  -> no reduction shown, and whether the paper's own ratio is inside the CI says whether
  the data exclude the paper's size of effect.
* ``table2_gaits_<task>`` (Sec. 5.4, Table 2): every PPO+H seed converges to the task's
  stationary gait (the paper's counts, e.g. Hopper 20/0/0), against PPO's mix.
* ``fig4_ddpg_<task>`` (Sec. 5.3, Fig. 4): DDPG+H has the highest return of the DDPG family
  and a smaller spread than DDPG and DDPG+PER.
* ``fig6_hvalue`` (App. H.2, Fig. 6): the H value falls during training (trained agents
  reach small H values): per seed, the mean of ``charts/hvalue`` over the last tenth of the
  logged iterations against the first tenth (once D2 holds windows).
* ``sec53_stationary_low_h`` (Sec. 5.3): "the stationary policies have relatively lower
  H-values": per arm, the final H value of the seeds whose test episodes show the
  stationary gait against the other seeds.

A claim whose runs do not exist yet gets a row marked ``not computed`` naming what is missing.
"""

from __future__ import annotations

import math
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))  # paper_numbers, table2

from paper_numbers import GYM_IDS, POLICIES, STD_REDUCTION_QUOTED, TASKS, paper_task  # noqa: E402
from table2 import CONFIDENCE, RNG, build_table  # noqa: E402

from kspin.deep.results import (  # noqa: E402
    RunRecord,
    arm_label,
    curves,
    group_arms,
    resolve_algo,
)
from kspin.deep.stats import DEFAULT_RESAMPLES, compare  # noqa: E402
from kspin.exact.claims import claim_row  # noqa: E402

#: "PPO+H" in the verdicts: the arm stage 2's rule picked from stage 1 (the authors' variant
#: at lam = 2^-9: min-max rewards, H discount 0.8, K = 16), carried to every task unchanged.
PPO_H: dict[str, Any] = {"algo": "ppo", "lam": 2.0 ** -9, "h_reward_norm": "minmax",
                         "h_gamma": 0.8, "k": 16}
#: "DDPG+H" in the verdicts: Table 7's DDPG with the H-term at the paper's lam = 2^-3, K = 16.
DDPG_H: dict[str, Any] = {"algo": "ddpg", "lam": 0.125, "k": 16}
#: The fraction of logged iterations (with a finite H value) averaged at each end.
H_END_FRACTION = 0.1
DDPG_TASKS = ("HalfCheetah", "Hopper")  # the DDPG family's stage of the campaign


def _matches(config: Mapping[str, Any], want: Mapping[str, Any]) -> bool:
    for key, val in want.items():
        got = resolve_algo(config) if key == "algo" else config.get(key)
        if isinstance(val, float):
            if not isinstance(got, int | float) or not math.isclose(float(got), val):
                return False
        elif got != val:
            return False
    return True


def _is_plain(config: Mapping[str, Any], algo: str) -> bool:
    return (resolve_algo(config) == algo and float(config.get("lam", 0.0)) == 0.0
            and not config.get("prioritized_replay"))


def _fmt_ci(ci: Mapping[str, Any] | None, nd: int = 2) -> str:
    if ci is None or ci.get("low") is None or ci.get("high") is None:
        return "n/a"
    return f"{ci['low']:.{nd}f}-{ci['high']:.{nd}f}"


def _row_of(rows: list[dict[str, Any]], env: str, pred: Any) -> dict[str, Any] | None:
    found = [r for r in rows if r["env"] == env and pred(r["config"])]
    return found[0] if len(found) == 1 else None


# ---------------------------------------------------------------------------------------
# Table 2: spread and gaits


def std_row(task: str, rows: list[dict[str, Any]]) -> dict[str, Any]:
    """``table2_std_<task>``: PPO+H's across-seed std against PPO's (Sec. 5.3, Table 2)."""
    env = GYM_IDS[task]
    ppo = _row_of(rows, env, lambda c: _is_plain(c, "ppo"))
    pph = _row_of(rows, env, lambda c: _matches(c, PPO_H))
    paper = pph["paper"] if pph is not None else None
    lo_q, hi_q = STD_REDUCTION_QUOTED
    says = (f"PPO+H (K = 16, lam = 2^-3) reduces the across-seed std of the test return "
            f"against PPO on {task}"
            + (f" by {paper['std_reduction_pct']:.1f}% (Table 2: {paper['std']:.1f} against "
               f"PPO's std)" if paper and paper.get("std_reduction_pct") is not None else "")
            + f"; {lo_q}-{hi_q}% over the six tasks (Sec. 5.3)")
    cid, sec = f"table2_std_{task.lower()}", "Sec. 5.3, Table 2"
    if ppo is None or pph is None:
        missing = "PPO" if ppo is None else f"PPO+H ({arm_label(PPO_H)})"
        return claim_row(cid, sec, says, "-", {}, "-", "-",
                         status=f"not computed: no finished {env} run of {missing} yet")
    ratio, ci = pph["std_ratio_vs_ppo"], pph["std_ratio_ci"] or {}
    p_ratio = (1.0 - paper["std_reduction_pct"] / 100.0) if paper else None
    others = [r for r in rows if r["env"] == env and not r["is_baseline"]
              and resolve_algo(r["config"]) == "ppo" and r is not pph]
    summ = (f"{env}, {pph['n_seeds']} vs {ppo['n_seeds']} seeds: PPO {ppo['mean']:.1f} ± "
            f"{ppo['std']:.1f}; PPO+H {pph['mean']:.1f} ± {pph['std']:.1f}; std ratio "
            f"{ratio:.2f} (95% CI {_fmt_ci(ci)})"
            + (f", the paper's {p_ratio:.2f}" if p_ratio is not None else "")
            + f"; mean difference {pph['mean_diff']:+.1f} (CI {_fmt_ci(pph['mean_diff_ci'], 1)})"
            + "".join(f"; {r['arm']}: ratio {r['std_ratio_vs_ppo']:.2f} "
                      f"(CI {_fmt_ci(r['std_ratio_ci'])})" for r in others
                      if r["std_ratio_vs_ppo"] is not None))
    lo, hi = ci.get("low"), ci.get("high")
    if lo is None or hi is None:
        verdict = "not shown: the std ratio's interval is undefined (too few seeds)"
    elif hi < 1.0:
        verdict = ("holds" if p_ratio is None or lo <= p_ratio else
                   f"holds only when read as 'a smaller spread': the ratio {ratio:.2f} "
                   f"(CI {_fmt_ci(ci)}) is above the paper's {p_ratio:.2f}")
    elif lo > 1.0:
        verdict = f"does not hold: the spread grows (ratio {ratio:.2f}, CI {_fmt_ci(ci)})"
    elif p_ratio is not None and p_ratio < lo:
        verdict = (f"does not hold: no reduction shown (ratio {ratio:.2f}, CI "
                   f"{_fmt_ci(ci)} contains 1), and the paper's ratio {p_ratio:.2f} is below "
                   "the interval")
    else:
        verdict = (f"not shown: the ratio's CI {_fmt_ci(ci)} contains 1"
                   + (f" and the paper's {p_ratio:.2f}" if p_ratio is not None else ""))
    nums = {"env": env, "ppo": {k: ppo[k] for k in ("n_seeds", "mean", "std")},
            "ppo_h": {k: pph[k] for k in ("arm", "n_seeds", "mean", "std", "std_ratio_vs_ppo",
                                          "std_ratio_ci", "mean_diff", "mean_diff_ci")},
            "paper_std_ratio": p_ratio,
            "other_arms": {r["arm"]: {"std_ratio_vs_ppo": r["std_ratio_vs_ppo"],
                                      "std_ratio_ci": r["std_ratio_ci"]} for r in others}}
    hid = "x".join(str(h) for h in pph["config"].get("hidden_sizes", []))
    computed = (f"{pph['n_seeds']} seeds x {pph['config'].get('total_steps')} steps, "
                f"{hid} {pph['config'].get('activation')} networks; PPO+H = {pph['arm']} "
                "(stage 2's pick); std ddof 1, BCa bootstrap CI over seeds (docs/results/"
                "table2.md)")
    return claim_row(cid, sec, says, computed, nums, summ, verdict)


def gait_row(task: str, rows: list[dict[str, Any]]) -> dict[str, Any]:
    """``table2_gaits_<task>``: every PPO+H seed shows the stationary gait (Sec. 5.4)."""
    env = GYM_IDS[task]
    stationary = POLICIES[task][0]
    ppo = _row_of(rows, env, lambda c: _is_plain(c, "ppo"))
    pph = _row_of(rows, env, lambda c: _matches(c, PPO_H))
    paper = pph["paper"] if pph is not None else None
    counts_p = (", ".join(f"{n} {c}" for n, c in zip(paper["policies"], paper["counts"],
                                                       strict=True)) if paper else "")
    says = (f"PPO+H (K = 16) converges to the stationary gait '{stationary}' on {task}"
            + (f" (Table 2: {counts_p})" if counts_p else ""))
    cid, sec = f"table2_gaits_{task.lower()}", "Sec. 5.4, Table 2"
    if pph is None or not pph.get("gait_counts"):
        why = (f"no finished {env} run of PPO+H yet" if pph is None
               else f"no gait labels for {env} (kspin.deep.gaits)")
        return claim_row(cid, sec, says, "-", {}, "-", "-", status=f"not computed: {why}")
    got = pph["gait_counts"]
    n_stat = got.get(stationary, 0)
    fmt = lambda c: ", ".join(f"{k} {v}" for k, v in c.items()) if c else "n/a"  # noqa: E731
    summ = (f"PPO+H: {fmt(got)} of {pph['n_seeds']}; PPO: "
            f"{fmt(ppo['gait_counts']) if ppo else 'n/a'}")
    if n_stat == pph["n_seeds"]:
        verdict = f"holds ({n_stat}/{pph['n_seeds']} {stationary})"
    else:
        verdict = f"does not hold: {n_stat}/{pph['n_seeds']} seeds {stationary}"
        if ppo and ppo.get("gait_counts"):
            verdict += f" (PPO {ppo['gait_counts'].get(stationary, 0)}/{ppo['n_seeds']})"
    nums = {"env": env, "stationary": stationary, "ppo_h": got,
            "ppo": ppo["gait_counts"] if ppo else None,
            "paper": dict(zip(paper["policies"], paper["counts"], strict=True)) if paper else None}
    return claim_row(cid, sec, says, "gait of each seed's test episodes (kspin.deep.gaits, "
                     "majority label)", nums, summ, verdict)


def ddpg_row(task: str, rows: list[dict[str, Any]]) -> dict[str, Any]:
    """``fig4_ddpg_<task>``: DDPG+H highest return and smallest spread of the DDPG family."""
    env = GYM_IDS[task]
    says = ("DDPG+H achieves the highest cumulative rewards (of DDPG, DDPG+PER, DDPG+H) with "
            f"variances much smaller than DDPG's and DDPG+PER's (Fig. 4; {task})")
    cid, sec = f"fig4_ddpg_{task.lower()}", "Sec. 5.3, Fig. 4"
    ddpg = _row_of(rows, env, lambda c: _is_plain(c, "ddpg"))
    per = _row_of(rows, env, lambda c: resolve_algo(c) == "ddpg-per"
                  and float(c.get("lam", 0.0)) == 0.0)
    dh = [r for r in rows if r["env"] == env and _matches(r["config"], DDPG_H)]
    if ddpg is None or per is None or not dh:
        missing = [n for n, r in (("DDPG", ddpg), ("DDPG+PER", per), ("DDPG+H", dh)) if not r]
        return claim_row(cid, sec, says, "-", {}, "-", "-", status="not computed: no "
                         f"finished {env} run of {', '.join(missing)} yet")
    parts, verdicts, nums = [], [], {"env": env, "ddpg": {}, "ddpg_per": {}, "ddpg_h": {}}
    for name, r in (("DDPG", ddpg), ("DDPG+PER", per)):
        parts.append(f"{name} {r['mean']:.1f} ± {r['std']:.1f} ({r['n_seeds']} seeds)")
        nums["ddpg" if name == "DDPG" else "ddpg_per"] = {k: r[k] for k in ("mean", "std",
                                                                            "n_seeds")}
    for r in dh:
        vs = {}
        for name, base in (("DDPG", ddpg), ("DDPG+PER", per)):
            c = compare(base["per_seed_means"], r["per_seed_means"], CONFIDENCE,
                        DEFAULT_RESAMPLES, rng=RNG)
            vs[name] = {"mean_diff": c.mean_diff, "mean_diff_ci": c.mean_diff_ci.to_dict(),
                        "std_ratio": c.std_ratio, "std_ratio_ci": c.std_ratio_ci.to_dict()}
        nums["ddpg_h"][r["arm"]] = {"mean": r["mean"], "std": r["std"],
                                    "n_seeds": r["n_seeds"], "against": vs}
        parts.append(f"{r['arm']} {r['mean']:.1f} ± {r['std']:.1f}: " + "; ".join(
            f"vs {n} mean {v['mean_diff']:+.1f} (CI {_fmt_ci(v['mean_diff_ci'], 1)}), std "
            f"ratio {v['std_ratio']:.2f} (CI {_fmt_ci(v['std_ratio_ci'])})"
            for n, v in vs.items()))
        higher = all(v["mean_diff_ci"]["low"] > 0 for v in vs.values())
        lower = all(v["mean_diff_ci"]["high"] < 0 for v in vs.values())
        tighter = all(v["std_ratio_ci"]["high"] < 1 for v in vs.values())
        wider = any(v["std_ratio_ci"]["low"] > 1 for v in vs.values())
        if higher and tighter:
            verdicts.append(f"holds for {r['arm']}")
        elif lower or wider:
            verdicts.append(f"does not hold for {r['arm']}: "
                            + ("lower return" if lower else "")
                            + (" and " if lower and wider else "")
                            + ("a wider spread" if wider else ""))
        else:
            verdicts.append(f"not shown for {r['arm']}: the intervals overlap 0 (mean) or "
                            "1 (std ratio)")
    return claim_row(cid, sec, says, "BCa bootstrap CIs over seeds, seeds resampled "
                     "independently per arm", nums, "; ".join(parts), "; ".join(verdicts))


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


def hvalue_rows(records: Sequence[RunRecord]) -> list[dict[str, Any]]:
    """``fig6_hvalue`` and ``sec53_stationary_low_h`` from the runs' metrics and gaits."""
    per_arm: dict[tuple[str, str], dict[str, Any]] = {}
    for (env, label), recs in group_arms([r for r in records if r.finished]).items():
        if resolve_algo(recs[0].config) not in ("ppo", "ddpg", "ddpg-per"):
            continue
        first, last, gaits = [], [], []
        for rec in recs:
            try:
                _, vals = curves(rec, "charts/hvalue")
            except ValueError:
                continue
            f, la = _ends(vals)
            first.append(f)
            last.append(la)
            gaits += _labels(rec)
        if first:
            per_arm[(env, label)] = {"first": np.concatenate(first),
                                     "last": np.concatenate(last), "gaits": gaits,
                                     "lam": float(recs[0].config.get("lam", 0.0)),
                                     "h_reward_norm": recs[0].config.get("h_reward_norm")}
    return [_falls_row(per_arm), _stationary_row(per_arm)]


def _falls_row(per_arm: dict[tuple[str, str], dict[str, Any]]) -> dict[str, Any]:
    says = ("The H value (eq. (7) on D2's windows) falls during training: the trained "
            "agents converge to policies with small H-values (Fig. 6, averaged over 20 runs)")
    cid, sec = "fig6_hvalue", "App. H.2, Fig. 6"
    h_arms = {k: v for k, v in per_arm.items() if v["lam"] > 0}
    if not h_arms:
        return claim_row(cid, sec, says, "-", {}, "-", "-",
                         status="not computed: no finished H-term run with charts/hvalue")
    nums, parts, falls, rises = {}, [], [], []
    for (env, label), a in sorted(h_arms.items()):
        ok = np.isfinite(a["first"]) & np.isfinite(a["last"])
        fell = int((a["last"][ok] < a["first"][ok]).sum())
        n = int(ok.sum())
        m0, m1 = float(np.mean(a["first"][ok])), float(np.mean(a["last"][ok]))
        norm = {"none": "raw"}.get(a["h_reward_norm"], a["h_reward_norm"])
        nums[f"{env} | {label}"] = {"seeds": n, "fell": fell, "mean_first": m0,
                                    "mean_last": m1, "h_reward_norm": norm}
        parts.append(f"{env} {label}: {m0:.2f} -> {m1:.2f}, fell in {fell}/{n} seeds")
        (falls if 2 * fell > n else rises).append((f"{env} {label}", norm, fell == n))
    if not rises and all(every for _, _, every in falls):
        verdict = "holds (in every seed of every H-term arm)"
    elif not rises:
        verdict = "holds only when read as 'in most seeds' (see the numbers)"
    elif not falls:
        verdict = "does not hold: the H value rises in most seeds of every H-term arm"
    else:
        up, down = {x[1] for x in rises}, {x[1] for x in falls}
        verdict = ("holds only when the H-term's rewards are " + " or ".join(sorted(down))
                   + " (" if not up & down else "holds only when the arm is one of ")
        verdict += ", ".join(x[0] for x in falls) + (")" if not up & down else "")
        verdict += "; it rises in most seeds of " + ", ".join(
            f"{x[0]} ({x[1]} rewards)" for x in rises)
    computed = (f"per seed: mean of charts/hvalue over the first and the last "
                f"{H_END_FRACTION:.0%} of logged iterations (H in the H-term's own reward "
                "units: raw, scaled or min-max)")
    return claim_row(cid, sec, says, computed, nums, "; ".join(parts), verdict)


def _stationary_row(per_arm: dict[tuple[str, str], dict[str, Any]]) -> dict[str, Any]:
    says = "The stationary policies have relatively lower H-values (Sec. 5.3, App. H)"
    cid, sec = "sec53_stationary_low_h", "Sec. 5.3"
    nums, parts, verdicts = {}, [], []
    for (env, label), a in sorted(per_arm.items()):
        task = paper_task(env)
        if task is None:
            continue
        stationary = POLICIES[task][0]
        g = np.asarray([x == stationary for x in a["gaits"]])
        known = np.asarray([x is not None for x in a["gaits"]])
        last = a["last"]
        ok = known & np.isfinite(last)
        yes, no = last[ok & g], last[ok & ~g]
        if len(yes) < 2 or len(no) < 2:
            continue
        c = compare(no, yes, CONFIDENCE, DEFAULT_RESAMPLES, rng=RNG)
        ci = c.mean_diff_ci.to_dict()
        nums[f"{env} | {label}"] = {"stationary": stationary, "n_stationary": len(yes),
                                    "n_other": len(no), "h_stationary": float(yes.mean()),
                                    "h_other": float(no.mean()), "diff": c.mean_diff,
                                    "diff_ci": ci}
        parts.append(f"{env} {label}: {stationary} {yes.mean():.2f} ({len(yes)} seeds), "
                     f"others {no.mean():.2f} ({len(no)}), difference {c.mean_diff:+.2f} "
                     f"(CI {_fmt_ci(ci)})")
        verdicts.append("lower" if ci["high"] < 0 else "higher" if ci["low"] > 0 else "same")
    if not verdicts:
        return claim_row(cid, sec, says, "-", {}, "-", "-", status="not computed: no arm "
                         "with at least two seeds of the stationary gait and two of others")
    computed = ("per arm with >= 2 seeds on each side: final H value (last "
                f"{H_END_FRACTION:.0%} of iterations) of the seeds whose test episodes are "
                "the stationary gait minus that of the others; BCa bootstrap CI")
    if all(v == "lower" for v in verdicts):
        verdict = f"holds (in all {len(verdicts)} arms with both kinds of seeds)"
    elif "higher" in verdicts:
        verdict = (f"does not hold: higher in {verdicts.count('higher')} of {len(verdicts)} "
                   f"arms, lower in {verdicts.count('lower')} (see the numbers)")
    elif "lower" in verdicts:
        verdict = (f"not shown: lower in {verdicts.count('lower')} of {len(verdicts)} arms, "
                   "no difference shown in the others")
    else:
        verdict = "not shown: no arm's interval excludes 0"
    return claim_row(cid, sec, says, computed, nums, "; ".join(parts), verdict)


# ---------------------------------------------------------------------------------------


def empirical_rows(records: Sequence[RunRecord], n_resamples: int = DEFAULT_RESAMPLES
                   ) -> list[dict[str, Any]]:
    """Every empirical row, Table 2's task order; rows without runs marked not computed."""
    rows = build_table(records, n_resamples)["rows"] if records else []
    out = [std_row(t, rows) for t in TASKS]
    out += [gait_row(t, rows) for t in TASKS]
    out += [ddpg_row(t, rows) for t in DDPG_TASKS]
    out += hvalue_rows(records)
    return out
