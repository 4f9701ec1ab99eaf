"""The paper's own deep-RL numbers as data: Table 2, Table 8 and the Sec. 5.3 std reductions.

Transcribed from the paper's text conversion ``stationary-drl-kspin-hamiltonian.md`` (of
the PDF; its tables are flattened to tab-separated lines with HTML bold tags and LaTeX
cells). Used by ``paper_figs/table2.py`` to set the paper's numbers beside ours. Plain data
and two lookups, no kspin imports.

What was read, and where (line numbers of the converted text):

* **Table 2** (Sec. 5.3, lines 308-316): "Experimental results on six challenging MuJoCo
  tasks", 20 seeds x 100 test episodes per seed (Sec. 5.1), MuJoCo ``-v3`` tasks (App. B.1).
  Columns PPO, PPO+H (K = 8), PPO+H (K = 16), PPO+H (K = 24); per task the number of seeds
  that converged to each policy type (the bold first type is the "physically stationary"
  one) and "mean ± std" of the cumulative reward. Sec. 5.5: D2 holds 1,000 windows for K = 8
  and 16 and 800 for K = 24 (memory). Garbling: the Walker K = 24 cell has the counts
  (15 5 0) but lost its "mean ± std"; it is filled here from Table 8, whose K = 24 column
  equals Table 2's in every other task (6089.3 ± 314.7), and flagged ``"filled_from":
  "table8"``. Walker's bold markers are missing in Table 2's PPO and K = 8 cells; Sec. 5.4
  confirms that "walking" is the stationary policy (PPO 5 times, PPO+H K = 16 16 times).
* **Table 8** (App. H.2, lines 854-862): the same layout, the K = 8 and K = 16 trials rerun with
  D2 = 800 windows ("we rerun the trials of K = 8, 16 with a replay buffer size 800",
  lines 866-868), so that every K uses D2 = 800; the PPO and K = 24 columns are Table 2's.
  Its K = 16 column differs from Table 2's (e.g. HalfCheetah 5001.8 ± 321.5 vs 5104.3 ±
  228.4; Humanoid counts 15 5 0 vs 16 4 0; Walker 16 3 1 vs 16 4 0).
* **Sec. 5.3** (lines 306 and 318-320, also the abstract, Sec. 1 and Sec. 6): PPO "has a
  variance of 969.2, 1563.4, 2513.5, 905.3, 60.7, 1290.1" and PPO+H (K = 16) "a variance of
  228.4, 225.4, 683.7, 184.2, 31.6, and 296.8": these are the "±" numbers of Table 2, i.e.
  the paper calls its std "variance". "The variance has been reduced by 65.2% ~ 85.6%".
  Recomputed from those stds, ``100 * (1 - std_H / std_PPO)`` is 76.4, 85.6, 72.8, 79.7,
  47.9, 77.0 %: the upper end 85.6 % (Ant) is reproduced, the lower end 65.2 % is not (the
  smallest is Swimmer's 47.9 %, the next Humanoid's 72.8 %; no other column or the ratio of
  variances gives 65.2 %). Both the quoted range and the recomputed values are kept.
* **Policy names** as in Tables 2 and 8. Table 4 (App. B.2) lists the same gaits with
  "standing" where Tables 2/8 say "balancing" (and Ant "standing" for Table 2's "jumping").
* DDPG, DDPG+PER and DDPG+H have curves only (Fig. 4), no numbers in the text.
* Sec. 5.5 says that in Table 2 "the cumulative reward increases and the variance decreases
  as K increases from 8 to 16" and that for K = 24 "both metrics get worse"; the table itself
  has larger stds at K = 16 than at K = 8 for HalfCheetah (228.4 vs 211.3) and Humanoid
  (683.7 vs 497.2), and larger means at K = 24 than at K = 16 for Ant and Hopper. The
  numbers are transcribed as printed.
"""

from __future__ import annotations

import re
from typing import Any

__all__ = [
    "GYM_IDS",
    "PAPER_GYM_VERSION",
    "POLICIES",
    "STD_REDUCTION_QUOTED",
    "TABLE2",
    "TABLE8",
    "TASKS",
    "paper_entry",
    "paper_task",
    "std_reductions",
]

#: The six tasks in the paper's row order (Tables 2 and 8).
TASKS: tuple[str, ...] = ("HalfCheetah", "Ant", "Humanoid", "Hopper", "Swimmer", "Walker")

