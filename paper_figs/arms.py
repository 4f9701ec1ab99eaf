"""The paper's names of the algorithm variants ("arms") of kspin.deep runs, and their order.

:func:`arm_label` names the variant of a ``config.json`` dict (``PPO``, ``PPO+H (K=16,
lam=2^-3)``, ``DDPG+PER``, ...), :func:`arm_sort_key` orders the arms of a task (PPO family,
then DDPG family; the baseline first), :func:`is_baseline` tells the arms that Table 2's
std reductions are taken against, :func:`paper_arms` pools runs into arms under these names
(:func:`kspin.deep.results.group_arms` with them); :data:`PPO_H` is the arm the audit
calls "PPO+H" and :func:`matches_arm` finds it (or any arm given as a partial config).
Used by ``table2.py``,
``fig4_returns.py``, ``fig7_k_ablation.py`` and ``empirical_claims.py``::

    from arms import arm_label, paper_arms
    for (env, label), recs in paper_arms(find_runs(["runs/quality_ddpg"])).items():
        print(env, label, len(recs))

All pure; a config without ``algo`` or with a non-numeric ``lam`` raises the
``ValueError`` of :func:`kspin.deep.results.algo_of` / :func:`kspin.deep.results.lam_of`.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from typing import Any

from kspin.deep.results import RunRecord, algo_of, group_arms, lam_of

__all__ = ["D2_DEFAULT", "PPO_H", "arm_label", "arm_sort_key", "format_lam", "is_baseline",
           "matches_arm", "paper_arms"]

#: Default D2 capacity (Sec. 5.5: 1000); another value is named in the arm label.
D2_DEFAULT = 1000

#: "PPO+H" in the audit's verdicts and Table 2's family-wise view: the arm stage 2's rule
#: picked from stage 1 (the authors' variant at lam = 2^-9: min-max rewards, H discount 0.8,
#: K = 16), carried to every task unchanged (``benchmarks/campaign/README.md``).
PPO_H: dict[str, Any] = {"algo": "ppo", "lam": 2.0 ** -9, "h_reward_norm": "minmax",
                         "h_gamma": 0.8, "k": 16}


def matches_arm(config: Mapping[str, Any], want: Mapping[str, Any]) -> bool:
    """Whether a run's config has every key of the partial config ``want``: ``algo`` as
    :func:`kspin.deep.results.algo_of` reads it, floats to ``math.isclose``,
    ``prioritized_replay`` as a bool (absent: off), other keys equal. Pure."""
    for key, val in want.items():
        got = algo_of(config) if key == "algo" else config.get(key)
        if key == "prioritized_replay":
            if bool(got) != val:
                return False
        elif isinstance(val, float):
            if not isinstance(got, int | float) or not math.isclose(float(got), val):
                return False
        elif got != val:
            return False
    return True


def format_lam(lam: float) -> str:
    """``lam`` as a power of two when it is one (``0.125`` -> ``2^-3``), else ``%g``."""
    lam = float(lam)
    if lam > 0 and math.isfinite(lam):
        e = math.log2(lam)
        if e == round(e) and 2.0 ** round(e) == lam:
            return f"2^{int(round(e))}"
    return f"{lam:g}"


def is_baseline(config: Mapping[str, Any]) -> bool:
    """Whether the config is a baseline arm: ``lam == 0`` and no prioritized replay (plain PPO,
    plain DDPG: the arms that Table 2's std reductions are taken against)."""
    return lam_of(config) == 0.0 and not config.get("prioritized_replay", False)


def arm_label(config: Mapping[str, Any]) -> str:
    """A short name of the algorithm variant of a config (a ``config.json`` dict).

    ``PPO``; ``PPO+H (K=16, lam=2^-3)`` (the paper's H-term); ``PPO+H authors' variant (K=16,
    lam=2^-6, minmax, h_gamma 0.8)`` (the authors' code: min-max rewards and H discount 0.8);
    other departures are appended as ``, <h_reward_norm>``, ``, h_gamma <g>``, ``, D2 <n>``
    (a D2 capacity other than 1000); ``DDPG``, ``DDPG+PER``, ``DDPG+H (K=16, lam=2^-3)``,
    ``DDPG+PER+H (...)``. Another algorithm is named in upper case (``SAC``, ``SAC+H (...)``).
    With ``lam == 0`` the H-term fields are ignored (they do nothing). Pure.

    Raises:
        ValueError: naming ``config`` when it has no ``algo`` (and cannot be recognised, see
            :func:`kspin.deep.results.algo_of`) or a non-numeric ``lam``.
    """
    algo = algo_of(config)
    name = algo.upper()
    if algo == "ddpg-per":  # the CLI alias; config.json records ddpg + prioritized_replay
        name = "DDPG"
    if config.get("prioritized_replay", False) or algo == "ddpg-per":
        name += "+PER"
    lam = lam_of(config)
    if lam == 0.0:
        return name
    parts = [f"K={config.get('k', '?')}", f"lam={format_lam(lam)}"]
    norm = config.get("h_reward_norm", "none")
    gamma, h_gamma = config.get("gamma"), config.get("h_gamma")
    own_gamma = (h_gamma is not None and isinstance(h_gamma, int | float) and
                 not (isinstance(gamma, int | float) and math.isclose(h_gamma, gamma)))
    authors = norm == "minmax" and own_gamma and math.isclose(float(h_gamma), 0.8)
    if norm not in (None, "none"):
        parts.append(str(norm))
    if own_gamma:
        parts.append(f"h_gamma {float(h_gamma):g}")
    d2 = config.get("d2_capacity", D2_DEFAULT)
    if d2 != D2_DEFAULT:
        parts.append(f"D2 {d2}")
    variant = " authors' variant" if authors else ""
    return f"{name}+H{variant} ({', '.join(parts)})"


def arm_sort_key(config: Mapping[str, Any]) -> tuple[Any, ...]:
    """Order of arms within a task: PPO family, then DDPG family, then others by name; within
    a family the baseline first, then PER, then the H-term arms by K and lam."""
    algo = algo_of(config)
    family = {"ppo": 0, "ddpg": 1, "ddpg-per": 1}.get(algo, 2)
    lam = lam_of(config)
    k = config.get("k", 0) if lam > 0 else 0
    return (family, algo if family == 2 else "", lam > 0,
            bool(config.get("prioritized_replay", False)),
            k if isinstance(k, int | float) else 0, lam)


def paper_arms(records: Iterable[RunRecord]) -> dict[tuple[str, str], list[RunRecord]]:
    """Runs pooled into arms, ``(env_id, arm_label) -> [records]``, sorted by env id, then
    :func:`arm_sort_key` (:func:`kspin.deep.results.group_arms` with :func:`arm_label` and
    :func:`arm_sort_key`)."""
    return group_arms(records, arm_label, arm_sort_key)
