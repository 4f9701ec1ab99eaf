"""DQN and DHN (Appendix I, Algorithm 3) on the tabular tasks: the tabular policy, the exact
and Monte Carlo scores, the DHN update, smoke runs of both algorithms on both tasks, resume,
bad input."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest
import torch

import kspin.exact as ex
from kspin.deep import DHNConfig, DQNConfig, tabular_policy, train
from kspin.deep.algos.dhn import DHN, dhn_loss, window_logp
from kspin.deep.checkpoint import load_policy_file
from kspin.deep.cli import main
from kspin.deep.hterm import hterm_objective, hterm_objective_naive
from kspin.deep.tabular import (
    finite_horizon_return,
    mean_interval,
    monte_carlo_score,
    net_of_seed,
    optimal_finite_horizon_return,
    stability,
    stacked_net,
    tabular_model,
)

FL = "FrozenLake8x8-v1"
GW = "kspin/Gridworld-v0"
TINY = {"hidden_sizes": (16, 16, 16), "eval_agents": 5, "eval_episodes": 2, "eval_interval": 1,
        "quiet": True}


def _dqn(out: Path, env_id: str = FL, **kw) -> DQNConfig:
    return DQNConfig(**{"env_id": env_id, "seeds": (0, 1), "total_steps": 600,
                        "steps_per_iteration": 200, "learning_starts": 100,
                        "target_network_frequency": 50, "out": str(out), **TINY, **kw})


def _dhn(out: Path, env_id: str = FL, **kw) -> DHNConfig:
    return DHNConfig(**{"env_id": env_id, "seeds": (0, 1), "total_steps": 300,
                        "steps_per_episode": 100, "gradient_steps": 2, "batch_windows": 8,
                        "out": str(out), **TINY, **kw})


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """Smoke runs of both algorithms on both tasks (FrozenLake not slippery for DHN: it
    exercises --env-kwargs)."""
    base = tmp_path_factory.mktemp("tabular_runs")
    out = {}
    for name, cfg in {
        "dqn_fl": _dqn(base / "dqn_fl"),
        "dqn_gw": _dqn(base / "dqn_gw", GW),
        "dhn_fl": _dhn(base / "dhn_fl", env_kwargs={"is_slippery": False}),
        "dhn_gw": _dhn(base / "dhn_gw", GW),
    }.items():
        out[name] = train(cfg)
    return out


def _rows(path: Path) -> list[dict[str, str]]:
    with open(path / "metrics.csv") as f:
        return list(csv.DictReader(f))


# ------------------------------------------------------------------------------ smoke runs
@pytest.mark.parametrize("name", ["dqn_fl", "dqn_gw", "dhn_fl", "dhn_gw"])
def test_smoke_runs_write_metrics_and_eval(runs: dict[str, Path], name: str) -> None:
    run = runs[name]
    rows = _rows(run)
    assert len(rows) == 3
    for col in ("charts/transitions_learned", "eval/exact", "eval/mc", "eval/exact/seed_0",
                "eval/mc/seed_1", "charts/episodic_return"):
        assert col in rows[0], col
    assert float(rows[-1]["charts/transitions_learned"]) > 0
    ev = json.loads((run / "eval.json").read_text())
    tab = ev["tabular"]
    assert set(tab["seeds"]) == {"0", "1"}
    assert tab["horizon"] == 100 and tab["agents"] == 5
    assert len(tab["history"]["exact"]) == 3  # eval_interval 1: every iteration
    for seed in ("0", "1"):
        exact = tab["seeds"][seed]["exact"]
        assert exact == pytest.approx(float(rows[-1][f"eval/exact/seed_{seed}"]))
        if "fl" in name:
            assert 0.0 <= exact <= 1.0
    stab = tab["stability"]
    assert len(stab["max_drop"]["per_seed"]) == 2
    assert 0 <= stab["frac_below_best"]["mean"] <= 1
    assert len(stab["max_drop"]["ci95"]) == 2


def test_env_kwargs_false_string_is_a_bool(tmp_path: Path) -> None:
    out = tmp_path / "r"
    rc = main(["--env", FL, "--algo", "dhn", "--env-kwargs", "is_slippery=false", "--seeds", "0",
               "--total-steps", "100", "--steps-per-episode", "100", "--hidden-sizes", "8",
               "--eval-agents", "2", "--eval-episodes", "1", "--eval-interval", "0", "--quiet",
               "--out", str(out)])
    assert rc == 0
    cfg = json.loads((out / "config.json").read_text())
    assert cfg["env_kwargs"] == {"is_slippery": False}
    assert cfg["algo"] == "dhn" and cfg["steps_per_episode"] == 100


# ------------------------------------------------------------------------------ tabular form
@pytest.mark.parametrize("name", ["dqn_fl", "dhn_gw"])
def test_tabular_policy_equals_the_network_on_every_state(runs: dict[str, Path],
                                                          name: str) -> None:
    run = runs[name]
    cfg = json.loads((run / "config.json").read_text())
    state = load_policy_file(run / "policy.pt")
    key = "q" if name.startswith("dqn") else "net"
    n = 64 if name.endswith("fl") else 100
    for i, seed in enumerate((0, 1)):
        pi = tabular_policy(run, seed)
        assert pi.shape == (n, 4)
        np.testing.assert_allclose(pi.sum(1), 1.0, atol=1e-12)
        net = net_of_seed(state[key], i, n, tuple(cfg["hidden_sizes"]), cfg["activation"])
        for s in range(n):  # one forward per state, on its one-hot observation
            x = torch.zeros(1, 1, n)
            x[0, 0, s] = 1.0
            with torch.no_grad():
                out = net(x)[0, 0].double().numpy()
            if key == "net":
                expect = np.exp(out - out.max()) / np.exp(out - out.max()).sum()
                np.testing.assert_allclose(pi[s], expect, rtol=1e-6, atol=1e-9)
            else:
                best = out == out.max()
                np.testing.assert_array_equal(pi[s], best / best.sum())


def test_load_policy_takes_state_indices_on_a_discrete_task(runs: dict[str, Path]) -> None:
    from kspin.deep import load_policy

    policy = load_policy(runs["dqn_fl"], 1)
    pi = tabular_policy(runs["dqn_fl"], 1)
    acts = policy(np.arange(64))  # [B] state indices -> [B, 1] action indices
    assert acts.shape == (64, 1) and policy(5).shape == (1,)
    for s in range(64):  # the deterministic action is one of the greedy ones
        assert pi[s, int(acts[s, 0])] > 0


def test_tabular_policy_errors(runs: dict[str, Path]) -> None:
    with pytest.raises(ValueError, match=r"seed: got 7, accepted: one of the run's seeds"):
        tabular_policy(runs["dqn_fl"], 7)


# ------------------------------------------------------------------------------ scores
def test_finite_horizon_return_is_minus_the_k_step_hamiltonian() -> None:
    rng = np.random.default_rng(0)
    for mdp in (ex.frozenlake("8x8", True, gamma=1.0), ex.gridworld(gamma=1.0)):
        pi = rng.dirichlet(np.ones(4), size=mdp.n_states)
        got = finite_horizon_return(mdp.P, mdp.R, mdp.d0, pi, 100)
        assert got == pytest.approx(-ex.hamiltonian(mdp, pi, 100, method="dp"), rel=1e-10)


def test_optimal_finite_horizon_return_is_the_ceiling() -> None:
    # a 2-state chain: from state 0, 'stay' pays 1 per step, 'go' pays 0 now and moves to
    # the absorbing state 1 that pays 3 per step: over H steps the best is 3 (H - 1), or H
    # when H = 1
    P = np.zeros((2, 2, 2))
    P[0, 0, 0] = P[0, 1, 1] = P[1, :, 1] = 1.0
    R = np.array([[1.0, 0.0], [3.0, 3.0]])
    d0 = np.array([1.0, 0.0])
    assert optimal_finite_horizon_return(P, R, d0, 0) == 0.0
    assert optimal_finite_horizon_return(P, R, d0, 1) == 1.0
    assert optimal_finite_horizon_return(P, R, d0, 5) == 12.0
    rng = np.random.default_rng(1)
    for mdp in (ex.frozenlake("8x8", True, gamma=1.0), ex.gridworld(gamma=1.0)):
        best = optimal_finite_horizon_return(mdp.P, mdp.R, mdp.d0, 100)
        for _ in range(5):
            pi = rng.dirichlet(np.ones(4), size=mdp.n_states)
            assert finite_horizon_return(mdp.P, mdp.R, mdp.d0, pi, 100) <= best + 1e-12
        disc = ex.frozenlake("8x8", True, gamma=0.999) if "lake" in mdp.name.lower() else None
        if disc is not None:  # a near-optimal stationary policy comes close to the ceiling
            _, pi = ex.bellman_optimality(disc, ex.value_iteration(disc).V)
            got = finite_horizon_return(mdp.P, mdp.R, mdp.d0, pi, 100)
            assert 0.8 * best <= got <= best + 1e-12
    with pytest.raises(ValueError, match="horizon: got -1"):
        optimal_finite_horizon_return(P, R, d0, -1)
    with pytest.raises(ValueError, match="horizon: got 2.5"):
        optimal_finite_horizon_return(P, R, d0, 2.5)
    with pytest.raises(ValueError, match=r"P, R, d0: got .*accepted: \[S, A, S\]"):
        optimal_finite_horizon_return(P, R[:, :1], d0, 3)
    pi = np.full(R.shape, 1.0 / R.shape[1])
    with pytest.raises(ValueError, match=r"^horizon: got -1, accepted: an int >= 0"):
        finite_horizon_return(P, R, d0, pi, -1)
    with pytest.raises(ValueError, match=r"^pi: got 'shape \(\d+, 1\)', accepted: \[S, A\]"):
        finite_horizon_return(P, R, d0, pi[:, :1], 3)
    with pytest.raises(ValueError, match=r"^agents: got 0, accepted: an int >= 1"):
        monte_carlo_score(FL, {}, pi, 0, 100, seed=0, index=1)


def test_exact_success_probability_inside_the_monte_carlo_ci() -> None:
    mdp = tabular_model(FL, {})
    disc = ex.frozenlake("8x8", True, gamma=0.99)  # a fixed policy: greedy in V*_0.99
    _, pi = ex.bellman_optimality(disc, ex.value_iteration(disc).V)
    exact = finite_horizon_return(mdp.P, mdp.R, mdp.d0, pi, 100)
    assert 0.05 < exact < 0.95
    rets = monte_carlo_score(FL, {}, pi, 50, 100, seed=0, index=1)  # the paper's 50 agents
    lo, hi = mean_interval(rets)
    assert lo <= exact <= hi
    many = monte_carlo_score(FL, {}, pi, 1000, 100, seed=1, index=1)
    se = np.sqrt(exact * (1 - exact) / 1000)
    assert abs(many.mean() - exact) < 4 * se


def test_stability_measure() -> None:
    e = np.array([[0.1, 0.5], [0.6, 0.5], [0.2, 0.7], [0.6, 0.7]])
    st = stability(e)
    assert st["max_drop"]["per_seed"] == pytest.approx([0.4, 0.0])
    assert st["frac_below_best"]["per_seed"] == pytest.approx([0.25, 0.0])
    assert st["max_drop"]["mean"] == pytest.approx(0.2)


# ------------------------------------------------------------------------------ the DHN loss
def test_dhn_loss_is_exactly_minus_hterm_objective() -> None:
    torch.manual_seed(0)
    net = stacked_net(2, 10, (8, 8), 4, "relu", 1.0, [1, 2])
    obs = torch.eye(10)[torch.randint(0, 10, (2, 5, 6))]
    act = torch.randint(0, 4, (2, 5, 6))
    rew = torch.rand(2, 5, 6)
    loss = dhn_loss(net, obs, act, rew, 0.9)
    logp = window_logp(net, obs, act)
    assert torch.equal(loss, -hterm_objective(logp, rew, 0.9))
    # its gradient is eq. (17)'s grad H_hat (the literal O(K^2) sum)
    g = torch.autograd.grad(loss.sum(), list(net.parameters()))
    ref = torch.autograd.grad(-hterm_objective_naive(window_logp(net, obs, act), rew, 0.9).sum(),
                              list(net.parameters()))
    for a, b in zip(g, ref, strict=True):
        torch.testing.assert_close(a, b, rtol=1e-5, atol=1e-6)


def _dhn_algo(tmp_path: Path) -> DHN:
    cfg = DHNConfig(env_id=GW, seeds=(0,), total_steps=100, k=4, batch_windows=8,
                    hidden_sizes=(16,), out=str(tmp_path), quiet=True).validate()
    return DHN(cfg.resolved(str(tmp_path)), tmp_path)


def test_dhn_step_moves_probability_toward_the_high_reward_window(tmp_path: Path) -> None:
    algo = _dhn_algo(tmp_path)
    states = np.array([[11.0], [12.0], [13.0], [14.0]])
    # a hand-made D: the same states, actions "right" (2) paid 10 per step, "left" (0) paid 0
    algo.d2.add_episode(0, states, np.full((4, 1), 2.0), np.full(4, 10.0))
    algo.d2.add_episode(0, states, np.full((4, 1), 0.0), np.zeros(4))
    before = algo.policy_tables()[0]
    loss = algo.gradient_step()
    after = algo.policy_tables()[0]
    assert np.isfinite(loss).all()
    for s in (11, 12, 13, 14):
        assert after[s, 2] > before[s, 2]
    algo.close()


def test_dhn_gradient_step_uses_minus_hterm_objective(tmp_path: Path) -> None:
    algo = _dhn_algo(tmp_path)
    states = np.array([[1.0], [2.0], [3.0], [4.0], [5.0]])
    algo.d2.add_episode(0, states, np.array([[0.0], [1.0], [2.0], [3.0], [1.0]]),
                        np.array([0.0, 10.0, 0.0, 10.0, 0.0]))
    rng_state = algo.rngs[0].bit_generator.state
    obs, act, rew, _mask = algo.windows()
    algo.rngs[0].bit_generator.state = rng_state  # the step draws the same windows
    expect = -hterm_objective(window_logp(algo.net, obs, act), rew, algo.cfg.gamma)
    got = algo.gradient_step()
    np.testing.assert_allclose(got, expect.detach().numpy(), rtol=1e-6)
    algo.close()


# ------------------------------------------------------------------------------ resume
@pytest.mark.parametrize("algo", ["dqn", "dhn"])
def test_resume_continues_the_same_run(tmp_path: Path, algo: str) -> None:
    make = _dqn if algo == "dqn" else _dhn
    full = train(make(tmp_path / "full", GW, checkpoint_every=1, seeds=(0,)))
    cut = tmp_path / "cut"  # stopped after two iterations, each checkpointed
    train(make(cut, GW, checkpoint_every=1, seeds=(0,)), callback=lambda p: p.update < 2)
    assert not (cut / "eval.json").exists()
    train(resume=cut)
    drop = ("time/elapsed_s", "charts/SPS")
    strip = [{k: v for k, v in r.items() if k not in drop} for r in _rows(full)]
    assert [{k: v for k, v in r.items() if k not in drop} for r in _rows(cut)] == strip
    ev_full = json.loads((full / "eval.json").read_text())
    ev_cut = json.loads((cut / "eval.json").read_text())
    assert ev_cut["tabular"] == ev_full["tabular"]


# ------------------------------------------------------------------------------ bad input
def test_dhn_refuses_a_box_observation_space(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match=r"^env_id: got 'CartPole-v1' \(observation space "
                       r"Box.*accepted: an env with Discrete observation and action spaces"):
        _dhn(tmp_path, "CartPole-v1").validate()


def test_an_env_that_goes_on_after_its_episodes_end_is_refused(tmp_path: Path) -> None:
    """CliffWalking's P table moves on from the goal at -1 a step, so a horizon-100 exact
    score would count reward after the episode's end: refused naming env_id and the state."""
    with pytest.raises(ValueError, match=r"^env_id: got 'CliffWalking-v1', accepted: .*whose "
                       r"terminal states absorb with zero reward \(state 47"):
        _dhn(tmp_path, "CliffWalking-v1").validate()