#: Gymnasium ids used here; the paper used the ``-v3`` versions (App. B.1).
GYM_IDS: dict[str, str] = {
    "HalfCheetah": "HalfCheetah-v5",
    "Ant": "Ant-v5",
    "Humanoid": "Humanoid-v5",
    "Hopper": "Hopper-v5",
    "Swimmer": "Swimmer-v5",
    "Walker": "Walker2d-v5",
}
PAPER_GYM_VERSION = "v3"

#: Policy types per task, the stationary ("bold") one first.
POLICIES: dict[str, tuple[str, ...]] = {
    "HalfCheetah": ("running", "flipping", "diving", "balancing"),
    "Ant": ("running", "jumping", "flipping"),
    "Humanoid": ("two-legs", "one-leg", "backward"),
    "Hopper": ("hopping", "diving", "balancing"),
    "Swimmer": ("moving", "balancing"),
    "Walker": ("walking", "diving", "balancing"),
}

#: Sec. 5.3 / abstract: "reduces the variance ... by 65.2% ~ 85.6%" (percent).
STD_REDUCTION_QUOTED: tuple[float, float] = (65.2, 85.6)


def _cell(counts: tuple[int, ...], mean: float, std: float, **extra: Any) -> dict[str, Any]:
    return {"counts": counts, "mean": mean, "std": std, **extra}


# TABLE[task][arm] with arm "PPO" or the K of PPO+H (8, 16, 24); counts in POLICIES' order.
TABLE2: dict[str, dict[str | int, dict[str, Any]]] = {
    "HalfCheetah": {
        "PPO": _cell((13, 5, 1, 1), 4720.8, 969.2),
        8: _cell((19, 0, 1, 0), 5028.4, 211.3),
        16: _cell((20, 0, 0, 0), 5104.3, 228.4),
        24: _cell((20, 0, 0, 0), 4995.1, 383.3),
    },
    "Ant": {
        "PPO": _cell((17, 0, 3), 4164.0, 1563.4),
        8: _cell((20, 0, 0), 4505.3, 253.6),
        16: _cell((20, 0, 0), 4645.6, 225.4),
        24: _cell((20, 0, 0), 4662.5, 277.5),
    },
    "Humanoid": {
        "PPO": _cell((7, 12, 1), 9433.4, 2513.5),
        8: _cell((17, 3, 0), 9670.3, 497.2),
        16: _cell((16, 4, 0), 10189.1, 683.7),
        24: _cell((17, 3, 0), 9942.2, 538.4),
    },
    "Hopper": {
        "PPO": _cell((10, 8, 2), 2659.3, 905.3),
        8: _cell((18, 2, 0), 3116.5, 289.4),
        16: _cell((20, 0, 0), 3300.1, 184.2),
        24: _cell((20, 0, 0), 3340.7, 191.5),
    },
    "Swimmer": {
        "PPO": _cell((14, 6), 110.7, 60.7),
        8: _cell((20, 0), 130.6, 33.5),
        16: _cell((20, 0), 132.5, 31.6),
        24: _cell((19, 1), 132.2, 36.2),
    },
    "Walker": {
        "PPO": _cell((5, 8, 7), 5461.7, 1290.1),
        8: _cell((16, 2, 2), 5819.9, 315.6),
        16: _cell((16, 4, 0), 5927.2, 296.8),
        # garbled in Table 2 (counts only); mean ± std from Table 8's identical K = 24 column
        24: _cell((15, 5, 0), 6089.3, 314.7, filled_from="table8"),
    },
}

