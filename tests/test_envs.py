"""FrozenLake and the Gridworld: the tabular models equal the Gymnasium environments."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from scipy import optimize, stats

import kspin  # noqa: F401  (registers kspin/Gridworld-v0)
from kspin.exact import draw_gridworld, frozenlake, gridworld, value, value_iteration


def _chi2_pvalue(counts: np.ndarray, probs: np.ndarray) -> tuple[float, float, int]:
    """Pooled Pearson chi-square over rows (each row a categorical sample)."""
    stat, dof = 0.0, 0
    for c, p in zip(counts, probs, strict=True):
        support = p > 0
        assert c[~support].sum() == 0, "a transition the model gives probability 0 happened"
        n = c.sum()
        exp = n * p[support]
        stat += float(((c[support] - exp) ** 2 / exp).sum())
        dof += int(support.sum()) - 1
    return stat, stats.chi2.sf(stat, dof) if dof else 1.0, dof


def _sample_table(env, mdp, set_state, n: int, seed: int):
    u = env.unwrapped
    S, A = mdp.n_states, mdp.n_actions
    counts = np.zeros((S, A, S), dtype=np.int64)
    env.reset(seed=seed)
    for s in np.flatnonzero(~mdp.terminal):
        for a in range(A):
            for _ in range(n):
                set_state(u, int(s))
                s2, r, term, trunc, _ = u.step(a)
                counts[s, a, s2] += 1
                want_r = mdp.R_sas[s, a, s2] if mdp.R_sas is not None else mdp.R[s, a]
                assert r == pytest.approx(want_r)
                assert term == bool(mdp.terminal[s2])
                assert not trunc
    live = ~mdp.terminal
    return counts[live].reshape(-1, S), mdp.P[live].reshape(-1, S)


@pytest.mark.parametrize("map_name,n", [("4x4", 400), ("8x8", 150)])
def test_frozenlake_model_matches_sampled_env(map_name, n):
    mdp = frozenlake(map_name, is_slippery=True)
    env = gym.make("FrozenLake-v1", map_name=map_name, is_slippery=True)

    def set_state(u, s):
        u.s = s

    counts, probs = _sample_table(env, mdp, set_state, n, seed=123)
    stat, p, dof = _chi2_pvalue(counts, probs)
    assert p > 1e-4, (stat, dof)
    # the start distribution
    starts = np.bincount([env.reset(seed=i)[0] for i in range(50)], minlength=mdp.n_states)
    assert starts[0] == 50 and mdp.d0[0] == 1.0


def test_frozenlake_not_slippery_is_deterministic():
    mdp = frozenlake("4x4", is_slippery=False)
    assert set(np.unique(mdp.P)) <= {0.0, 1.0}
    assert value_iteration(mdp, 0.0).V[0] == pytest.approx(1.0)


def _lp_optimal_success(env) -> float:
    """Independent computation: maximal reachability probability as a linear program.

    The least V >= 0 with V(s) >= sum_s' p (r + V(s')) for every action (gamma = 1) is the
    optimal value; minimise sum V subject to those inequalities, read off Gymnasium's raw
    transition lists.
    """
    u = env.unwrapped
    nS, nA = u.observation_space.n, u.action_space.n
    A_ub, b_ub = [], []
    for s in range(nS):
        for a in range(nA):
            row = np.zeros(nS)
            row[s] -= 1.0
            rhs = 0.0
            for p, s2, r, done in u.P[s][a]:
                if not (done and s2 == s):
                    row[s2] += p
                rhs -= p * r
            if u.P[s][a] == [(1.0, s, 0, True)]:
                continue  # terminal: V = 0
            A_ub.append(row)
            b_ub.append(rhs)
    res = optimize.linprog(np.ones(nS), A_ub=np.array(A_ub), b_ub=np.array(b_ub),
                           bounds=[(0, 1)] * nS, method="highs")
    assert res.success
    return float(res.x[0])


def test_frozenlake_4x4_optimal_success_probability():
    mdp = frozenlake("4x4", is_slippery=True, gamma=1.0)
    vi = value_iteration(mdp, 0.0, tol=1e-13)
    assert vi.converged
    env = gym.make("FrozenLake-v1", map_name="4x4", is_slippery=True)
    lp = _lp_optimal_success(env)
    assert vi.V[0] == pytest.approx(lp, abs=1e-8)
    assert vi.V[0] == pytest.approx(14 / 17, abs=1e-8)  # the known closed-form answer
    # the greedy policy achieves it: -H of the policy equals the optimal value
    assert value(mdp, vi.policy)[0] == pytest.approx(vi.V[0], abs=1e-8)


# ---------------------------------------------------------------- Gridworld

def _set_grid_state(u, s):
    u.s = s


@pytest.mark.parametrize("slip", [0.0, 0.3])
def test_gridworld_env_matches_tabular_model(slip):
    mdp = gridworld(slip=slip)
    env = gym.make("kspin/Gridworld-v0", slip=slip)
    counts, probs = _sample_table(env, mdp, _set_grid_state, 60 if slip else 3, seed=7)
    if slip == 0.0:
        assert np.array_equal(counts > 0, probs > 0)
    else:
        stat, p, dof = _chi2_pvalue(counts, probs)
        assert p > 1e-4, (stat, dof)


def test_gridworld_layout_and_start_distribution():
    mdp = gridworld()
    kind = mdp.info["kind"]
    assert kind.shape == (10, 10)
    assert (kind == "S").sum() == 10
    assert mdp.R_sas.max() == 10.0
    assert np.array_equal(mdp.terminal, (kind == "E").ravel())
    env = gym.make("kspin/Gridworld-v0")
    starts = np.array([env.reset(seed=i)[0] for i in range(3000)])
    assert set(np.unique(starts)) == set(np.flatnonzero(mdp.d0 > 0))
    counts = np.bincount(starts, minlength=100)[mdp.d0 > 0]
    assert stats.chisquare(counts).pvalue > 1e-4
    # teleport: stepping right from (2,1) lands on the target (7,5) of the transfer (2,2)
    env.reset(seed=0)
    env.unwrapped.s = 21
    s2, *_ = env.step(2)
    assert s2 == 75


def test_gridworld_env_is_a_valid_gymnasium_env():
    check_env(gym.make("kspin/Gridworld-v0").unwrapped, skip_render_check=True)
    env = gym.make("kspin/Gridworld-v0")
    assert env.spec.max_episode_steps == 100
    env.reset(seed=1)
    for t in range(200):
        _, _, term, trunc, _ = env.step(t % 4)
        if term or trunc:
            break
    assert term or t == 99
    a = [env.reset(seed=5)[0] for _ in range(2)]
    assert a[0] == a[1]
    with pytest.raises(ValueError, match=r"action: got 7, accepted: an integer in \[0, 3\]"):
        env.unwrapped.step(7)
    text = gym.make("kspin/Gridworld-v0", render_mode="ansi")
    text.reset(seed=0)
    assert "A" in text.render()


def test_gridworld_drawing_returns_a_figure(tmp_path):
    import matplotlib.figure

    mdp = gridworld()
    vi = value_iteration(mdp, 0.0)
    fig = draw_gridworld(mdp, values=vi.V, policy=vi.policy)
    assert isinstance(fig, matplotlib.figure.Figure)
    fig.savefig(tmp_path / "grid.png")
    assert (tmp_path / "grid.png").stat().st_size > 10_000
