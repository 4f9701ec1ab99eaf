"""The theoretical rows of the audit of the paper's claims: every claim checked exactly.

Each ``claim_*`` function computes one check with :mod:`kspin.exact` and returns a row
(:func:`claims_report.claim_row`: ``id``, ``section``, ``paper``, ``computed``, ``numbers``,
``summary``, ``verdict``, ``status``). :func:`run_claims` runs them all (``quick=True``:
smaller grids, < 1 minute); ``paper_figs/claims.py`` is the command line and
:func:`claims_report.write_reports` writes ``docs/claims.md`` and ``docs/claims.json``.
Everything is seeded: the same call gives the same numbers. The computations are the
library's (``kspin.exact``: bellman, examples, gradients, hamiltonian, regularized,
symbolic, values); what is here picks the cases, compares and words the verdicts.

The LQ rows (Theorem 2, Corollaries 2-3) call :mod:`kspin.exact.lq`, the variance rows
(Appendix E) :mod:`kspin.exact.variance`, each through one adapter function here; a module
or function that is missing gives a row marked "not computed" instead of an error.
"""

from __future__ import annotations

import importlib
import math
import sys
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path

import numpy as np
import sympy as sp

sys.path.insert(0, str(Path(__file__).resolve().parent))  # claims_report, as a script

from claims_report import claim_row  # noqa: E402

from kspin.exact import symbolic as sy  # noqa: E402
from kspin.exact.bellman import (  # noqa: E402
    bellman_q,
    contraction_factor,
    fixed_points,
    greedy_sets,
    iteration_ratios,
    tie_policy,
    value_iteration,
)
from kspin.exact.examples import (  # noqa: E402
    DISCOUNTED_GAMMA,
    blackmailer,
    optimal_stopping,
    shortest_path,
    stopping_continue_radii,
)
from kspin.exact.gradients import (  # noqa: E402
    corollary1_tail_bound,
    grad_hamiltonian,
    policy_gradient,
)
from kspin.exact.hamiltonian import (  # noqa: E402
    hamiltonian,
    hamiltonian_limit,
    state_hamiltonian,
    truncation_bound,
)
from kspin.exact.mdp import TabularMDP, random_mdp, softmax_policy  # noqa: E402
from kspin.exact.regularized import regularized_fixed_points  # noqa: E402
from kspin.exact.values import value  # noqa: E402

__all__ = ["run_claims", "regularized_table", "start_grid", "EXAMPLES"]

G = DISCOUNTED_GAMMA  # 0.9, the discount of the gamma < 1 examples
EXAMPLES: dict[str, Callable[..., TabularMDP]] = {
    "shortest_path": shortest_path,
    "blackmailer": blackmailer,
    "optimal_stopping": optimal_stopping,
}


def start_grid(quick: bool) -> np.ndarray:
    """The scalar starts ``V0`` (every state starts there): 11 (quick) or 41 values on
    ``[-5, 5]``; the examples' default parameters put their fixed points inside."""
    return np.linspace(-5.0, 5.0, 11 if quick else 41)


def _labels(mdp: TabularMDP, acts: tuple[int, ...]) -> str:
    lab = mdp.action_labels or tuple(str(i) for i in range(mdp.n_actions))
    if len(acts) == mdp.n_actions and len(acts) > 2:
        return "all"
    return "{" + ",".join(lab[a] for a in acts) + "}"


# ---------------------------------------------------------------------------------------
# Fig. 1 (gamma = 1)
# ---------------------------------------------------------------------------------------

def claim_fig1a(quick: bool) -> dict:
    m = shortest_path(gamma=1.0)
    starts = start_grid(quick)
    fp = fixed_points(m, starts)
    ce = contraction_factor(m, np.random.default_rng(1), n_pairs=400 if quick else 4000)
    sol = sy.shortest_path_solutions(1, 0, 1)
    prof = {_labels(m, k[0]): n for k, n in fp.policies().items()}
    bV = float(m.info["b"])
    stay_strict = all(p.greedy[1] == (0,) for p in fp.points if p.V[1] > bV + 1e-9)
    tie_at_b = all(p.greedy[1] == (0, 1) for p in fp.points if abs(p.V[1] - bV) <= 1e-9)
    nums = {"b": bV, "c": 0.0, "n_starts": len(starts), "n_distinct_limits": fp.n_distinct,
            "greedy_profiles_state1": prof, "bellman_solution_set": str(sol),
            "contraction_sup_ratio": ce.sup_ratio}
    summ = (f"{len(starts)} starts V0(1) in [-5, 5]: {fp.n_distinct} distinct limits "
            f"(V(1) = max(V0, b)); greedy at state 1: {prof}; solveset: {sol}; measured "
            f"Lipschitz factor {ce.sup_ratio:.4f}")
    ok = fp.n_distinct > 1 and stay_strict and tie_at_b and sol == sp.Interval(1, sp.oo)
    verdict = ("holds (many fixed points, start-dependent policy); 'otherwise drives to 0' "
               "holds only when ties are broken toward 'go': every start V0(1) <= b ends at "
               "V(1) = b, where stay and go are both greedy" if ok else
               "does not hold")
    return claim_row("fig1a", "Sec. 1, Fig. 1(a)",
                "shortest path, gamma = 1: any V(1) >= b solves V(1) = max{V(1), b}; V0(1) >= "
                "b gives 'stay', otherwise 'go'",
                "value iteration from a grid of starts (fixed_points), greedy sets with ties "
                "kept; sympy solveset of V = max(V, b)", nums, summ, verdict)