TABLE8: dict[str, dict[str | int, dict[str, Any]]] = {
    "HalfCheetah": {
        "PPO": _cell((13, 5, 1, 1), 4720.8, 969.2),
        8: _cell((17, 0, 3, 0), 4839.5, 392.5),
        16: _cell((20, 0, 0, 0), 5001.8, 321.5),
        24: _cell((20, 0, 0, 0), 4995.1, 383.3),
    },
    "Ant": {
        "PPO": _cell((17, 0, 3), 4164.0, 1563.4),
        8: _cell((20, 0, 0), 4351.6, 294.5),
        16: _cell((20, 0, 0), 4553.1, 276.4),
        24: _cell((20, 0, 0), 4662.5, 277.5),
    },
    "Humanoid": {
        "PPO": _cell((7, 12, 1), 9433.4, 2513.5),
        8: _cell((15, 5, 0), 9583.4, 753.4),
        16: _cell((15, 5, 0), 9873.2, 653.7),
        24: _cell((17, 3, 0), 9942.2, 538.4),
    },
    "Hopper": {
        "PPO": _cell((10, 8, 2), 2659.3, 905.3),
        8: _cell((18, 2, 0), 3014.9, 304.7),
        16: _cell((20, 0, 0), 3254.2, 246.1),
        24: _cell((20, 0, 0), 3340.7, 191.5),
    },
    "Swimmer": {
        "PPO": _cell((14, 6), 110.7, 60.7),
        8: _cell((19, 1), 121.5, 42.1),
        16: _cell((20, 0), 142.3, 36.9),
        24: _cell((19, 1), 132.2, 36.2),
    },
    "Walker": {
        "PPO": _cell((5, 8, 7), 5461.7, 1290.1),
        8: _cell((16, 2, 2), 5794.4, 341.8),
        16: _cell((16, 3, 1), 5921.8, 304.5),
        24: _cell((15, 5, 0), 6089.3, 314.7),
    },
}

#: Per table: the D2 capacity of each PPO+H column (Sec. 5.5, App. H.2).
D2_CAPACITY: dict[str, dict[int, int]] = {"table2": {8: 1000, 16: 1000, 24: 800},
                                          "table8": {8: 800, 16: 800, 24: 800}}

#: The paper's PPO+H setting besides K (Table 6): lam = 2^-3, raw rewards, gamma inside H.
PAPER_LAM = 0.125
SEEDS = 20
TEST_EPISODES = 100


def paper_task(env_id: str) -> str | None:
    """The paper's task name of a Gymnasium id of any version (``Walker2d-v5`` -> ``Walker``),
    or ``None`` for a task the paper does not have."""
    base = re.sub(r"-v\d+$", "", str(env_id)).lower()
    for task, gym_id in GYM_IDS.items():
        if re.sub(r"-v\d+$", "", gym_id).lower() == base:
            return task
    return None


def std_reductions(table: str = "table2", k: int = 16) -> dict[str, float]:
    """``100 * (1 - std_PPO+H(K) / std_PPO)`` per task, percent, from the table's stds."""
    tab = {"table2": TABLE2, "table8": TABLE8}[table]
    return {t: 100.0 * (1.0 - tab[t][k]["std"] / tab[t]["PPO"]["std"]) for t in TASKS}


def paper_entry(task: str, k: int | None, d2_capacity: int = 1000) -> dict[str, Any] | None:
    """The paper's numbers for one task and arm, JSON-ready, or ``None``.

    Args:
        task: a name of :data:`TASKS`.
        k: ``None`` for PPO, else the K of PPO+H (8, 16, 24; another K -> ``None``).
        d2_capacity: the run's D2 capacity; 800 takes Table 8 (every K at D2 = 800), any
            other Table 2 (D2 = 1000 for K = 8, 16; 800 for K = 24).

    Returns:
        ``{"table", "task", "arm", "k", "d2_capacity", "policies", "counts", "stationary",
        "n_seeds", "mean", "std", "std_reduction_pct"}`` (``std_reduction_pct``: vs the
        table's PPO, ``None`` for PPO itself), plus ``"filled_from"`` where a garbled cell
        was filled from the other table.
    """
    if task not in TABLE2:
        return None
    table = "table8" if d2_capacity == 800 else "table2"
    tab = TABLE2 if table == "table2" else TABLE8
    key: str | int = "PPO" if k is None else int(k)
    if key not in tab[task]:
        return None
    cell = tab[task][key]
    ppo = tab[task]["PPO"]
    out: dict[str, Any] = {
        "table": table,
        "task": task,
        "arm": "PPO" if k is None else f"PPO+H (K={k}, lam=2^-3)",
        "k": None if k is None else int(k),
        "d2_capacity": None if k is None else D2_CAPACITY[table][int(k)],
        "policies": list(POLICIES[task]),
        "counts": list(cell["counts"]),
        "stationary": POLICIES[task][0],
        "n_seeds": SEEDS,
        "mean": cell["mean"],
        "std": cell["std"],
        "std_reduction_pct": None if k is None else 100.0 * (1.0 - cell["std"] / ppo["std"]),
    }
    if "filled_from" in cell:
        out["filled_from"] = cell["filled_from"]
    return out
