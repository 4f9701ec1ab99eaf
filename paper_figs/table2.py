#!/usr/bin/env python3
"""Table 2 / Table 8 regenerated from run directories: per task and arm, mean ± std over seeds.

    python paper_figs/table2.py RUN_OR_SWEEP_DIR... [--out docs/results/table2]
        [--n-resamples 9999] [--section TITLE DIR... ]...

Writes ``OUT.md`` and ``OUT.json`` (``--out docs/results/table2`` -> ``docs/results/table2.md``
and ``docs/results/table2.json``). Inputs: run directories, sweep directories (``index.json``)
or folders of run directories (``kspin.deep.results.find_runs``). Runs of one task with the
same setup are pooled into one arm (``arms.paper_arms``: ``kspin.deep.results.group_arms``
under the arm names of ``paper_figs/arms.py``).

Per task (env id) and arm, as the paper's Tables 2 and 8: the policy types (counted from
``eval["seeds"][s]["gait"]["label"]`` where every seed has one, the labels of
``kspin.deep.gaits``; "not classified" otherwise), the number of seeds, mean ± std over seeds of each seed's
mean test return (std ddof = 1), and against the task's baseline arm (PPO: algo ``ppo``,
lam 0; DDPG: algo ``ddpg``, lam 0, no PER) the std ratio and the std reduction
``100 * (1 - ratio)`` in percent, and the mean difference, each with a BCa bootstrap 95% CI
over seeds (``kspin.deep.stats.compare``, rng 0). The paper's numbers
(``paper_figs/paper_numbers.py``) stand beside each PPO / PPO+H arm of a paper task: Table 2,
or Table 8 for runs with D2 capacity 800. Each row names the ``--preset`` its runs used
(:func:`preset_of`: ``paper``, ``cleanrl`` or ``custom`` with the keys that differ). An arm
with fewer seeds than its baseline (half of a split point finished, say) says so in its
seeds cell ("10 of the baseline's 20") and in ``baseline_n_seeds``: its comparisons are
interim. Unfinished runs (no ``eval.json``) are listed separately. The JSON is strict (no NaN: null).

Family-wise view (:func:`std_family`): the arm ``arms.PPO_H`` (the audit's "PPO+H") against
PPO on every paper task that has both is one family of std-ratio tests (does the ratio's
CI exclude 1?). Besides each task's 95% CI it gets a Bonferroni-adjusted CI at level
``1 - 0.05 / m`` for the family's m tasks (``kspin.deep.stats.bonferroni_confidence``), from
the same BCa bootstrap (same rng, so the same resamples: only the quantiles move): read
together, the m adjusted intervals miss with probability at most 5%. Bonferroni rather
than Holm, which needs a p-value per task that the BCa intervals do not give; Bonferroni is
the more conservative of the two. The rows of the family carry the adjusted CI in
``std_ratio_ci_familywise`` (``null`` in every other row), the JSON's ``std_ratio_family``
has the family, and the Markdown a section with one line per task and one for the family.
A table without PPO+H (the SAC stages' section) takes as its family the SAC+H arm that
every task with SAC+H runs has, against SAC; a table with neither has no family-wise part.

``--section TITLE DIR...`` (repeatable) adds a section of its own after the main tables:
the runs under its DIRs are built into a table of their own (:func:`build_table`: arms,
baselines, the family-wise view), so that another stage's arms (the paper-preset stage's,
say, whose PPO is another setup than the campaign's) are compared with their own baseline
and keep their plain names; the JSON has them under ``sections`` (``title``, ``paths`` and
the table's keys), the main ``rows`` are as without them. A section DIR holding an
``agreement.json`` (the cross-seed policy agreement of its arms, ``python -m
kspin.deep.agreement --out DIR ...``) adds it beside the std ratio: per row the seeds'
``disagreement`` (mean pairwise action distance on the shared probe states) and, against the
baseline the agreement was measured against, ``agreement_ratio_vs_baseline`` with its bootstrap
CI (:func:`attach_agreement`); a task table shows those columns only where a row has them.

An arm pooled from archived runs whose setups differ in MuJoCo version or torch threads (as
the provenance file beside their stage folders says, ``docs/results/table2/provenance.json``,
``benchmarks/provenance.py``) gets a footnote (†) under its task's table naming each run's
seeds and setup, and so do the comparisons made against it (``pooled_setups`` in the JSON).
An arm whose baseline differs from it in more than the arm's own switch (the H-term, PER),
e.g. other network sizes, has those keys in ``baseline_differs`` and its comparison marked
(‡), with a line under its task's table; the tables published here have none.
"""

from __future__ import annotations

import argparse
import json
import math
import shlex
import sys
import time
from collections import Counter
from collections.abc import Sequence
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))  # arms, paper_numbers, as a script

from arms import PPO_H, arm_label, is_baseline, matches_arm, paper_arms  # noqa: E402
from paper_numbers import (  # noqa: E402
    PAPER_GYM_VERSION,
    PAPER_LAM,
    STD_REDUCTION_QUOTED,
    TABLE2,
    TABLE8,
    TASKS,
    paper_entry,
    paper_task,
    std_reductions,
)

import kspin.deep.algos  # noqa: E402, F401 (registers the algorithms and their aliases)
from kspin.deep.algorithm import ALIASES  # noqa: E402
from kspin.deep.config import ADDED_FIELDS  # noqa: E402
from kspin.deep.registry import algorithm_for  # noqa: E402
from kspin.deep.results import (  # noqa: E402
    BOOKKEEPING_KEYS,
    HTERM_KEYS,
    RunRecord,
    algo_of,
    differing_keys,
    find_runs,
    lam_of,
)
from kspin.deep.stats import (  # noqa: E402
    DEFAULT_RESAMPLES,
    STD_DDOF,
    Comparison,
    Interval,
    bonferroni_confidence,
    compare,
    seed_means,
    std_ratio_ci,
    summarize,
)
from kspin.validation import invalid  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
RNG = 0
CONFIDENCE = 0.95
NOT_CLASSIFIED = "not classified"
# keys that may differ between an arm and its baseline without counting as a mismatch
_PER_KEYS = frozenset({"per_alpha", "per_beta0", "per_eps"})  # DDPG+PER's own settings
_BASELINE_FREE = HTERM_KEYS | {"prioritized_replay"} | _PER_KEYS
# keys a row's preset is not read from: the task, the run's length and evaluation, the arm's
# own switches (the H-term, PER on or off: the arm label names them) and bookkeeping (DDPG's
# steps_per_iteration: one metrics row and the checkpoint grain, not the training)
_PRESET_FREE = BOOKKEEPING_KEYS | HTERM_KEYS | {
    "algo", "env_id", "env_kwargs", "max_episode_steps", "total_steps", "eval_episodes",
    "gait_episodes", "prioritized_replay", "steps_per_iteration"}