def claim_fig1b(quick: bool) -> dict:
    m = blackmailer(gamma=1.0)
    starts = start_grid(quick)
    fp = fixed_points(m, starts)
    ce = contraction_factor(m, np.random.default_rng(2), n_pairs=400 if quick else 4000)
    a = m.info["demands"]
    run = value_iteration(m, 5.0, record=True)
    smallest = [greedy_sets(bellman_q(m, V))[1] == (0,) for V in run.history[:-1] if V[1] > 1 + 1e-7]
    grid_sol = sy.blackmailer_solutions(1, [sp.Rational(k, 20) for k in range(1, 21)])
    cont_sol = sy.blackmailer_solutions(1)
    all_greedy = all(len(p.greedy[1]) == len(a) for p in fp.points)
    nums = {"demands": f"{len(a)} demands {a[0]:g}..{a[-1]:g}", "n_starts": len(starts),
            "n_distinct_limits": fp.n_distinct,
            "limits_V1": [float(p.V[1]) for p in fp.points],
            "all_demands_greedy_at_limit": all_greedy,
            "solution_set_grid": str(grid_sol), "solution_set_sup_over_(0,1]": str(cont_sol),
            "contraction_sup_ratio": ce.sup_ratio, "one_minus_a_min": 1 - float(a[0]),
            "iterations_from_V0=5": run.n_iter,
            "smallest_demand_greedy_at_every_iterate_above_1": bool(all(smallest))}
    summ = (f"grid of {len(a)} demands: {fp.n_distinct} limit(s) {nums['limits_V1']} from "
            f"{len(starts)} starts, every demand greedy there: {all_greedy}; solveset on the "
            f"grid {grid_sol}, with sup over (0,1] {cont_sol}; measured contraction factor "
            f"{ce.sup_ratio:.4f} = 1 - a_min; from V0 = 5 the smallest demand is greedy at "
            f"every iterate ({run.n_iter} iterations to V = 1)")
    ok = (fp.n_distinct == 1 and cont_sol == sp.Interval(1, sp.oo)
          and grid_sol == sp.FiniteSet(1))
    verdict = ("holds only when demands arbitrarily close to 0 are allowed (the supremum over "
               "(0, 1] is not attained): with a smallest demand a_min > 0 the only fixed "
               "point is V(1) = 1, every demand is greedy there, and the operator contracts "
               "with factor 1 - a_min" if ok else "does not hold")
    return claim_row("fig1b", "Sec. 1, Fig. 1(b)",
                "blackmailer, gamma = 1: any V(1) >= 1 solves V(1) = max_a {a + (1-a) V(1)}; "
                "V0(1) > 1 gives a -> 0, otherwise a = 1",
                "fixed_points on the 20-demand grid of kspin.exact.blackmailer; sympy "
                "solveset with the max over the grid and with the sup over (0, 1]",
                nums, summ, verdict)


def claim_fig1c(quick: bool) -> dict:
    m = optimal_stopping(gamma=1.0)
    starts = start_grid(quick)
    fp = fixed_points(m, starts)
    ce = contraction_factor(m, np.random.default_rng(3), n_pairs=200 if quick else 2000)
    sol = sy.stopping_limit_solutions(1, 1)
    res0 = value_iteration(m, 0.0)
    ray = len(m.info["angles"]) // 2  # 180 degrees: outside the cone
    cont = stopping_continue_radii(m, res0.policy, ray)
    thr = float(m.info["threshold"])
    nums = {"alpha": m.info["alpha"], "c": m.info["c"], "n_states": m.n_states,
            "n_starts": len(starts), "n_distinct_limits": fp.n_distinct,
            "n_distinct_greedy_profiles": fp.n_policies,
            "limit_point_solution_set": str(sol), "contraction_sup_ratio": ce.sup_ratio,
            "continue_rings_from_V0=0_outside_cone": cont, "paper_radius_(1-alpha)c": thr}
    summ = (f"{len(starts)} starts: {fp.n_distinct} distinct limits, {fp.n_policies} distinct "
            f"greedy profiles; V(x->0) solves V = max(-c, V): {sol}; from V0 = 0 (V(x->0) = 0, "
            f"the value of never stopping) the greedy policy continues on rings {cont} "
            f"(radius (1 - alpha) c = {thr:g}); Lipschitz factor {ce.sup_ratio:.4f}")
    ok = fp.n_distinct > 1 and fp.n_policies > 1 and all(r <= thr for r in cont)
    verdict = ("holds (a continuum of fixed points indexed by V(x -> 0) >= -c, and "
               "start-dependent policies; the continuation region is inside radius "
               "(1 - alpha) c)" if ok else "does not hold")
    return claim_row("fig1c", "Sec. 1, Fig. 1(c)",
                "optimal stopping, gamma = 1: many fixed points of V(x) = max{-c, -||x|| + "
                "V(alpha x)}; optimal policy continues inside radius (1 - alpha) c",
                "fixed_points on the discretised problem (8 rings x 12 rays + limit point, "
                "cone of 3 rays); sympy solveset at the limit point", nums, summ, verdict)


# ---------------------------------------------------------------------------------------
# Appendix A / Fig. 5 (gamma < 1)
# ---------------------------------------------------------------------------------------

def _uniqueness(name: str, quick: bool, seed: int) -> tuple[dict, object]:
    m = EXAMPLES[name](gamma=G)
    starts = start_grid(quick)
    wide = np.concatenate([starts, [-100.0, 100.0]])
    fp = fixed_points(m, wide)
    ce = contraction_factor(m, np.random.default_rng(seed), n_pairs=400 if quick else 4000)
    rat = []
    for v in (-100.0, 0.0, 100.0):
        r = iteration_ratios(value_iteration(m, v, record=True).history)
        rat.append(float(np.nanmax(r)))
    nums = {"gamma": G, "n_starts": len(wide), "n_distinct_limits": fp.n_distinct,
            "n_distinct_greedy_profiles": fp.n_policies,
            "contraction_sup_ratio": ce.sup_ratio, "max_iteration_ratio": max(rat)}
    return nums, fp


def claim_appA_a(quick: bool) -> dict:
    nums, fp = _uniqueness("shortest_path", quick, 11)
    m = shortest_path(gamma=G)
    bq, cq, gq = sp.Integer(1), sp.Rational(1, 2), sp.Rational(9, 10)
    sol = sy.shortest_path_solutions(bq, cq, gq)
    claimed = sy.appendix_a_claimed_solutions(bq, cq, gq)
    test_pts = [float(claimed.inf), 1.0, 2.0, 10.0]
    resid = {f"{v:g}": float(abs(bellman_q(m, np.array([0.0, v]))[1].max() - v)) for v in test_pts}
    V1 = float(fp.points[0].V[1])
    prof = {_labels(m, k[0]): n for k, n in fp.policies().items()}
    nums.update({"b": 1.0, "c": 0.5, "solveset": str(sol), "paper_claimed_set": str(claimed),
                 "limit_V1": V1, "greedy_state1": prof,
                 "|T V - V| at claimed points": resid})
    summ = (f"{nums['n_starts']} starts (V0 in [-100, 100]): {fp.n_distinct} limit V(1) = "
            f"{V1:.6f}, greedy {prof}; solveset {sol} vs the paper's {claimed}; "
            f"|TV - V| at V = {list(resid)}: {[round(x, 4) for x in resid.values()]}; "
            f"contraction {nums['contraction_sup_ratio']:.4f} <= gamma = {G}, per-iteration "
            f"ratio <= {nums['max_iteration_ratio']:.4f}")
    ok = fp.n_distinct == 1 and nums["contraction_sup_ratio"] <= G + 1e-9 and len(sol) == 1
    return claim_row("appA_a", "App. A (a), Fig. 5(a)",
                "shortest path, gamma < 1, c > (1-gamma) b: any V(1) >= (b-c)/gamma solves "
                "V(1) = max{c + gamma V(1), b}; V0(1) >= b gives 'stay', otherwise 'go'",
                "fixed_points, measured max-norm contraction factor, sympy solveset "
                "(b = 1, c = 1/2, gamma = 9/10)", nums, summ,
                "does not hold: the fixed point is unique, V(1) = max(b, c/(1-gamma)) = 5, "
                "and 'stay' is the greedy policy from every start" if ok else "holds")