def test_dhn_refuses_k_longer_than_the_episode_limit(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match=r"^k: got 101, accepted: an int in \[1, 100\]"):
        _dhn(tmp_path, GW, k=101).validate()
    assert main(["--env", GW, "--algo", "dhn", "--k", "300", "--quiet",
                 "--out", str(tmp_path / "x")]) == 2


def test_dqn_field_errors(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match=r"^end_e: got 2\.0, accepted: a float in \[0, 1\]"):
        _dqn(tmp_path, end_e=2.0).validate()
    with pytest.raises(ValueError, match=r"^eval_agents: got 0, accepted: an int >= 1"):
        _dqn(tmp_path, eval_agents=0).validate()


# ------------------------------------------------------------------------------ Fig. 9
def test_fig9_quick_mode(tmp_path: Path) -> None:
    import importlib.util

    path = Path(__file__).resolve().parents[2] / "paper_figs" / "fig9_dhn_vs_dqn.py"
    spec = importlib.util.spec_from_file_location("fig9_dhn_vs_dqn", path)
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    assert mod.main(["--quick", "--out", str(tmp_path)]) == 0
    assert (tmp_path / "fig9_dhn_vs_dqn.png").stat().st_size > 0
    doc = json.loads((tmp_path / "fig9_summary.json").read_text())
    summary, numbers = doc["runs"], doc["numbers"]
    assert numbers["FrozenLake"]["optimum"] == pytest.approx(0.6407, abs=1e-4)
    for task in ("FrozenLake", "Gridworld"):
        t = numbers[task]
        assert set(t["algos"]) == {"dqn", "dhn"}
        assert set(t["dhn_minus_dqn"]) == {"max_drop", "frac_below_best"}
        r = t["algos"]["dhn"]["reach_50pct_transitions"]
        assert len(r["per_seed"]) == 10 and 0 <= r["reached"] <= 10
    assert mod.first_reach(np.array([1.0, 2.0, 3.0]), np.array([[0.1, 0.0], [0.6, 0.0],
                                                                 [0.4, 0.7]]), 0.5).tolist() \
        == [2.0, 3.0]
    assert np.isinf(mod.first_reach(np.array([1.0]), np.array([[0.0]]), 0.5)).all()
    md = (tmp_path / "fig9_summary.md").read_text()
    assert md.count("| FrozenLake (optimum 0.6407) |") == 2 and "DHN minus DQN" in md
    assert {(r["algo"], r["task"]) for r in summary} == {
        ("dqn", "FrozenLake"), ("dhn", "FrozenLake"), ("dqn", "Gridworld"), ("dhn", "Gridworld")}
    assert all(len(r["seeds"]) == 10 for r in summary)
    assert all(r["final"]["stability"]["max_drop"]["ci95"] is not None for r in summary)