CUSTOM = "custom"
# the provenance file beside an archive's stage folders (benchmarks/provenance.py) and the
# setup facts in it that make runs pooled into one arm differ in more than round-off
PROVENANCE = "provenance.json"
PROVENANCE_SCHEMA = "kspin-campaign-provenance/"
MIXED = "†"
UNLIKE = "‡"
"""The mark of a row whose baseline differs from it in more than the arm's own switch."""


def _setup_of(path: Path, cache: dict[Path, dict[str, Any] | None]) -> dict[str, Any] | None:
    """MuJoCo version and torch threads of an archived run (``<archive>/<stage>/<point>``)
    from ``<archive>/provenance.json``; None where there is no such file or entry, or a value
    is unknown."""
    file = path.parent.parent / PROVENANCE
    if file not in cache:
        data = json.loads(file.read_text()) if file.is_file() else None
        ok = isinstance(data, dict) and str(data.get("schema", "")).startswith(PROVENANCE_SCHEMA)
        cache[file] = data if ok else None
    data = cache[file]
    point = None if data is None else \
        data["stages"].get(path.parent.name, {}).get("points", {}).get(path.name)
    if point is None:
        return None
    setup = {"mujoco": point["stack"]["mujoco"]["value"],
             "torch_threads": point["run"]["torch_threads"]["value"]}
    if any(v is None for v in setup.values()):
        return None
    return {**setup, "provenance": _shown(file)}


def pooled_setups(arms: dict[tuple[str, str], list[RunRecord]]) -> list[dict[str, Any]]:
    """The arms pooled from runs of different setups (MuJoCo version, torch threads)."""
    cache: dict[Path, dict[str, Any] | None] = {}
    out = []
    for (env, label), recs in arms.items():
        setups = [_setup_of(r.path, cache) for r in recs]
        if len(recs) < 2 or any(s is None for s in setups):
            continue
        if len({(s["mujoco"], s["torch_threads"]) for s in setups if s}) < 2:
            continue
        out.append({"env": env, "arm": label, "runs": [
            {"run": _shown(r.path), "seeds": r.seeds, **(s or {})}
            for r, s in sorted(zip(recs, setups, strict=True), key=lambda rs: rs[0].seeds)]})
    return out


# ---------------------------------------------------------------------------------------
# the table as data


def _finite(x: float | None) -> float | None:
    return None if x is None or not math.isfinite(x) else float(x)


def _arm_seeds(env: str, arm: str, recs: list[RunRecord]) -> tuple[list[int], list[float],
                                                                   list[str | None]]:
    """Seeds, per-seed mean test returns and gait labels of an arm's finished runs, by seed."""
    got: dict[int, tuple[float, str | None, Path]] = {}
    for rec in recs:
        assert rec.eval is not None
        try:
            seeds, means = seed_means(rec.eval)
        except ValueError as e:
            raise invalid("eval", str(rec.path / "eval.json"), "an eval.json as "
                          "kspin.deep.evaluate writes it", got=f"{str(rec.path)!r} ({e})") from None
        for s, m in zip(seeds, means, strict=True):
            if s in got:
                raise invalid("paths", str(rec.path), f"each seed of an arm in one run only "
                              f"({arm} on {env})", got=f"seed {s} in both {str(got[s][2])!r} "
                              f"and {str(rec.path)!r}")
            rec_s = rec.eval["seeds"].get(str(s), {})
            gait = rec_s.get("gait") if isinstance(rec_s, dict) else None
            label = gait.get("label") if isinstance(gait, dict) else None
            got[s] = (float(m), None if label is None else str(label), rec.path)
    order = sorted(got)
    return order, [got[s][0] for s in order], [got[s][1] for s in order]


def _gait_counts(labels: list[str | None]) -> dict[str, int] | None:
    if not labels or all(x is None for x in labels):
        return None
    counts: dict[str, int] = {}
    for x in labels:
        key = NOT_CLASSIFIED if x is None else x
        counts[key] = counts.get(key, 0) + 1
    return dict(sorted(counts.items(), key=lambda kv: (-kv[1], kv[0])))


def _baseline_of(config: dict[str, Any], candidates: list[tuple[str, dict[str, Any]]]
                 ) -> str | None:
    """The baseline arm of a config among ``(label, config)`` candidates of its task: same
    algorithm family, lam 0, no PER; of several, the one whose setup differs least."""
    algo = algo_of(config)
    family = "ddpg" if algo == "ddpg-per" else algo
    best: tuple[int, str] | None = None
    for label, cfg in candidates:
        if algo_of(cfg) != family or not is_baseline(cfg):
            continue
        n_diff = len(baseline_differences(config, cfg))
        if best is None or (n_diff, label) < best:
            best = (n_diff, label)
    return None if best is None else best[1]


def baseline_differences(config: dict[str, Any], base: dict[str, Any]) -> list[str]:
    """The keys, outside the arm's own switches (H-term, PER), in which an arm's setup
    differs from its baseline's: empty where the comparison is of the arm's switch alone."""
    return differing_keys(config, base, ignore=_BASELINE_FREE)


def preset_of(config: dict[str, Any]) -> dict[str, Any]:
    """The named preset (``--preset``) of the algorithm's config class that a run used.

    The run's config is compared with each preset on every key but the task, the run length
    and evaluation, the arm's own switches (H-term keys, ``prioritized_replay``) and
    bookkeeping; the preset that agrees on all of them is ``name``. None agreeing gives
    ``name = "custom"`` and, in ``differs``, the keys where the closest preset (fewest
    differing keys; the first in ``PRESETS`` order on a tie) differs. A run written before a
    field existed has that field's old meaning (``kspin.deep.config.ADDED_FIELDS``).
    """
    algo = algo_of(config)
    cls = algorithm_for(ALIASES.get(algo, (algo, {}))[0]).config_class
    have = {**ADDED_FIELDS, **config}
    skip = _PRESET_FREE | (set() if have.get("prioritized_replay") or algo == "ddpg-per"
                           else _PER_KEYS)  # PER's settings do nothing with PER off
    best: tuple[str, list[str]] | None = None
    for name in cls.PRESETS:
        ref = json.loads(cls.preset(name).to_json())
        differs = sorted(k for k in ref if k not in skip
                         and json.dumps(have.get(k), sort_keys=True)
                         != json.dumps(ref[k], sort_keys=True))
        if not differs:
            return {"name": name, "differs": [], "closest": name}
        if best is None or len(differs) < len(best[1]):
            best = (name, differs)
    assert best is not None  # every config class has the paper preset
    return {"name": CUSTOM, "differs": best[1], "closest": best[0]}