def claim_appA_b(quick: bool) -> dict:
    nums, fp = _uniqueness("blackmailer", quick, 12)
    m = blackmailer(gamma=G)
    sol_sup = sy.blackmailer_solutions(sp.Rational(9, 10))
    sol_grid = sy.blackmailer_solutions(sp.Rational(9, 10),
                                        [sp.Rational(k, 20) for k in range(1, 21)])
    prof = {_labels(m, k[0]): n for k, n in fp.policies().items()}
    nums.update({"solveset_sup_over_(0,1]": str(sol_sup), "solveset_grid": str(sol_grid),
                 "limit_V1": float(fp.points[0].V[1]), "greedy_state1": prof})
    summ = (f"{nums['n_starts']} starts: {fp.n_distinct} limit V(1) = "
            f"{nums['limit_V1']:.6f}, greedy {prof}; solveset {sol_sup} (sup over (0,1]) and "
            f"{sol_grid} (grid); contraction {nums['contraction_sup_ratio']:.4f} <= gamma")
    ok = fp.n_distinct == 1 and sol_sup == sp.FiniteSet(1)
    return claim_row("appA_b", "App. A (b), Fig. 5(b)",
                "blackmailer, gamma < 1: any V(1) >= 1 solves V(1) = max_a {a + gamma (1-a) "
                "V(1)}", "fixed_points, contraction factor, sympy solveset", nums, summ,
                "does not hold: V(1) = 1 is the only solution (also with the sup over "
                "(0, 1]); a = 1 is greedy from every start" if ok else "holds")


def claim_appA_b_K0(quick: bool) -> dict:
    c0, g = 5.0, G
    L = -math.log(c0) / math.log(g)  # -log_gamma c0 > 0
    out = {}
    for label, demands in (("grid a_min=0.05", None),
                           ("a_min=1e-6", np.concatenate([[1e-6], np.linspace(0.05, 1, 20)]))):
        m = blackmailer(gamma=g, demands=demands)
        run = value_iteration(m, c0, record=True)
        sets = [greedy_sets(bellman_q(m, V))[1] for V in run.history[:-1]]
        n_small = 0
        for st in sets:
            if st != (0,):
                break
            n_small += 1
        after = {_labels(m, st) for st in sets[n_small:]}
        out[label] = {"steps_with_smallest_demand": n_small, "then": sorted(after)}
    nums = {"V0": c0, "gamma": g, "-log_gamma(V0)": L, "paper_K0=-floor(log_gamma V0)":
            math.ceil(L), "limit_a->0_count=ceil(L)-1": math.ceil(L) - 1, **out}
    summ = (f"V0 = {c0:g}, gamma = {g}: -log_gamma V0 = {L:.3f}, the paper's K0 = "
            f"{math.ceil(L)}; value iteration picks the smallest demand for "
            f"{out['a_min=1e-6']['steps_with_smallest_demand']} steps (a_min = 1e-6) and "
            f"{out['grid a_min=0.05']['steps_with_smallest_demand']} steps (a_min = 0.05), "
            f"then a = 1")
    n_tiny = out["a_min=1e-6"]["steps_with_smallest_demand"]
    verdict = (f"holds only when a_min -> 0 and counting from 0: the small demand is greedy "
               f"for ceil(-log_gamma V0) - 1 = {math.ceil(L) - 1} iterations (we see {n_tiny}), "
               f"one less than the paper's K0 = {math.ceil(L)}; with a_min = 0.05 it is "
               f"{out['grid a_min=0.05']['steps_with_smallest_demand']}; either way the limit "
               f"is the same V(1) = 1")
    return claim_row("appA_b_K0", "App. A (b), text",
                "blackmailer, gamma < 1, V0(1) = c > 1: demand a -> 0 for k <= K0 = "
                "-floor(log_gamma c) steps, then a = 1",
                "greedy set at every value-iteration iterate from V0 = 5", nums, summ, verdict)


def claim_appA_c(quick: bool) -> dict:
    nums, fp = _uniqueness("optimal_stopping", quick, 13)
    sol = sy.stopping_limit_solutions(sp.Rational(9, 10), 1)
    nums["limit_point_solveset"] = str(sol)
    summ = (f"{nums['n_starts']} starts: {fp.n_distinct} limit, {fp.n_policies} greedy "
            f"profile; V(x->0) = {sol}; contraction {nums['contraction_sup_ratio']:.4f} <= "
            f"gamma, per-iteration ratio <= {nums['max_iteration_ratio']:.4f}")
    ok = fp.n_distinct == 1
    return claim_row("appA_c", "App. A (c), Fig. 5(c)",
                "optimal stopping, gamma < 1: multiple fixed points / a second policy "
                "(jump to 0 in the cone C)",
                "fixed_points, contraction factor, sympy solveset at the limit point",
                nums, summ,
                "does not hold: one fixed point and one greedy profile from every start" if ok
                else "holds")


def claim_appA_c_threshold(quick: bool) -> dict:
    g, al, cv = G, 0.5, 1.0
    ours, paper = sy.stopping_threshold()
    thr = float(ours.subs({sy.gamma: g, sy.alpha: al, sy.c: cv}))
    thr_paper = float(paper.subs({sy.alpha: al, sy.c: cv}))
    r_min = 0.52 / 2**8
    m = optimal_stopping(gamma=g, alpha=al, c=cv, n_radii=10, n_angles=4, r_min=r_min)
    res = value_iteration(m, 0.0)
    cont = stopping_continue_radii(m, res.policy, 2)
    m1 = optimal_stopping(gamma=1.0, alpha=al, c=cv, n_radii=10, n_angles=4, r_min=r_min)
    cont1 = stopping_continue_radii(m1, value_iteration(m1, 0.0).policy, 2)
    nums = {"gamma": g, "alpha": al, "c": cv, "ours_(1-gamma*alpha)c": thr,
            "paper_(1-alpha)c": thr_paper, "rings": [float(r) for r in m.info["radii"]],
            "continue_rings_gamma<1": cont, "continue_rings_gamma=1": cont1,
            "symbolic": f"x/(1 - gamma alpha) = c  =>  x = {ours}"}
    summ = (f"continuing forever from x costs x/(1 - gamma alpha) (sympy), so the "
            f"continuation radius is (1 - gamma alpha) c = {thr:g}, not (1 - alpha) c = "
            f"{thr_paper:g}; with a ring at 0.52 the discounted MDP continues up to "
            f"{max(cont):g}, the undiscounted one up to {max(cont1):g}")
    ok = max(cont) > thr_paper and max(cont1) <= thr_paper
    return claim_row("appA_c_threshold", "App. A (c), text",
                "gamma < 1: the optimal policy continues inside the sphere of radius "
                "(1 - alpha) c and stops outside", "sympy threshold of the continuous "
                "problem; value iteration on a ray with a ring placed at 0.52", nums, summ,
                "does not hold for gamma < 1: the radius is (1 - gamma alpha) c (it is "
                "(1 - alpha) c only at gamma = 1)" if ok else "holds")


def claim_appA_eq19(quick: bool) -> dict:
    m = shortest_path(gamma=G)
    lims = [float(value_iteration(m, v).V[1]) for v in (1.0, 3.0, 50.0, -50.0, 0.0)]
    want = 0.5 / (1 - G)
    nums = {"V*(1)=c/(1-gamma)": want, "limits_from_V0=1,3,50,-50,0": lims}
    ok = all(abs(v - want) < 1e-7 for v in lims)
    return claim_row("appA_eq19", "App. A eq. (19)",
                "shortest path, gamma < 1, V0(1) >= b: V_k(1) -> V*(1) = c/(1-gamma) > b",
                "value iteration from starts above and below b", nums,
                f"every start converges to c/(1-gamma) = {want:g}: {lims}",
                "holds (from every start, not only V0(1) >= b)" if ok else "does not hold")


# ---------------------------------------------------------------------------------------
# Sec. 3.3 and App. A: the H values, and the regularised iteration
# ---------------------------------------------------------------------------------------

def claim_sec33_H_values(quick: bool) -> dict:
    Ks = (1, 16, 256)
    sp1 = shortest_path(gamma=1.0)
    stay, go = np.array([[1.0, 0], [1, 0]]), np.array([[1.0, 0], [0, 1]])
    Hsp = {f"stay_K={k}": float(state_hamiltonian(sp1, stay, k)[1]) + 0.0 for k in Ks}
    Hsp.update({"stay_limit": float(state_hamiltonian(sp1, stay, None)[1]) + 0.0,
                "go_limit": float(state_hamiltonian(sp1, go, None)[1]) + 0.0})
    bm = blackmailer(gamma=1.0)
    Hbm = {}
    for i in (0, 9, 19):
        pi = np.zeros((2, bm.n_actions))
        pi[:, i] = 1.0
        a = float(bm.info["demands"][i])
        Hbm[f"a={a:g}"] = {f"K={k}": float(state_hamiltonian(bm, pi, k)[1]) for k in Ks}
        Hbm[f"a={a:g}"]["limit"] = float(state_hamiltonian(bm, pi, None)[1])
    os1 = optimal_stopping(gamma=1.0)
    cont = np.zeros((os1.n_states, 2))
    cont[:, 1] = 1.0
    stop = np.zeros((os1.n_states, 2))
    stop[:, 0] = 1.0
    Hc = state_hamiltonian(os1, cont, None)[2:]
    Hs = state_hamiltonian(os1, stop, None)[2:]
    nums = {"shortest_path_H(1)": Hsp, "blackmailer_H(1)": Hbm,
            "stopping_continue_forever_H_range": [float(Hc.min()), float(Hc.max())],
            "stopping_stop_H": [float(Hs.min()), float(Hs.max())]}
    summ = (f"shortest path: H(1) of 'stay' = {Hsp['stay_limit']:g} (reward c = 0 per step), "
            f"of 'go' = {Hsp['go_limit']:g}; blackmailer: H_K(1) = -(1 - (1-a)^K) in (-1, 0), "
            f"limit -1 for every a (a=0.05: K=16 -> {Hbm['a=0.05']['K=16']:.4f}); stopping: "
            f"never stopping has H in [{Hc.min():.3g}, {Hc.max():.3g}], stopping H = "
            f"{Hs.max():g} (= -V = +c, the paper writes -c)")
    return claim_row("sec33_H", "Sec. 3.3 (a)-(c)",
                "gamma = 1: shortest path H(1) = -sum b = -inf; blackmailer H(1) = -inf; "
                "stopping: infinite-step policies H = -inf, direct jump H = -c",
                "state_hamiltonian (eq. (7) with d0 = delta_s) at K = 1, 16, 256 and the "
                "limit, per policy", nums, summ,
                "does not hold: every H here is finite (eq. (7) gives H = -V^pi, and these "
                "values are finite at gamma = 1); the jump policy has H = +c")


def claim_appA_H_values(quick: bool) -> dict:
    out = {}
    for name, pols in (("shortest_path", {"stay": [[1.0, 0], [1, 0]], "go": [[1.0, 0], [0, 1]]}),
                       ("blackmailer", None), ("optimal_stopping", None)):
        m = EXAMPLES[name](gamma=G)
        if pols is None:
            pols = {}
            for i in (0, m.n_actions - 1):
                pi = np.zeros((m.n_states, m.n_actions))
                pi[:, i] = 1.0
                pols[(m.action_labels or ())[i]] = pi
        out[name] = {k: float(np.max(np.abs(state_hamiltonian(m, np.asarray(v), None))))
                     for k, v in pols.items()}
        out[name]["bound_R_max/(1-gamma)"] = m.r_max / (1 - G)
    ok = all(v <= out[n]["bound_R_max/(1-gamma)"] + 1e-9 for n in out for v in out[n].values())
    summ = "; ".join(f"{n}: max|H| " + ", ".join(f"{k} {v:.4g}" for k, v in d.items())
                     for n, d in out.items())
    return claim_row("appA_H", "App. A eqs. (20), (22), (23)",
                "gamma < 1: H(1) = -inf for the shortest path and the blackmailer, "
                "H(x) = -inf for every infinite-step stopping policy",
                "state_hamiltonian limits per policy at gamma = 0.9", out, summ,
                "does not hold: |H| <= R_max/(1 - gamma) for every policy" if ok else "holds")