def _paper_for(env: str, config: dict[str, Any]) -> dict[str, Any] | None:
    task = paper_task(env)
    if task is None or algo_of(config) != "ppo":
        return None
    lam = float(config.get("lam", 0.0))
    if lam == 0.0:
        entry = paper_entry(task, None)
    else:
        entry = paper_entry(task, int(config.get("k", 0)), int(config.get("d2_capacity", 1000)))
    if entry is None:
        return None
    same = True
    if lam > 0:
        gamma = float(config.get("gamma", 0.99))
        h_gamma = config.get("h_gamma")
        same = (math.isclose(lam, PAPER_LAM) and config.get("h_reward_norm", "none") == "none"
                and (h_gamma is None or math.isclose(float(h_gamma), gamma))
                and int(config.get("d2_capacity", 1000)) == entry["d2_capacity"])
    entry["same_h_setting"] = same
    entry["gym_version"] = PAPER_GYM_VERSION
    return entry


def _ci(iv: Interval) -> dict[str, Any]:
    return iv.to_dict()


def _shown(path: Path) -> str:
    """A run's path relative to the working directory where it lies below it."""
    try:
        return str(path.relative_to(Path.cwd().resolve()))
    except ValueError:
        return str(path)


def ci_side(ci: dict[str, Any] | None, value: float = 1.0) -> str:
    """Where an interval (``Interval.to_dict()``, a null bound infinite) lies against
    ``value``: ``"below"``, ``"above"``, ``"contains"``, or ``"undefined"`` (no interval)."""
    if not ci or ci.get("method") is None:
        return "undefined"
    lo = -math.inf if ci.get("low") is None else float(ci["low"])
    hi = math.inf if ci.get("high") is None else float(ci["high"])
    return "below" if hi < value else "above" if lo > value else "contains"


def _family_members(rows: list[dict[str, Any]]
                    ) -> tuple[list[dict[str, Any]], str, str, list[str]]:
    """The rows of the family-wise view, its arm's label and its baseline's name: the
    ``arms.PPO_H`` rows against PPO where the table has any; else, for SAC (stages S1 and
    S2, ``benchmarks/sac/``), the SAC+H arm that every paper task with SAC+H rows has (as
    ``empirical_claims.sac_rows`` picks it); else none. Last, the tasks left out because
    two setups of the PPO+H arm ran there (neither is taken)."""
    ppo = [r for r in rows if paper_task(r["env"]) is not None and r["baseline"] is not None
           and algo_of(r["config"]) == "ppo" and matches_arm(r["config"], PPO_H)]
    if ppo:  # a task with two such setups is left out (ambiguous_envs), not counted twice
        per_env = Counter(r["env"] for r in ppo)
        return ([r for r in ppo if per_env[r["env"]] == 1], arm_label(PPO_H), "PPO",
                sorted(e for e, n in per_env.items() if n > 1))
    sach = [r for r in rows if paper_task(r["env"]) is not None and r["baseline"] is not None
            and algo_of(r["config"]) == "sac" and lam_of(r["config"]) > 0.0]
    arm = common_arm(sach)
    if arm is not None:
        return [r for r in sach if r["arm"] == arm], arm, "SAC", []
    return [], arm_label(PPO_H), "PPO", []


def common_arm(rows: list[dict[str, Any]]) -> str | None:
    """The one arm label that every task (env) of ``rows`` has, or ``None`` where no label
    or more than one is common to them all (the SAC+H arm that stages S1 and S2 share)."""
    envs = {r["env"] for r in rows}
    common = set.intersection(*[{r["arm"] for r in rows if r["env"] == e} for e in envs]) \
        if envs else set()
    return next(iter(common)) if len(common) == 1 else None


def std_family(rows: list[dict[str, Any]], n_resamples: int = DEFAULT_RESAMPLES
               ) -> dict[str, Any]:
    """The family-wise view of the H-term arm's std ratio (the module docstring): one entry
    per paper task with an ``arms.PPO_H`` row and a PPO baseline row, in Table 2's task order;
    in a table without PPO+H, the SAC+H arm every task with SAC+H has against SAC
    (:func:`_family_members`); ``n_tests`` 0 where there is neither.

    Sets ``std_ratio_ci_familywise`` of those rows; returns ``{"arm", "method",
    "confidence", "per_test_confidence", "n_tests", "tasks": [...], "n_below",
    "n_below_familywise", "n_above", "n_above_familywise", "chance_one_by_chance"}``, each
    task ``{"env", "task", "n_seeds", "baseline_n_seeds", "std_ratio", "std_ratio_ci",
    "per_task", "std_ratio_ci_familywise", "familywise", "ppo_mean", "paper_ppo_mean",
    "ppo_share_of_paper"}`` (``per_task`` and ``familywise``: :func:`ci_side` against 1).
    """
    by_key = {(r["env"], r["arm"]): r for r in rows}
    members, arm, base_name, ambiguous = _family_members(rows)
    m = len(members)
    conf = bonferroni_confidence(CONFIDENCE, max(m, 1))
    tasks = []
    for r in members:
        base = by_key[(r["env"], r["baseline"])]
        a, b = base["per_seed_means"], r["per_seed_means"]
        r["std_ratio_ci_familywise"] = _ci(std_ratio_ci(a, b, conf, n_resamples, rng=RNG))
        # the percentile intervals of the same resamples, per task and family-wise: how much
        # the reading depends on BCa's corrections (large at 99.17% on a two-mode sample)
        pct = {lvl: _ci(std_ratio_ci(a, b, lvl, n_resamples, rng=RNG, method="percentile"))
               for lvl in (CONFIDENCE, conf)}
        task = paper_task(r["env"])
        assert task is not None
        paper_ppo = paper_entry(task, None) if base_name == "PPO" else None
        share = (None if paper_ppo is None or base["mean"] is None
                 else base["mean"] / paper_ppo["mean"])
        tasks.append({
            "env": r["env"], "task": task, "n_seeds": r["n_seeds"],
            "baseline_n_seeds": base["n_seeds"], "std_ratio": r["std_ratio_vs_ppo"],
            "std_ratio_ci": r["std_ratio_ci"], "per_task": ci_side(r["std_ratio_ci"]),
            "std_ratio_ci_familywise": r["std_ratio_ci_familywise"],
            "familywise": ci_side(r["std_ratio_ci_familywise"]),
            "std_ratio_ci_percentile": pct[CONFIDENCE],
            "per_task_percentile": ci_side(pct[CONFIDENCE]),
            "std_ratio_ci_familywise_percentile": pct[conf],
            "familywise_percentile": ci_side(pct[conf]), "ppo_mean": base["mean"],
            "paper_ppo_mean": None if paper_ppo is None else paper_ppo["mean"],
            "ppo_share_of_paper": share})
    count = lambda key, side: sum(t[key] == side for t in tasks)  # noqa: E731
    return {"arm": arm, "baseline_name": base_name, "method": "Bonferroni",
            "ambiguous_envs": ambiguous,
            "confidence": CONFIDENCE,
            "per_test_confidence": conf, "n_tests": m, "tasks": tasks,
            "n_below": count("per_task", "below"),
            "n_below_familywise": count("familywise", "below"),
            "n_above": count("per_task", "above"),
            "n_above_familywise": count("familywise", "above"),
            "n_below_percentile": count("per_task_percentile", "below"),
            "n_above_percentile": count("per_task_percentile", "above"),
            "n_below_familywise_percentile": count("familywise_percentile", "below"),
            "n_above_familywise_percentile": count("familywise_percentile", "above"),
            "chance_one_by_chance": 1.0 - CONFIDENCE ** m}