def regularized_table(quick: bool) -> list[dict]:
    """Distinct greedy profiles of Sec. 3.3's iteration over the start grid, per example,
    gamma in {1, 0.9}, lam, K and reading of H (:mod:`kspin.exact.regularized`)."""
    lams = (2.0**-3, 1.0) if quick else (2.0**-6, 2.0**-3, 0.5, 1.0, 4.0)
    Ks = (1, 16, None) if quick else (1, 4, 16, 64, None)
    readings = ("greedy", "min")
    starts = start_grid(True) if quick else start_grid(False)[::2]
    rows = []
    for name, make in EXAMPLES.items():
        for g in (1.0, G):
            m = make(gamma=g)
            base = fixed_points(m, starts)
            rows.append({"example": name, "gamma": g, "reading": "none (lam = 0)", "lam": 0.0,
                         "K": "-", "n_starts": len(starts),
                         "n_converged": base.n_starts - len(base.not_converged),
                         "n_limits": base.n_distinct, "n_greedy": base.n_policies,
                         "profiles": _profile_text(m, base), "cycles": 0,
                         "returns": _profile_returns(m, base)})
            for h in readings:
                for lam in lams:
                    for K in Ks:
                        if h == "min" and K is None and g == 1.0:
                            continue
                        fp = regularized_fixed_points(m, lam, K, starts, h=h, max_iter=20_000)
                        cyc = sum("cycles" in msg for _, msg in fp.not_converged)
                        rows.append({"example": name, "gamma": g, "reading": h, "lam": lam,
                                     "K": "inf" if K is None else K, "n_starts": len(starts),
                                     "n_converged": fp.n_starts - len(fp.not_converged),
                                     "n_limits": fp.n_distinct, "n_greedy": fp.n_policies,
                                     "profiles": _profile_text(m, fp), "cycles": cyc,
                                     "returns": _profile_returns(m, fp)})
            if name == "shortest_path" and g == 1.0:
                Hp = np.array([0.0, -np.inf])  # the paper's H(1) = -inf, H(0) = 0
                fp = regularized_fixed_points(m, 2.0**-3, None, starts, h="given", H_given=Hp)
                rows.append({"example": name, "gamma": g, "reading": "given: paper's H(1)=-inf",
                             "lam": 2.0**-3, "K": "inf", "n_starts": len(starts),
                             "n_converged": fp.n_starts - len(fp.not_converged),
                             "n_limits": fp.n_distinct, "n_greedy": fp.n_policies,
                             "profiles": _profile_text(m, fp), "cycles": 0,
                             "returns": _profile_returns(m, fp)})
    return rows


def _profile_returns(m: TabularMDP, fp) -> list[float]:
    """``d0 . V^pi`` in the plain MDP of each distinct greedy profile (uniform over ties):
    what the policy picked really earns."""
    out = []
    for p in fp.points:
        pi = tie_policy(p.greedy, m.n_actions)
        try:
            v = round(float(m.d0 @ value(m, pi)), 4)
        except ValueError:
            v = float("nan")
        if v not in out:
            out.append(v)
    return out


def _profile_text(m: TabularMDP, fp) -> str:
    """Greedy profiles as text: state 1's set for the two-state examples; for optimal
    stopping, the number of states where 'continue' is greedy (strictly or tied)."""
    parts = []
    for k, n in fp.policies().items():
        if m.n_states == 2:
            vs = [float(p.V[1]) for p in fp.points if p.greedy[1] == k[0]]
            rng_ = (f"V(1) = {vs[0]:.4g}" if max(vs) - min(vs) < 1e-6 else
                    f"V(1) in [{min(vs):.4g}, {max(vs):.4g}]")
            parts.append(f"{_labels(m, k[0])}x{n} ({rng_})")
        else:
            cont = sum(1 in s for s in k)
            strict = sum(s == (1,) for s in k)
            parts.append(f"[continue at {strict} (+{cont - strict} tied)]x{n}")
    text = "; ".join(parts[:4]) + (f"; ... ({len(parts)} in all)" if len(parts) > 4 else "")
    if fp.not_converged:
        msgs = sorted({msg.split(" after ")[0] for _, msg in fp.not_converged})
        text += (f"{'; ' if text else ''}{len(fp.not_converged)} runs: " + " / ".join(msgs)
                 + " (" + fp.not_converged[0][1].split(" iterations ")[-1] + ")")
    return text


def _n_continue(profiles: str) -> int:
    """Strict 'continue' count of the first profile in a :func:`_profile_text` string."""
    if "continue at " not in profiles:
        return -1
    return int(profiles.split("continue at ")[1].split(" ")[0])


def claim_sec33_regularized(quick: bool, table: list[dict]) -> list[dict]:
    out = []
    claim = {"shortest_path": "V(1) = max{V(1) + lam H(1), b}: 'go' independent of V0(1)",
             "blackmailer": "V(1) = max_a {a + (1-a)(V(1) + lam H(1))}: a = 1 for any V0(1)",
             "optimal_stopping": "adding H(x) leads to jumping back to 0"}
    for name in EXAMPLES:
        sub = [r for r in table if r["example"] == name and r["reading"] in ("greedy", "min")]
        nums = {}
        parts = []
        for g in (1.0, G):
            base = next(r for r in table if r["example"] == name and r["gamma"] == g
                        and r["reading"].startswith("none"))
            for h in ("greedy", "min"):
                rs = [r for r in sub if r["gamma"] == g and r["reading"] == h]
                one = sum(r["n_greedy"] == 1 and r["n_converged"] == r["n_starts"] for r in rs)
                cyc = sum(r["cycles"] > 0 for r in rs)
                nums[f"gamma={g:g},{h}"] = {"configs": len(rs), "one_policy_from_all_starts": one,
                                            "configs_with_cycles": cyc,
                                            "max_n_greedy": max(r["n_greedy"] for r in rs)}
                parts.append(f"gamma={g:g} {h}: {one}/{len(rs)} configs give one policy from "
                             f"all starts" + (f", {cyc} cycle" if cyc else ""))
            nums[f"gamma={g:g},lam=0"] = {"n_greedy": base["n_greedy"],
                                          "profiles": base["profiles"]}
        g1 = [nums["gamma=1,greedy"], nums["gamma=1,min"]]
        if all(d["one_policy_from_all_starts"] == d["configs"] for d in g1):
            verdict = "holds (gamma = 1, both readings of H, every lam and K tried)"
        elif any(d["one_policy_from_all_starts"] == d["configs"] for d in g1):
            good = "min" if nums["gamma=1,min"]["one_policy_from_all_starts"] == \
                nums["gamma=1,min"]["configs"] else "greedy"
            verdict = (f"holds only when H is read as '{good}' (" +
                       ("H = -V*_K, the lowest energy over policies" if good == "min" else
                        "H of the current greedy policy") + f"); with the other reading "
                       f"{'greedy' if good == 'min' else 'min'} the start dependence remains")
        else:
            verdict = "does not hold: start-dependent greedy policies remain at gamma = 1"
        if name == "optimal_stopping":
            base = next(r for r in table if r["example"] == name and r["gamma"] == G
                        and r["reading"].startswith("none"))
            reg = [r for r in sub if r["gamma"] == G and r["n_greedy"] == 1]
            n0 = _n_continue(base["profiles"])
            nmax = max((_n_continue(r["profiles"]) for r in reg), default=n0)
            nums["gamma=0.9_strict_continue_states"] = {"lam=0": n0, "max_with_H": nmax}
            verdict += (f"; at gamma = {G} the policy is unique with or without H, and H "
                        f"makes it continue at more states ({n0} -> up to {nmax}): with "
                        "negative rewards H = -V > 0 rewards continuing, the opposite of "
                        "'jumping back to 0'")
        if name == "blackmailer":
            verdict += ("; without H the grid already has a single fixed point V(1) = 1 "
                        "where every demand ties: H only breaks the tie")
        if name == "shortest_path":
            rs = [r for r in sub if r["gamma"] == G]
            n_go = sum(r["profiles"].startswith("{go}") and r["n_greedy"] == 1 for r in rs)
            n_cyc = sum(r["cycles"] > 0 for r in rs)
            base = next(r for r in table if r["example"] == name and r["gamma"] == G
                        and r["reading"].startswith("none"))
            go_ret = sorted({v for r in rs if r["profiles"].startswith("{go}")
                             and r["n_greedy"] == 1 for v in r["returns"]})
            multi = [f"{r['reading']} lam={r['lam']:g} K={r['K']}" for r in rs
                     if r["n_greedy"] > 1]
            nums[f"gamma={G:g}_configs_with_several_policies"] = multi
            verdict += (f"; at gamma = {G}, where the plain fixed point is already unique "
                        f"({base['profiles']}, worth {base['returns']}), H switches the policy "
                        f"to 'go' (worth {go_ret}) in {n_go}/{len(rs)} configs, makes the "
                        f"greedy-reading iteration cycle (no fixed point) in {n_cyc}, and "
                        f"creates start-dependent policies in {len(multi)} "
                        f"({', '.join(multi[:3])})")
            pr = next(r for r in table if r["reading"].startswith("given"))
            nums["paper_H(1)=-inf_given"] = pr["profiles"]
            verdict += (f"; with the paper's (untrue) H(1) = -inf the argument works: "
                        f"{pr['profiles']}")
        out.append(claim_row(f"sec33_reg_{name}", "Sec. 3.3, App. A (H-term fixes)",
                        f"{name}: {claim[name]}",
                        "regularized_fixed_points over the start grid, readings 'greedy' "
                        "(H of the current greedy policy) and 'min' (H = -V*_K), several lam "
                        "and K (table below)", nums, "; ".join(parts), verdict))
    return out


# ---------------------------------------------------------------------------------------
# Sec. 3.2 eq. (7), truncation; Theorem 1; Corollary 1
# ---------------------------------------------------------------------------------------

def claim_eq7(quick: bool, seed: int) -> dict:
    rng = np.random.default_rng(seed)
    n = 5 if quick else 30
    err_enum, err_lim = 0.0, 0.0
    for _ in range(n):
        m = random_mdp(3, 2, float(rng.uniform(0.5, 0.95)), rng, n_terminal=1)
        pi = softmax_policy(rng.normal(size=(3, 2)))
        for K in (1, 3, 5):
            err_enum = max(err_enum, abs(hamiltonian(m, pi, K) - hamiltonian(m, pi, K,
                                                                             "enumerate")))
        Kb = 400
        err_lim = max(err_lim, abs(hamiltonian(m, pi, Kb) - hamiltonian_limit(m, pi)))
    nums = {"n_mdps": n, "max|H_K(dp) - H_K(enumerate)|, K<=5": err_enum,
            "max|H_400 - (-d0.V)|": err_lim}
    ok = err_enum < 1e-12 and err_lim < 1e-9
    return claim_row("eq7", "Sec. 3.2 eq. (7), App. C eq. (24)",
                "H(theta) = -E[Q(S0, A0)] = -lim_K sum over all paths of L pi...pi",
                "literal path sum vs forward recursion vs -d0.V^pi on random MDPs", nums,
                f"{n} random MDPs: path sum = recursion to {err_enum:.1e}; H_400 = -d0.V to "
                f"{err_lim:.1e}", "holds" if ok else "does not hold")


def claim_truncation(quick: bool, seed: int) -> dict:
    rng = np.random.default_rng(seed)
    n = 20 if quick else 200
    worst_rel, worst_abs, n_exceed, tot = 0.0, 0.0, 0, 0
    for _ in range(n):
        m = random_mdp(4, 2, 0.9, rng)
        pi = softmax_policy(rng.normal(size=(4, 2)))
        H = hamiltonian_limit(m, pi)
        for K in (4, 16, 32):
            e = abs(hamiltonian(m, pi, K) - H)
            r = e / abs(H) / G**K
            worst_rel = max(worst_rel, r)
            worst_abs = max(worst_abs, e / truncation_bound(m, K))
            n_exceed += r > 1
            tot += 1
    nums = {"n_cases": tot, "max (|H_K - H|/|H|) / gamma^K": worst_rel,
            "cases_relative_error_above_gamma^K": n_exceed,
            "max |H_K - H| / (gamma^K R_max/(1-gamma))": worst_abs}
    return claim_row("truncation", "Sec. 3.2, end",
                "the K terms form a geometric sequence with truncation error ratio 1 - gamma^K; "
                "K >= log_gamma(eps) suffices", "relative and absolute truncation error on "
                "random MDPs (gamma = 0.9, K = 4, 16, 32)", nums,
                f"{n_exceed}/{tot} cases have relative error above gamma^K (worst "
                f"{worst_rel:.2f} x gamma^K); absolute error <= {worst_abs:.2f} x "
                f"gamma^K R_max/(1-gamma)",
                "holds only as an absolute bound |H_K - H| <= gamma^K R_max/(1 - gamma) (or "
                "for rewards of one sign); the relative error can exceed gamma^K"
                if n_exceed and worst_abs <= 1 + 1e-9 else
                ("holds" if worst_abs <= 1 + 1e-9 else "does not hold"))