AGREEMENT = "agreement.json"
"""The file ``kspin.deep.agreement`` writes into its ``--out`` directory."""


def _is_num(x: Any) -> bool:
    """A number that is not a bool, inf and nan included: unlike
    :func:`kspin.deep.config.is_num`. (A ratio over a baseline whose seeds all agree,
    disagreement 0, is inf or nan; the report records it as null, which
    :func:`_valid_report` accepts too.)"""
    return isinstance(x, (int, float)) and not isinstance(x, bool)


def _valid_report(rep: Any) -> bool:
    """Whether ``rep`` has the shape of kspin.deep.agreement's report, as far as
    :func:`attach_agreement` reads it."""
    if not (isinstance(rep, dict) and isinstance(rep.get("baseline"), str)
            and isinstance(rep.get("arms"), dict) and isinstance(rep.get("against_baseline"), dict)
            and rep["baseline"] in rep["arms"]):
        return False
    arms_ok = all(isinstance(a, dict) and isinstance(a.get("run_dir"), str)
                  and _is_num(a.get("disagreement"))
                  and isinstance(a.get("seeds"), list) and all(_is_num(s) for s in a["seeds"])
                  for a in rep["arms"].values())
    cmps_ok = all(name in rep["arms"] and isinstance(c, dict)  # ratio: null where not finite
                  and (c.get("ratio") is None or _is_num(c.get("ratio")))
                  and _is_num(c.get("n_probe_states")) and isinstance(c.get("ratio_ci"), dict)
                  and {"low", "high", "method"} <= set(c["ratio_ci"])
                  for name, c in rep["against_baseline"].items())
    return arms_ok and cmps_ok


def agreement_reports(paths: Sequence[Path]) -> list[tuple[Path, dict[str, Any]]]:
    """Every ``agreement.json`` directly in ``paths``, read as data (JSON) and checked for
    the keys :func:`attach_agreement` uses (a ``ValueError`` naming the file otherwise)."""
    out = []
    for d in paths:
        f = Path(d) / AGREEMENT
        if not f.is_file():
            continue
        try:
            rep = json.loads(f.read_text())
        except (OSError, UnicodeDecodeError, json.JSONDecodeError):
            rep = None
        if not _valid_report(rep):
            raise invalid("paths", str(f), "an agreement.json written by kspin.deep.agreement "
                          "(baseline; arms with run_dir, seeds and disagreement; "
                          "against_baseline with ratio, ratio_ci and n_probe_states)")
        out.append((f, rep))
    return out


def _run_dir_of(f: Path, run_dir: str) -> Path:
    """An agreement's ``run_dir`` (as given to its command line: absolute, or relative to
    the directory it ran in, the repository root in docs/results.md's commands), resolved:
    the first of that path from here and that path from the file's own directory that
    exists, else its name beside the file (an archive moved with its agreement)."""
    p = Path(run_dir)
    for c in ([p] if p.is_absolute() else [p, f.parent / p]) + [f.parent / p.name]:
        if c.is_dir():
            return c.resolve()
    return p.resolve()


def attach_agreement(rows: list[dict[str, Any]], paths: Sequence[Path]) -> None:
    """Add the cross-seed policy agreement of ``paths``' ``agreement.json`` files to the rows
    whose runs it measured (matched by run directory, the seeds checked): ``disagreement``,
    and for an arm compared with the same baseline run as the agreement's,
    ``agreement_ratio_vs_baseline``, ``agreement_ratio_ci`` and ``agreement_probe_states``, the
    disagreement of random actions on the task (``agreement_uniform``: the report's scale,
    where it has one) and the file in ``agreement_file`` (rows left without: ``None``). A pooled arm (several runs) is
    left without. An agreement.json that matches no row, or an arm measured on other seeds
    than its row's, is refused (``ValueError`` naming the file)."""
    for r in rows:
        r.setdefault("disagreement", None)
        r.setdefault("agreement_ratio_vs_baseline", None)
        r.setdefault("agreement_ratio_ci", None)
        r.setdefault("agreement_probe_states", None)
        r.setdefault("agreement_uniform", None)
        r.setdefault("agreement_file", None)
    by_arm = {(r["env"], r["arm"]): r for r in rows}
    for f, rep in agreement_reports(paths):
        arm_of = {_run_dir_of(f, a["run_dir"]): name for name, a in rep["arms"].items()}
        base_dir = _run_dir_of(f, rep["arms"][rep["baseline"]]["run_dir"])
        matched = 0
        for r in rows:
            names = {arm_of[k] for k in (Path(p).resolve() for p in r["runs"]) if k in arm_of}
            if len(names) != 1 or len(r["runs"]) != 1:
                continue  # not measured, or a pool of runs the agreement did not see as one
            name = names.pop()
            if [int(s) for s in rep["arms"][name]["seeds"]] != list(r["seeds"]):
                raise invalid("paths", str(f), f"an agreement measured on the seeds of the "
                              f"run {r['runs'][0]} ({seed_range(r['seeds'])})",
                              got=f"arm {name!r} on seeds {rep['arms'][name]['seeds']}")
            matched += 1
            r["disagreement"] = _finite(rep["arms"][name]["disagreement"])
            scale = rep.get("scale")
            if isinstance(scale, dict) and _is_num(scale.get("independent_uniform")):
                r["agreement_uniform"] = _finite(scale["independent_uniform"])
            r["agreement_file"] = _shown(f)
            base = by_arm.get((r["env"], r["baseline"])) if r["baseline"] else None
            cmp_ = rep["against_baseline"].get(name)
            if (base is not None and cmp_ is not None
                    and [Path(p).resolve() for p in base["runs"]] == [base_dir]):
                r["agreement_ratio_vs_baseline"] = _finite(cmp_["ratio"])
                r["agreement_ratio_ci"] = cmp_["ratio_ci"]
                r["agreement_probe_states"] = int(cmp_["n_probe_states"])
        if not matched:
            dirs = sorted(a["run_dir"] for a in rep["arms"].values())
            raise invalid("paths", str(f), "an agreement.json whose arms' run_dir are runs of "
                          "this table", got=f"run_dirs {dirs}")