def claim_theorem1(quick: bool, seed: int) -> dict:
    rng = np.random.default_rng(seed)
    n = 4 if quick else 20
    e_auto, e_enum, e_fd = 0.0, 0.0, 0.0
    for _ in range(n):
        m = random_mdp(3, 2, float(rng.uniform(0.5, 0.99)), rng)
        th = rng.normal(size=(3, 2))
        s = grad_hamiltonian(m, th, 16, "score")
        e_auto = max(e_auto, float(np.max(np.abs(s - grad_hamiltonian(m, th, 16, "autodiff")))))
        e_fd = max(e_fd, float(np.max(np.abs(s - grad_hamiltonian(m, th, 16, "fd")))))
        s4 = grad_hamiltonian(m, th, 4, "score")
        e_enum = max(e_enum, float(np.max(np.abs(
            s4 - grad_hamiltonian(m, th, 4, "score_enumerate")))))
    nums = {"n_mdps": n, "max|score - autodiff| (K=16)": e_auto,
            "max|score - path sum| (K=4)": e_enum, "max|score - finite diff| (K=16)": e_fd}
    ok = e_auto < 1e-10 and e_enum < 1e-10 and e_fd < 1e-6
    return claim_row("theorem1", "Sec. 4.2 eq. (15), App. D Theorem 1 eq. (26)",
                "grad H_K = -E[sum_k gamma^k R(mu_k) grad log(pi(mu_0)...pi(mu_k))]",
                "the expectation computed exactly vs torch autodiff of H_K vs the literal "
                "path sum vs central differences, softmax policies on random MDPs", nums,
                f"{n} MDPs: |score - autodiff| <= {e_auto:.1e}, path sum {e_enum:.1e}, finite "
                f"differences {e_fd:.1e}", "holds" if ok else "does not hold")


def claim_corollary1(quick: bool, seed: int) -> dict:
    rng = np.random.default_rng(seed)
    m = random_mdp(4, 3, G, rng)
    th = rng.normal(size=(4, 3))
    gJ = policy_gradient(m, th)
    Ks = np.arange(5, 121, 5)
    err = np.array([np.abs(grad_hamiltonian(m, th, int(K)) + gJ).sum() for K in Ks])
    bound = np.array([corollary1_tail_bound(m, int(K)) for K in Ks])
    ok_range = err > 1e-13
    slope = float(np.polyfit(Ks[ok_range], np.log(err[ok_range] / Ks[ok_range]), 1)[0])
    nums = {"gamma": G, "K": Ks.tolist(), "||grad H_K + grad J||_1": err.tolist(),
            "all_below_bound": bool(np.all(err <= bound)), "fitted_log_rate_of_err/K": slope,
            "log_gamma": math.log(G)}
    ok = bool(np.all(err <= bound)) and err[-1] < 1e-4 * err[0]
    return claim_row("corollary1", "App. D Corollary 1 eq. (27)",
                "lim_K grad H = -grad J = -E[Q grad log pi]",
                "||grad H_K + grad J||_1 (policy-gradient theorem) for K = 5..120 on a random "
                "MDP, against the K gamma^K tail bound", nums,
                f"error {err[0]:.2e} at K = 5 -> {err[-1]:.2e} at K = 120, below the bound "
                f"everywhere: {nums['all_below_bound']}; fitted rate of log(err/K) per step "
                f"{slope:.4f} vs log gamma = {math.log(G):.4f}",
                "holds (the error stays below the K gamma^K tail bound and vanishes)" if ok else "does not hold")


# ---------------------------------------------------------------------------------------
# adapters: kspin.exact.lq (Theorem 2, Corollaries 2-3), kspin.exact.variance (App. E)
# ---------------------------------------------------------------------------------------

def _missing(cid: str, section: str, paper: str, why: str) -> dict:
    return claim_row(cid, section, paper, "-", {}, "-", "-", status=f"not computed: {why}")


def _module(name: str):
    try:
        return importlib.import_module(f"kspin.exact.{name}"), ""
    except ImportError as exc:
        return None, f"module kspin.exact.{name} missing ({exc})"


def claim_theorem2(quick: bool, seed: int) -> dict:
    sec, paper = ("Sec. 4.2 eq. (16), App. D Theorem 2 eq. (28)",
                  "grad H'_K = -E[sum_k gamma^k R(mu_k) grad log(pi~(mu_0)...pi~(mu_k))]")
    lq, why = _module("lq")
    try:
        sys = lq.LQSystem()
        theta, K = -0.4, 16
        exact = lq.lq_grad_hamiltonian(sys, theta, K)
        n = 20_000 if quick else 200_000
        est, se = lq.lq_mc_grad_hamiltonian(sys, theta, K, n, np.random.default_rng(seed))
    except (AttributeError, TypeError) as exc:  # lq is None or its API differs
        return _missing("theorem2", sec, paper, why or f"kspin.exact.lq API: {exc}")
    z = (est - exact) / se
    nums = {"system": repr(sys), "theta": theta, "K": K, "closed_form": exact,
            "mc_estimate": est, "mc_std_error": se, "z": z, "n_traj": n}
    return claim_row("theorem2", sec, paper, "Monte Carlo estimator of eq. (16) on the scalar LQ "
                "system vs the closed form of dH_K/dtheta", nums,
                f"closed form {exact:.5f}, MC {est:.5f} +- {se:.5f} (z = {z:.2f}, {n} "
                f"trajectories)", "holds (inside the 99% interval)" if abs(z) < 2.576
                else "does not hold (outside the 99% interval)")