def build_table(records: Sequence[RunRecord], n_resamples: int = DEFAULT_RESAMPLES
                ) -> dict[str, Any]:
    """Rows of Table 2 from run records (see the module docstring); JSON-ready (strict)."""
    if not records:
        raise invalid("paths", [], "at least one kspin.deep run directory", got="no runs")
    finished = [r for r in records if r.finished]
    unfinished = [r for r in records if not r.finished]
    arms = paper_arms(finished)
    per_env: dict[str, list[tuple[str, dict[str, Any]]]] = {}
    for (env, label), recs in arms.items():
        per_env.setdefault(env, []).append((label, recs[0].config))
    data: dict[tuple[str, str], tuple[list[int], list[float], list[str | None]]] = {
        key: _arm_seeds(key[0], key[1], recs) for key, recs in arms.items()}

    def env_order(env: str) -> tuple[int, str]:
        task = paper_task(env)
        return (TASKS.index(task) if task is not None else len(TASKS), env)

    rows: list[dict[str, Any]] = []
    for key in sorted(arms, key=lambda kv: env_order(kv[0])):  # stable: arm order kept
        env, label = key
        recs = arms[key]
        seeds, means, gaits = data[key]
        config = dict(recs[0].config)
        config["seeds"] = seeds
        summ = summarize(means, CONFIDENCE, n_resamples, rng=RNG)
        base = None if is_baseline(config) else _baseline_of(config, per_env[env])
        cmp_: Comparison | None = None
        base_n: int | None = None
        if base is not None:
            base_n = len(data[(env, base)][0])
            cmp_ = compare(data[(env, base)][1], means, CONFIDENCE, n_resamples, rng=RNG)
        rows.append({
            "env": env,
            "arm": label,
            "is_baseline": is_baseline(config),
            "baseline": base,
            "baseline_n_seeds": base_n,
            "baseline_differs": (None if base is None else baseline_differences(
                config, dict(arms[(env, base)][0].config))),
            "config": config,
            "preset": preset_of(config),
            "runs": [_shown(r.path) for r in recs],
            "n_seeds": len(seeds),
            "seeds": seeds,
            "per_seed_means": means,
            "mean": _finite(summ.mean),
            "std": _finite(summ.std),
            "summary": summ.to_dict(),
            "gait_counts": _gait_counts(gaits),
            "std_ratio_vs_ppo": None if cmp_ is None else _finite(cmp_.std_ratio),
            "std_ratio_ci": None if cmp_ is None else _ci(cmp_.std_ratio_ci),
            "std_reduction_pct": None if cmp_ is None else _finite(cmp_.std_reduction_pct),
            "std_reduction_ci": None if cmp_ is None else _ci(cmp_.std_reduction_pct_ci),
            "mean_diff": None if cmp_ is None else _finite(cmp_.mean_diff),
            "mean_diff_ci": None if cmp_ is None else _ci(cmp_.mean_diff_ci),
            "std_ratio_ci_familywise": None,  # set by std_family for PPO+H's rows
            "paper": _paper_for(env, config),
        })
    family = std_family(rows, n_resamples)
    unf = [{
        "path": _shown(r.path),
        "env": r.env_id,
        "arm": arm_label(r.config),
        "seeds": r.seeds,
        "last_step": r.last_step,
        "total_steps": r.config.get("total_steps"),
    } for r in unfinished]
    return {
        "rows": rows,
        "std_ratio_family": family,
        "unfinished": unf,
        "statistic": ("per seed: mean undiscounted return of its deterministic test episodes "
                      "(eval.json); mean and std over seeds (std ddof = "
                      f"{STD_DDOF}); CIs: BCa bootstrap over seeds, {CONFIDENCE:.0%}, "
                      f"{n_resamples} resamples, rng {RNG} (kspin.deep.stats)"),
        "pooled_setups": pooled_setups(arms),
        "paper_std_reduction_quoted_pct": list(STD_REDUCTION_QUOTED),
        "paper_std_reduction_recomputed_pct": {"table2_k16": std_reductions("table2", 16)},
    }


# ---------------------------------------------------------------------------------------
# markdown


def _num(x: float | None, nd: int = 1) -> str:
    if x is None:
        return "n/a"
    if math.isinf(x):
        return "inf" if x > 0 else "-inf"
    return f"{x:.{nd}f}"


def _civ(ci: dict[str, Any] | None, nd: int = 1, shown: str = "BCa") -> str:
    """``[low, high]``, the method named when it is not ``shown`` (the column's)."""
    if ci is None or ci.get("method") is None:
        return "n/a"
    # to_dict() writes an infinite bound as null: the only way a defined interval has one
    lo = "-inf" if ci["low"] is None else _num(ci["low"], nd)
    hi = "inf" if ci["high"] is None else _num(ci["high"], nd)
    tag = "" if ci["method"] == shown else f", {ci['method']}"
    return f"[{lo}, {hi}{tag}]"


def policies_text(counts: dict[str, int] | None) -> str:
    """A row's gait counts as text ("running 6, flipping 4"), or "not classified"."""
    if counts is None:
        return NOT_CLASSIFIED
    return ", ".join(f"{k} {v}" for k, v in counts.items())


def _policies_paper(p: dict[str, Any]) -> str:
    return ", ".join((f"**{n}** {c}" if i == 0 else f"{n} {c}")
                     for i, (n, c) in enumerate(zip(p["policies"], p["counts"], strict=True)))


def _paper_cell(cell: dict[str, Any]) -> str:
    return f"{cell['mean']:.1f} ± {cell['std']:.1f}"


def _seeds_cell(row: dict[str, Any]) -> str:
    """The seeds column: n, and the baseline's n where the arm has fewer seeds."""
    n, base_n = row["n_seeds"], row.get("baseline_n_seeds")
    return f"{n} of the baseline's {base_n}" if base_n is not None and n < base_n else str(n)


def _preset_cell(preset: dict[str, Any]) -> str:
    if preset["name"] != CUSTOM:
        return preset["name"]
    return f"{CUSTOM} (vs {preset['closest']}: {', '.join(preset['differs'])})"


_SIDE = {"below": "below 1: smaller spread", "above": "above 1: larger spread",
         "contains": "contains 1", "undefined": "undefined"}