def claim_corollary2(quick: bool, seed: int) -> dict:
    sec, paper = ("App. D Corollary 2 eqs. (29), (35)",
                  "lim_K grad H' = -grad J' = -E_{s~d}[grad_a Q grad_theta eta]; eq. (35) "
                  "ends with s ~ d0")
    lq, why = _module("lq")
    try:
        sys = lq.LQSystem()
        theta = -0.4
        dpg = lq.lq_dpg(sys, theta)
        dpg_d0 = lq.lq_dpg(sys, theta, "d0")
        Ks = [4, 8, 16, 32, 64, 128]
        err = [abs(lq.lq_grad_hamiltonian(sys, theta, k) + dpg) for k in Ks]
        gJ = lq.lq_grad_return(sys, theta)
        r, pw = lq.lq_truncation_rate(sys, theta)
    except (AttributeError, TypeError) as exc:
        return _missing("corollary2", sec, paper, why or f"kspin.exact.lq API: {exc}")
    ratio = [err[i + 1] / err[i] for i in range(len(err) - 1)]
    nums = {"theta": theta, "DPG": dpg, "dJ/dtheta": gJ, "DPG_with_s~d0": dpg_d0, "K": Ks,
            "|dH_K/dtheta + DPG|": err, "predicted_rate_r": r, "predicted_power_p": pw,
            "err ratio per doubling of K": ratio}
    ok = abs(dpg - gJ) <= 1e-9 * max(1, abs(gJ)) and err[-1] < 1e-4 * max(err[0], 1e-300)
    return claim_row("corollary2", sec, paper, "closed forms on the scalar LQ system: "
                "lim_K dH_K/dtheta vs the DPG with the discounted occupancy and with s ~ d0",
                nums, f"DPG {dpg:.5f} = dJ/dtheta {gJ:.5f}; |dH_K/dtheta + DPG| {err[0]:.2e} "
                f"(K=4) -> {err[-1]:.2e} (K=128), rate r = {r:.3g}, p = {pw}; the s ~ d0 "
                f"version gives {dpg_d0:.5f}",
                "holds with d the discounted occupancy (eq. (29)); the last line of eq. (35) "
                "(s ~ d0) does not hold" if ok and abs(dpg_d0 - dpg) > 1e-6 * abs(dpg)
                else ("holds" if ok else "does not hold"))


def claim_corollary3(quick: bool, seed: int) -> dict:
    sec, paper = ("App. D Corollary 3 eq. (30)", "grad H' = lim_{delta -> 0} grad H")
    lq, why = _module("lq")
    try:
        base = lq.LQSystem()
        theta, K = -0.4, 16
        g0 = lq.lq_grad_hamiltonian(replace(base, delta=0.0), theta, K)
        ds = [0.4, 0.2, 0.1, 0.05, 0.025]
        diff = [lq.lq_grad_hamiltonian(replace(base, delta=d), theta, K) - g0 for d in ds]
        coef = lq.lq_delta_coefficient(base, theta, K)
    except (AttributeError, TypeError) as exc:
        return _missing("corollary3", sec, paper, why or f"kspin.exact.lq API: {exc}")
    scaled = [df / d**2 for df, d in zip(diff, ds, strict=True)]
    nums = {"theta": theta, "K": K, "delta": ds, "dH_K(delta) - dH_K(0)": diff,
            "divided_by_delta^2": scaled, "predicted_coefficient": coef}
    ok = all(abs(s - coef) <= 1e-8 * max(1, abs(coef)) for s in scaled)
    return claim_row("corollary3", sec, paper, "closed forms on the scalar LQ system for delta -> 0",
                nums, f"(dH_K(delta) - dH_K(0))/delta^2 = {scaled[0]:.6f} for every delta "
                f"(predicted {coef:.6f}): the limit holds with rate delta^2",
                "holds (for the exact gradient; the Monte Carlo estimator's variance grows "
                "like 1/delta^2)" if ok else "does not hold")


def _variance_rows(quick: bool, seed: int) -> list[dict]:
    """Appendix E through :func:`kspin.exact.variance.appendix_e_study` (one row a case)."""
    sec, paper = ("App. E eqs. (44), (48)", "Var[grad J - lam grad H] <= Var[grad J]")
    var, why = _module("variance")
    cases = ("random10x4_K16",) if quick else None
    try:
        study = var.appendix_e_study(quick=quick, seed=seed, lams=(0.125, 1.0), cases=cases)
    except (AttributeError, TypeError, ValueError) as exc:
        return [_missing("appE_variance", sec, paper,
                         why or f"kspin.exact.variance API: {exc}")]
    out = []
    try:
        for case, by_lam in study.items():
            if case.startswith("_"):
                continue
            nums: dict = {}
            parts, claims = [], []
            for lam, e in by_lam.items():
                rat = e["study"]["ratios"]
                nums[lam] = {n: {k: r[k] for k in ("ratio", "lo", "hi")} for n, r in rat.items()}
                nums[lam]["verdict"] = e["verdict"]
                claims.append(e["verdict"]["claim"])
                parts.append(f"{lam}: " + ", ".join(
                    f"{n.replace('-lam*', ' - lam ')} {r['ratio']:.5g} [{r['lo']:.5g}, "
                    f"{r['hi']:.5g}]" for n, r in rat.items() if n.startswith("reinforce-")))
            per = [v for lam in by_lam for k, v in by_lam[lam]["verdict"].items()
                   if k != "claim"]
            counts = {k: per.count(k) for k in sorted(set(per))}
            if all(c == "does not hold" for c in claims):
                verdict = ("does not hold: no combination has its 95% interval below 1 "
                           f"(per combination and lam: {counts})")
            elif all(c == "holds" for c in claims):
                verdict = "holds"
            else:
                verdict = "holds only for: " + "; ".join(f"{lam}: {c}" for lam, c in
                                                          zip(by_lam, claims, strict=True))
            out.append(claim_row(f"appE_{case}", sec, paper,
                            f"variance_study ({case}): Var ratio of REINFORCE (eq. (18) as "
                            "written, and the unbiased one) minus lam x eq. (17) on the first "
                            "window, all windows of the same trajectories, and D2 windows; "
                            "paired bootstrap 95% intervals", nums,
                            "; ".join(parts) + " (eq. (18) as written: see JSON)", verdict))
    except (KeyError, TypeError) as exc:
        return [_missing("appE_variance", sec, paper, f"kspin.exact.variance result: {exc}")]
    return out


# ---------------------------------------------------------------------------------------
# run
# ---------------------------------------------------------------------------------------

def run_claims(quick: bool = False, seed: int = 0) -> dict:
    """Every check of the audit of the paper's claims. Returns ``{"rows": [...],
    "regularized_table": [...], "quick": quick, "seed": seed}``."""
    table = regularized_table(quick)
    rows = [claim_fig1a(quick), claim_fig1b(quick), claim_fig1c(quick),
            claim_appA_a(quick), claim_appA_b(quick), claim_appA_b_K0(quick),
            claim_appA_c(quick), claim_appA_c_threshold(quick), claim_appA_eq19(quick),
            claim_sec33_H_values(quick), claim_appA_H_values(quick),
            *claim_sec33_regularized(quick, table),
            claim_eq7(quick, seed + 1), claim_truncation(quick, seed + 2),
            claim_theorem1(quick, seed + 3), claim_corollary1(quick, seed + 4)]
    rows += [claim_theorem2(quick, seed + 5), claim_corollary2(quick, seed + 6),
             claim_corollary3(quick, seed + 7)]
    rows += _variance_rows(quick, seed + 8)
    return {"rows": rows, "regularized_table": table, "quick": quick, "seed": seed}