def family_line(fam: dict[str, Any]) -> str:
    """One sentence on the family-wise view (:func:`std_family`'s result)."""
    m, pct = fam["n_tests"], f"{100 * fam['per_test_confidence']:.2f}%"
    base = fam.get("baseline_name", "PPO")
    left = (f" Left out: {', '.join(fam['ambiguous_envs'])}, where two setups of the arm ran "
            "(neither is taken for the task)." if fam.get("ambiguous_envs") else "")
    if m == 0:
        return ("No family-wise view: no task has both an H-term arm of the family and its "
                "baseline." + left)
    names = lambda key, side: ", ".join(  # noqa: E731
        t["task"] for t in fam["tasks"] if t[key] == side) or "none"
    return (f"Family ({fam['arm']} against {base}, {m} task(s)): the 95% interval excludes 1 on "
            f"{fam['n_below'] + fam['n_above']} of {m} (below: {names('per_task', 'below')}; "
            f"above: {names('per_task', 'above')}); with {m} independent 95% intervals the "
            f"chance that at least one excludes 1 by chance alone is "
            f"{100 * fam['chance_one_by_chance']:.0f}% (1 - 0.95^{m}). Family-wise "
            f"(Bonferroni, {pct} per task, at most 5% chance of any false exclusion): it "
            f"excludes 1 on {fam['n_below_familywise'] + fam['n_above_familywise']} of {m} "
            f"(below: {names('familywise', 'below')}; above: "
            f"{names('familywise', 'above')}). " + (
                "With one task the family-wise interval is the per-task one." if m == 1 else
                f"The family-wise view is the one to read for \"{base}+H reduces the spread "
                f"over the {_NUMBER_WORDS.get(m, str(m))} tasks\".") + left)


_NUMBER_WORDS = {2: "two", 3: "three", 4: "four", 5: "five", 6: "six", 7: "seven", 8: "eight",
                 9: "nine", 10: "ten"}


def _family_markdown(fam: dict[str, Any], level: str = "##") -> list[str]:
    if not fam["tasks"]:  # no family (a section of other arms): no family-wise part
        return []
    pct = f"{100 * fam['per_test_confidence']:.2f}%"
    base = fam.get("baseline_name", "PPO")
    out = [f"{level} Family-wise: {fam['arm']}'s std ratio against {base} over the paper's tasks",
           "",
           f"One test per task (does the std ratio's CI exclude 1?), {fam['n_tests']} in "
           f"all. Per task: the BCa 95% CI of the tables above. Family-wise: "
           f"{fam['method']}, each task's CI at 1 - 0.05 / {fam['n_tests']} = {pct} from "
           "the same bootstrap (same resamples, rng 0), so that all of them hold together "
           "with probability >= 95% (Bonferroni rather than Holm: Holm needs per-task "
           "p-values, which BCa intervals do not give; Bonferroni is the more "
           "conservative). " + ("PPO / paper: our PPO mean over the paper's PPO mean "
                                "(Table 2)." if base == "PPO" else
                                f"{base} / paper: n/a (the paper has no {base})."),
           ""]
    out += [f"| task | seeds ({base}+H / {base}) | std ratio | 95% CI | per task | {pct} CI "
            "(Bonferroni) | family-wise | percentile: 95% CI | percentile: "
            f"{pct} CI | {base} / paper |", "|---|---|---|---|---|---|---|---|---|---|"]
    for t in fam["tasks"]:
        share = "n/a" if t["ppo_share_of_paper"] is None \
            else f"{100 * t['ppo_share_of_paper']:.0f}%"
        out.append(f"| {t['env']} | {t['n_seeds']} / {t['baseline_n_seeds']} "
                   f"| {_num(t['std_ratio'], 2)} | {_civ(t['std_ratio_ci'], 2)} "
                   f"| {_SIDE[t['per_task']]} | {_civ(t['std_ratio_ci_familywise'], 2)} "
                   f"| {_SIDE[t['familywise']]} "
                   f"| {_civ(t.get('std_ratio_ci_percentile'), 2, 'percentile')} "
                   f"| {_civ(t.get('std_ratio_ci_familywise_percentile'), 2, 'percentile')} "
                   f"| {share} |")
    return out + ["", family_line(fam), "", percentile_line(fam), ""]


def percentile_line(fam: dict[str, Any]) -> str:
    """The family-wise view's sentence for the percentile intervals of the same resamples."""
    names = lambda key, side: ", ".join(  # noqa: E731
        t["task"] for t in fam["tasks"] if t.get(key) == side) or "none"
    m = fam["n_tests"]
    n_fw = fam.get("n_below_familywise_percentile", 0) + fam.get("n_above_familywise_percentile",
                                                                 0)
    return ("Sensitivity: the percentile intervals of the same resamples exclude 1 on "
            f"{fam.get('n_below_percentile', 0) + fam.get('n_above_percentile', 0)} of {m} "
            f"tasks per task (below: {names('per_task_percentile', 'below')}; above: "
            f"{names('per_task_percentile', 'above')}) and on {n_fw} of {m} family-wise (below: "
            f"{names('familywise_percentile', 'below')}; above: "
            f"{names('familywise_percentile', 'above')}). BCa is the reported method; where "
            "the two disagree, the reading depends on the interval's construction, not only "
            "on the data.")


def seed_range(seeds: list[int]) -> str:
    if seeds == list(range(seeds[0], seeds[-1] + 1)):
        return f"{seeds[0]}-{seeds[-1]}" if len(seeds) > 1 else str(seeds[0])
    return ", ".join(map(str, seeds))


def setup_phrase(run: dict[str, Any]) -> str:
    """``"seeds 0-4 under MuJoCo 4.0.1 and 1 torch thread"`` for a run of ``pooled_setups``."""
    n = run["torch_threads"]
    return (f"seeds {seed_range(run['seeds'])} under MuJoCo {run['mujoco']} and {n} torch "
            f"thread{'s' if n != 1 else ''}")


def _pooled_note(note: dict[str, Any], rows: list[dict[str, Any]]) -> str:
    """The footnote of an arm pooled from runs of different setups."""
    parts = [f"seeds {seed_range(r['seeds'])} (`{Path(r['run']).name}` of "
             f"`{Path(r['run']).parent.name}`) under MuJoCo {r['mujoco']} and "
             f"{r['torch_threads']} torch thread{'s' if r['torch_threads'] != 1 else ''}"
             for r in note["runs"]]
    against = [r["arm"] for r in rows if r["env"] == note["env"] and r["baseline"] == note["arm"]]
    files = ", ".join(dict.fromkeys(f"`{r['provenance']}`" for r in note["runs"]))
    return (f"{MIXED} {note['arm']}: pooled from runs of different setups, " + ", ".join(parts)
            + f" ({files})" + (f"; the comparisons of {', '.join(against)} are against this "
                               "pool" if against else "") + ".")


def _task_tables(result: dict[str, Any], level: str) -> list[str]:
    """One table per task (env id) of :func:`build_table`'s ``result``, headings at
    ``level``, each with the footnotes of its pooled arms."""
    out: list[str] = []
    rows = result["rows"]
    envs = list(dict.fromkeys(r["env"] for r in rows))
    if not envs:
        out += ["No finished runs.", ""]
    for env in envs:
        task = paper_task(env)
        agree = any(r.get("disagreement") is not None for r in rows if r["env"] == env)
        out += [f"{level} {env}" + (f" (paper: {task}-{PAPER_GYM_VERSION})" if task else ""), "",
                "| arm | preset | steps/seed | seeds | policy types | mean ± std | std ratio [95% CI] "
                + ("| seed disagreement | agreement ratio [95% CI] " if agree else "")
                + "| std reduction % [95% CI] | mean diff [95% CI] | paper: policy types "
                "| paper: mean ± std | paper: std reduction % |",
                "|---|---|---|---|---|---|---|" + ("---|---|" if agree else "")
                + "---|---|---|---|---|"]
        notes = [n for n in result.get("pooled_setups", []) if n["env"] == env]
        mixed = {n["arm"] for n in notes}
        for r in (x for x in rows if x["env"] == env):
            p = r["paper"]
            if r["baseline"] is None:
                ratio = red = diff = "(baseline)" if r["is_baseline"] else "no baseline run"
            else:
                ratio = f"{_num(r['std_ratio_vs_ppo'], 2)} {_civ(r['std_ratio_ci'], 2)}"
                red = f"{_num(r['std_reduction_pct'])} {_civ(r['std_reduction_ci'])}"
                diff = f"{_num(r['mean_diff'])} {_civ(r['mean_diff_ci'])}"
                if r["baseline"] in mixed:  # compared against a pool of setups
                    ratio, diff = f"{ratio} {MIXED}", f"{diff} {MIXED}"
                if r.get("baseline_differs"):  # against a baseline of another setup
                    ratio, diff = f"{ratio} {UNLIKE}", f"{diff} {UNLIKE}"
            if p is None:
                pp = pm = pr = "n/a"
            else:
                mark = "" if p["same_h_setting"] else " *"
                tab = p["table"].replace("table", "Table ")
                pp = _policies_paper(p)
                pm = f"{p['mean']:.1f} ± {p['std']:.1f} ({tab}{mark})"
                pr = "(baseline)" if p["std_reduction_pct"] is None \
                    else _num(p["std_reduction_pct"])
            agreement = ""
            if agree:
                dis = _num(r.get("disagreement"), 3)
                if r.get("agreement_ratio_vs_baseline") is not None:
                    ar = (f"{_num(r['agreement_ratio_vs_baseline'], 2)} "
                          f"{_civ(r['agreement_ratio_ci'], 2)}")
                else:
                    ar = "(baseline)" if r["is_baseline"] else "n/a"
                agreement = f" | {dis} | {ar}"
            out.append(f"| {r['arm']} | {_preset_cell(r['preset'])} "
                       f"| {r['config'].get('total_steps', 'n/a')} "
                       f"| {_seeds_cell(r)} | {policies_text(r['gait_counts'])} "
                       f"| {_num(r['mean'])} ± {_num(r['std'])}"
                       f"{f' {MIXED}' if r['arm'] in mixed else ''} | {ratio}{agreement} "
                       f"| {red} | {diff} | {pp} | {pm} | {pr} |")
        out.append("")
        if notes:
            out += [_pooled_note(n, rows) for n in notes] + [""]
        unlike = [r for r in rows if r.get("baseline_differs")]
        if unlike:  # a comparison of more than the arm's own switch: said under the table
            out += [f"{UNLIKE} {r['arm']}: compared with {r['baseline']}, whose setup also "
                    f"differs in {', '.join(r['baseline_differs'])}" for r in unlike] + [""]
    return out


def _section_markdown(sec: dict[str, Any]) -> list[str]:
    """A ``--section``'s tables: its title, its runs, its task tables and family-wise view."""
    paths = ", ".join(f"`{p}`" for p in sec["paths"])
    files = sorted({r["agreement_file"] for r in sec["rows"] if r.get("agreement_file")})
    agree = ("" if not files else " Beside the std ratio, the cross-seed policy agreement "
             "of the arms (seed disagreement: the mean pairwise distance of the seeds' "
             "deterministic actions on one probe set, in units of the action range; the "
             "agreement ratio against the baseline with its bootstrap 95% CI) from "
             + ", ".join(f"`{x}`" for x in files) + "." + "".join(
                 f" On {env}, two policies acting independently and uniformly at random "
                 f"would disagree by {u:.3f}." for env, u in sorted(
                     {(r["env"], r["agreement_uniform"]) for r in sec["rows"]
                      if r.get("agreement_uniform") is not None})))
    out = [f"## {sec['title']}", "", f"Runs: {paths}. The same columns and statistics as "
           "above; each arm compared with the baseline of its own section." + agree, ""]
    out += _task_tables(sec, "###")
    out += _family_markdown(sec["std_ratio_family"], "###")
    if sec["unfinished"]:
        out += [f"Unfinished runs of this section: {len(sec['unfinished'])} (listed below).",
                ""]
    return out


def shell_word(word: str) -> str:
    """``word`` as one shell word for the recorded command line: as is where it needs no
    quoting, in double quotes where it has a single quote but nothing a POSIX shell expands
    inside double quotes (``"The paper's settings"``), else ``shlex.quote``'s."""
    quoted = shlex.quote(word)
    if quoted == word or "'" not in word or any(c in word for c in '"$`\\!'):
        return quoted
    return f'"{word}"'


def render_markdown(result: dict[str, Any], command: str) -> str:
    """``table2.md`` from :func:`build_table`'s result."""
    out = ["# Table 2 / Table 8 regenerated from run directories", "",
           f"Written by `{command}` (`paper_figs/table2.py`).", "",
           f"Statistic: {result['statistic']}. Std reduction = 100 * (1 - std ratio), "
           "std ratio = std(arm) / std(baseline); positive: the arm spreads less over seeds. "
           "Mean diff = mean(arm) - mean(baseline), reward units. Baseline: PPO (lam 0) for "
           "PPO arms, DDPG (lam 0, no PER) for DDPG arms; an arm with fewer seeds than its "
           "baseline says so in its seeds cell (\"10 of the baseline's 20\"): its "
           "comparisons are interim. Paper columns: Table 2 (Table 8 for "
           "runs with D2 = 800), 20 seeds x 100 test episodes, MuJoCo v3; `*` marks a run "
           "whose H-term setting is not the paper's (lam = 2^-3, raw rewards, H discount = "
           "gamma, the table's D2 size). Policy types: ours are the gait labels in eval.json "
           "(kspin.deep.gaits: rules on the simulator state, the majority over each seed's "
           "recorded test episodes; validated by eye in docs/gaits.md), "
           f"\"{NOT_CLASSIFIED}\" where a seed has none; the paper's were given by eye. "
           "Preset: the `--preset` whose hyperparameters the run has (every config key but "
           "the task, steps, evaluation, the arm's H-term and PER switches and bookkeeping; "
           "config.json in each run directory): `paper` is the paper's Table 6 (PPO) or "
           "Table 7 (DDPG), `cleanrl` CleanRL's defaults where they differ (PPO: 64x64 "
           "networks, minibatch 64; DDPG: its ddpg_continuous_action.py settings); "
           f"`{CUSTOM}` names the keys where it differs from the closest preset.", ""]
    out += _task_tables(result, "##")
    out += _family_markdown(result["std_ratio_family"])
    for sec in result.get("sections", []):
        out += _section_markdown(sec)
    out += ["## Unfinished runs (no eval.json)", ""]
    unfinished = result["unfinished"] + [u for sec in result.get("sections", [])
                                         for u in sec["unfinished"]]
    if unfinished:
        out += ["| run | env | arm | seeds | steps done / total |", "|---|---|---|---|---|"]
        for u in unfinished:
            out.append(f"| `{u['path']}` | {u['env']} | {u['arm']} | {len(u['seeds'])} "
                       f"| {u['last_step']} / {u['total_steps']} |")
    else:
        out.append("None.")
    out += ["", "## The paper's numbers (paper_figs/paper_numbers.py)", "",
            "Mean ± std over 20 seeds of the cumulative test reward; the stationary policy "
            "first. Table 2: D2 = 1000 for K = 8, 16 and 800 for K = 24; Table 8: D2 = 800 "
            "for all K. Table 2's Walker K = 24 cell lost its numbers in the text; filled from "
            "Table 8 (whose K = 24 column equals Table 2's elsewhere).", ""]
    for name, tab in (("Table 2", TABLE2), ("Table 8", TABLE8)):
        out += [f"### {name}", "", "| task | PPO | PPO+H (K=8) | PPO+H (K=16) | PPO+H (K=24) |",
                "|---|---|---|---|---|"]
        for task in TASKS:
            out.append(f"| {task} | " + " | ".join(
                _paper_cell(tab[task][k]) for k in ("PPO", 8, 16, 24)) + " |")
        out.append("")
    rec = result["paper_std_reduction_recomputed_pct"]["table2_k16"]
    lo, hi = result["paper_std_reduction_quoted_pct"]
    out += [f"Sec. 5.3 quotes a reduction of {lo}% to {hi}% (PPO+H K=16 vs PPO); from Table "
            "2's stds, 100 * (1 - std_H / std_PPO) = " + ", ".join(
                f"{t} {v:.1f}%" for t, v in rec.items())
            + f": the range is {min(rec.values()):.1f}% to {max(rec.values()):.1f}% "
            "(the quoted lower end is not reproduced).", ""]
    return "\n".join(out)


# ---------------------------------------------------------------------------------------
# command line


def _strict(obj: Any) -> Any:
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {str(k): _strict(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_strict(v) for v in obj]
    return obj


def write(result: dict[str, Any], out: Path, command: str) -> tuple[Path, Path]:
    """Write ``out.md`` and ``out.json``; returns their paths."""
    md, js = out.with_name(out.name + ".md"), out.with_name(out.name + ".json")
    out.parent.mkdir(parents=True, exist_ok=True)
    md.write_text(render_markdown(result, command))
    js.write_text(json.dumps({"command": command, **_strict(result)}, indent=2,
                             allow_nan=False) + "\n")
    return md, js


def section(title: str, paths: Sequence[Path], n_resamples: int = DEFAULT_RESAMPLES
            ) -> dict[str, Any]:
    """One ``--section``: the table of the runs under ``paths`` (:func:`build_table`), with
    the cross-seed agreement of any ``agreement.json`` in them (:func:`attach_agreement`)."""
    table = build_table(find_runs(list(paths)), n_resamples)
    attach_agreement(table["rows"], paths)
    return {"title": title, "paths": [_shown(Path(p)) for p in paths], **table}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("paths", nargs="+", type=Path,
                    help="run directories, sweep directories or folders of run directories")
    ap.add_argument("--out", type=Path, default=ROOT / "docs/results/table2",
                    help="output prefix: writes OUT.md and OUT.json "
                         "(default docs/results/table2)")
    ap.add_argument("--n-resamples", type=int, default=DEFAULT_RESAMPLES,
                    help=f"bootstrap resamples per CI (default {DEFAULT_RESAMPLES})")
    ap.add_argument("--section", nargs="+", action="append", default=[],
                    metavar=("TITLE", "PATH"),
                    help="a section of its own (repeatable): a title, then the run, sweep or "
                         "archive directories of runs whose arms are compared among "
                         "themselves only (e.g. another preset's stage)")
    args = ap.parse_args(argv)
    for sec in args.section:
        if len(sec) < 2:
            ap.error(f"--section: got {sec}, accepted: a title and at least one path")
    out = args.out.with_suffix("") if args.out.suffix in (".md", ".json") else args.out
    t0 = time.perf_counter()
    try:
        result = build_table(find_runs(args.paths), args.n_resamples)
        result["sections"] = [section(title, [Path(p) for p in paths], args.n_resamples)
                              for title, *paths in args.section]
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    cmd = "python paper_figs/table2.py " + " ".join(shell_word(str(p)) for p in args.paths) \
        + "".join(" --section " + " ".join(shell_word(str(x)) for x in sec)
                  for sec in args.section) + f" --out {shell_word(str(args.out))}"
    if args.n_resamples != DEFAULT_RESAMPLES:
        cmd += f" --n-resamples {args.n_resamples}"
    md, js = write(result, out, cmd)
    for r in result["rows"]:
        red = r["std_reduction_pct"]
        print(f"{r['env']:<16} {r['arm']:<48} n={r['n_seeds']:<3} "
              f"{_num(r['mean'])} ± {_num(r['std'])}"
              + ("" if red is None else f"  std reduction {_num(red)}%"))
    print(family_line(result["std_ratio_family"]))
    for sec in result["sections"]:
        print(f"section {sec['title']!r}: {len(sec['rows'])} arm(s); "
              + family_line(sec["std_ratio_family"]))
    for u in result["unfinished"] + [u for sec in result["sections"] for u in sec["unfinished"]]:
        print(f"unfinished: {u['path']} ({u['last_step']} / {u['total_steps']} steps)")
    print(f"wrote {md} and {js} in {time.perf_counter() - t0:.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
