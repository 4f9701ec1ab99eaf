"""Tabular tasks for kspin.deep (Appendix I: FrozenLake 8x8, the 10x10 Gridworld): the
network's policy on every state, its exact finite-horizon score, the paper's Monte Carlo
score, and the stability measure of the paper's "shock".

* **Observations** are one-hot vectors (``kspin/deep/envs.py``: a ``Discrete(n)``
  observation becomes ``eye(n)[obs]``), so a network's policy on *every* state is one
  forward on ``eye(n)``: :func:`tabular_policy` (from a finished run's ``policy.pt``) and
  :meth:`TabularAlgorithm.policy_tables` (from the live networks) give ``pi[s, a]``, rows
  summing to 1 (DHN: the softmax; DQN: greedy, ties split evenly).
* **Exact score** (:func:`finite_horizon_return`): the expected undiscounted reward of the
  first ``horizon`` steps from ``d0``, in :class:`kspin.exact.TabularMDP` terms (arrays
  ``P[s, a, s']``, ``R[s, a]``, ``d0``; terminal states absorbing with zero reward). On
  FrozenLake (reward 1 on entering the goal, then absorbing) it is the probability of
  reaching the goal within ``horizon`` steps; on the Gridworld the expected reward of
  ``horizon`` steps. It equals ``-kspin.exact.hamiltonian(mdp.with_gamma(1), pi, horizon)``
  (tested).
* **The paper's score** (:func:`monte_carlo_score`, App. I.2): ``agents`` agents walk
  ``horizon`` steps in the real Gymnasium env under the same tabular policy; the mean of
  their rewards (FrozenLake: the success rate).
* **Stability** (:func:`stability`): per seed, the largest drop of the exact score between
  consecutive evaluations and the fraction of evaluations below that seed's running best;
  across seeds their mean with a bootstrap 95% CI (:func:`kspin.deep.stats.summarize`).

The tabular model of an env (:func:`tabular_model`) is read from the env's own table:
toy-text envs through their ``P`` list (:func:`kspin.exact.frozenlake.frozenlake_table`)
where the states an episode ends in absorb with zero reward (FrozenLake; CliffWalking and
Taxi go on after their episodes end in that table and are refused by name),
``kspin/Gridworld-v0`` through :func:`kspin.exact.gridworld`.
"""

from __future__ import annotations

import math
from abc import abstractmethod
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
import torch

import kspin.exact  # noqa: F401 (registers kspin/Gridworld-v0)
import kspin.exact as ex
from kspin.deep.algorithm import ActFn, Algorithm
from kspin.deep.config import RunConfig, is_int
from kspin.deep.envs import derive_seed, make_env
from kspin.deep.networks import StackedMLP
from kspin.deep.stats import summarize
from kspin.exact.frozenlake import frozenlake_table
from kspin.validation import invalid

STREAM_MC = 5
"""RNG stream of the Monte Carlo evaluation: evaluation ``i`` (0 = the final one in
eval.json) of run seed ``seed`` draws actions from ``derive_seed(seed, 5, i, 0)`` and resets
agent ``j`` with ``derive_seed(seed, 5, i, j + 1)``."""

TABULAR_ACCEPTED = ("an env with Discrete observation and action spaces whose tabular model "
                    "kspin can read (toy-text envs with a P table such as FrozenLake8x8-v1, "
                    "or kspin/Gridworld-v0)")


# ---------------------------------------------------------------------------------- model
def tabular_model(env_id: str, env_kwargs: dict[str, Any] | None = None):
    """The env's :class:`kspin.exact.TabularMDP` with ``gamma = 1`` (the scores are
    undiscounted), read from the env itself; ``ValueError`` if kspin cannot read one."""
    env = make_env(env_id, env_kwargs)
    try:
        if isinstance(env, ex.GridworldEnv):
            return ex.gridworld(gamma=1.0, slip=env.slip)
        if hasattr(env, "P") and hasattr(env, "initial_state_distrib"):
            _check_terminals_absorb(env, env_id)
            P, R, d0 = frozenlake_table(env)
            return ex.TabularMDP(P, R, d0, 1.0, name=env_id)
    finally:
        env.close()
    raise invalid("env_id", env_id, TABULAR_ACCEPTED)


def _check_terminals_absorb(env: gym.Env, env_id: str) -> None:
    """Refuse a toy-text env whose ``P`` table goes on after an episode ends: the exact
    score counts reward until the horizon, so every state that a ``terminated`` transition
    enters must loop on itself with zero reward under every action (FrozenLake's holes and
    goal do; CliffWalking's goal and Taxi's drop-off state move on at -1 a step)."""
    table = env.unwrapped.P
    ends = {s2 for s in table for a in table[s] for _p, s2, _r, term in table[s][a] if term}
    for s in sorted(ends):
        outcomes = [o for a in table[s] for o in table[s][a]]
        if not all(s2 == s and r == 0 for p, s2, r, _t in outcomes if p > 0):
            raise invalid("env_id", env_id, TABULAR_ACCEPTED + " whose terminal states absorb "
                          f"with zero reward (state {s}, which an episode ends in, moves on or "
                          "pays reward in the env's P table, so the exact score would count "
                          "steps after the episode's end)")


def finite_horizon_return(P: np.ndarray, R: np.ndarray, d0: np.ndarray, pi: np.ndarray,
                          horizon: int) -> float:
    """``E[sum_{t < horizon} R(s_t, a_t)]`` for ``s_0 ~ d0``, ``a_t ~ pi(.|s_t)`` (exact).

    Args:
        P: ``[S, A, S]`` transition probabilities.
        R: ``[S, A]`` expected rewards (terminal states absorbing with zero reward).
        d0: ``[S]`` initial distribution.
        pi: ``[S, A]`` policy, rows on the simplex.
        horizon: number of steps (>= 0).

    Returns:
        The expected undiscounted reward of the first ``horizon`` steps (float64).

    Raises:
        ValueError: naming ``horizon`` or the arrays whose shapes do not fit.
    """
    P, R, d0 = _check_model(P, R, d0, horizon)
    pi = np.asarray(pi, dtype=np.float64)
    if pi.shape != R.shape:
        raise invalid("pi", f"shape {pi.shape}", f"[S, A] = {list(R.shape)}, as R")
    P_pi = np.einsum("sa,sat->st", pi, P)
    r_pi = np.einsum("sa,sa->s", pi, R)
    x = np.asarray(d0, dtype=np.float64)
    total = 0.0
    for _ in range(horizon):
        total += float(x @ r_pi)
        x = x @ P_pi
    return total


def _need_count(name: str, value: Any, low: int) -> None:
    """``value`` an int (numpy's too, not a bool) >= ``low``, else ``ValueError`` naming it."""
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < low:
        raise invalid(name, value, f"an int >= {low}")


def _check_model(P: Any, R: Any, d0: Any, horizon: Any
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(P, R, d0)`` as float64 arrays of shapes ``[S, A, S]``, ``[S, A]``, ``[S]``, and
    ``horizon`` an int >= 0; else ``ValueError`` naming what does not fit."""
    _need_count("horizon", horizon, 0)
    P = np.asarray(P, dtype=np.float64)
    R = np.asarray(R, dtype=np.float64)
    d0 = np.asarray(d0, dtype=np.float64)
    n_s = P.shape[0] if P.ndim == 3 else -1
    if P.ndim != 3 or P.shape[2] != n_s or R.shape != P.shape[:2] or d0.shape != (n_s,):
        raise invalid("P, R, d0", f"shapes {P.shape}, {R.shape}, {d0.shape}",
                      "[S, A, S], [S, A], [S]")
    return P, R, d0


def optimal_finite_horizon_return(P: np.ndarray, R: np.ndarray, d0: np.ndarray,
                                  horizon: int) -> float:
    """``max_pi E[sum_{t < horizon} R(s_t, a_t)]`` over all (time-dependent) policies, by
    backward induction ``V_h = max_a (R + P V_{h-1})``, ``V_0 = 0``: the ceiling of
    :func:`finite_horizon_return` for the same ``d0`` and ``horizon`` (a stationary policy,
    such as a network's tabular policy, can only reach it or stay below it).

    Args:
        P: ``[S, A, S]``; R: ``[S, A]``; d0: ``[S]``; horizon: steps (>= 0).

    Returns:
        The optimal expected undiscounted reward of the first ``horizon`` steps.
    """
    P, R, d0 = _check_model(P, R, d0, horizon)
    v = np.zeros(P.shape[0])
    for _ in range(int(horizon)):
        v = (R + P @ v).max(axis=1)
    return float(d0 @ v)


# ---------------------------------------------------------------------------------- policies
def greedy_table(q: np.ndarray) -> np.ndarray:
    """``pi[..., s, a]`` of the greedy policy of ``q [..., S, A]``: probability split evenly
    between the actions of exactly equal maximal value."""
    best = q == q.max(axis=-1, keepdims=True)
    return best / best.sum(axis=-1, keepdims=True)


def sample_actions(pi_rows: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """One action per row of ``pi_rows [B, A]`` by inverse CDF of one uniform each."""
    u = rng.random(pi_rows.shape[0])
    cdf = np.cumsum(pi_rows, axis=-1)
    return np.minimum((u[:, None] >= cdf).sum(axis=-1), pi_rows.shape[-1] - 1)


def monte_carlo_score(env_id: str, env_kwargs: dict[str, Any] | None, pi: np.ndarray,
                      agents: int, horizon: int, seed: int, index: int,
                      envs: list[gym.Env] | None = None) -> np.ndarray:
    """The paper's evaluation (App. I.2): ``agents`` agents walk ``horizon`` steps in the real
    env (stopping at termination) under the tabular policy ``pi [S, A]``.

    Returns the ``[agents]`` undiscounted returns (FrozenLake: 1.0 = reached the goal).
    Actions are drawn from ``derive_seed(seed, STREAM_MC, index, 0)``, agent ``j`` starts
    from ``reset(seed=derive_seed(seed, STREAM_MC, index, j + 1))``. ``envs``: ``agents``
    unwrapped instances of the env to reuse (each is reset here); ``None`` makes them.
    """
    _need_count("agents", agents, 1)
    _need_count("horizon", horizon, 0)
    rng = np.random.Generator(np.random.PCG64(derive_seed(seed, STREAM_MC, index, 0)))
    own = envs is None
    if envs is None:
        envs = [make_env(env_id, env_kwargs) for _ in range(agents)]
    space = envs[0].observation_space
    if len(envs) != agents:
        raise invalid("envs", f"{len(envs)} envs", f"one env per agent ({agents})")
    if np.shape(pi) != (int(space.n), int(envs[0].action_space.n)):
        raise invalid("pi", f"shape {np.shape(pi)}", f"[S, A] = [{int(space.n)}, "
                      f"{int(envs[0].action_space.n)}], the env's states and actions")
    o_start = int(space.start)
    a_start = int(envs[0].action_space.start)
    state = np.array([int(env.reset(seed=derive_seed(seed, STREAM_MC, index, j + 1))[0])
                      for j, env in enumerate(envs)], dtype=np.int64) - o_start
    ret = np.zeros(agents)
    alive = np.ones(agents, dtype=bool)
    for _ in range(horizon):
        idx = np.flatnonzero(alive)
        if idx.size == 0:
            break
        acts = sample_actions(pi[state[idx]], rng)
        for j, a in zip(idx, acts, strict=True):
            obs, r, term, trunc, _ = envs[j].step(a_start + int(a))
            ret[j] += r
            state[j] = int(obs) - o_start
            if term or trunc:
                alive[j] = False
    if own:
        for env in envs:
            env.close()
    return ret


def mean_interval(x: np.ndarray, confidence: float = 0.95) -> tuple[float, float]:
    """A ``confidence`` interval of the mean of ``x``: Wilson's score interval when every
    value is 0 or 1 (a success rate), else Student's t interval."""
    from scipy import stats

    x = np.asarray(x, dtype=np.float64)
    n = x.size
    if n == 0:
        return math.nan, math.nan
    if np.all((x == 0) | (x == 1)):
        ci = stats.binomtest(int(x.sum()), n).proportion_ci(confidence, method="wilson")
        return float(ci.low), float(ci.high)
    if n < 2:
        return math.nan, math.nan
    half = stats.t.ppf(0.5 + confidence / 2, n - 1) * x.std(ddof=1) / math.sqrt(n)
    return float(x.mean() - half), float(x.mean() + half)


# ---------------------------------------------------------------------------------- stability
def stability(scores: np.ndarray, rng: int = 0) -> dict[str, Any]:
    """The "shock" of App. I.2 from the exact scores ``[n_evals, S]`` of consecutive
    evaluations (time on axis 0, seeds on axis 1).

    Per seed: ``max_drop`` = ``max_i (e_{i-1} - e_i)`` (0 if it never drops; NaN with one
    evaluation), ``frac_below_best`` = share of evaluations with ``e_i`` below the running
    best ``max_{j <= i} e_j`` by more than 1e-12. Across seeds: the mean of each with a
    bootstrap 95% CI (:func:`kspin.deep.stats.summarize`, BCa).
    """
    e = np.asarray(scores, dtype=np.float64)
    if e.ndim != 2 or e.shape[0] < 1:
        raise invalid("scores", got=f"shape {e.shape}", accepted="[n_evals >= 1, n_seeds]")
    if e.shape[0] >= 2:
        max_drop = np.maximum((e[:-1] - e[1:]).max(axis=0), 0.0)
    else:
        max_drop = np.full(e.shape[1], np.nan)
    below = e < np.maximum.accumulate(e, axis=0) - 1e-12
    frac = below.mean(axis=0)
    out: dict[str, Any] = {}
    for name, v in (("max_drop", max_drop), ("frac_below_best", frac)):
        entry: dict[str, Any] = {"per_seed": [float(x) for x in v]}
        if np.all(np.isfinite(v)):
            s = summarize(v, rng=rng)
            entry.update(mean=s.mean, ci95=[s.mean_ci.low, s.mean_ci.high],
                         ci_method=s.mean_ci.method)
        out[name] = entry
    return out


# ---------------------------------------------------------------------------------- networks
def stacked_net(n_seeds: int, obs_dim: int, hidden: tuple[int, ...], n_out: int,
                activation: str, out_gain: float, init_seeds: list[int]) -> StackedMLP:
    """The MLP of DQN (Q values) and DHN (logits): ``obs_dim -> hidden... -> n_out``,
    stacked over seeds, orthogonal init (the repo's CleanRL ``layer_init``: gain sqrt(2)
    for hidden layers, ``out_gain`` for the output, zero biases) per seed."""
    net = StackedMLP(n_seeds, obs_dim, hidden, n_out, activation, out_gain)
    for s, init in enumerate(init_seeds):
        net.init_seed(s, torch.Generator().manual_seed(int(init)))
    return net


def net_of_seed(state: dict[str, torch.Tensor], seed_index: int, obs_dim: int,
                hidden: tuple[int, ...], activation: str) -> StackedMLP:
    """One seed's network (``S = 1``) from the stacked ``state_dict`` of a policy file."""
    n_out = int(state[f"layers.{len(hidden)}.weight"].shape[-1])
    net = StackedMLP(1, obs_dim, hidden, n_out, activation, 1.0)
    s = seed_index
    net.load_state_dict({k: v[s : s + 1].clone() for k, v in state.items()})
    net.eval()
    return net


@torch.no_grad()
def net_table(net: StackedMLP, n_states: int) -> np.ndarray:
    """The network's outputs on every one-hot state: ``[S_seeds, n_states, n_out]``."""
    w = net.layers[0].weight
    eye = torch.eye(n_states, dtype=w.dtype, device=w.device)
    x = eye.unsqueeze(0).expand(w.shape[0], n_states, n_states)
    return net(x).double().cpu().numpy()


# ---------------------------------------------------------------------------------- config
@dataclass
class TabularEvalConfig:
    """Evaluation of a tabular task during training (mixed into DQN's and DHN's configs)."""

    SEED_GROUPS: ClassVar[bool] = False  # the final tabular evaluation needs every seed

    eval_interval: int = 5000
    """Evaluate (exact + Monte Carlo: metrics ``eval/exact``, ``eval/mc``) every N env steps
    per seed (after the iteration that reaches each multiple of N), and always after the
    last iteration; 0 = only after the last. 5000: 100 points over 500,000 steps."""
    eval_agents: int = 50
    """Agents of the paper's Monte Carlo evaluation (App. I.2: 50)."""
    eval_horizon: int = 100
    """Steps each agent walks, and the horizon of the exact score (App. I.2: 100)."""

    def _validate_tabular_fields(self) -> None:
        need = self.need  # type: ignore[attr-defined]
        need(is_int(self.eval_interval) and self.eval_interval >= 0, "eval_interval",
             "an int >= 0 (env steps; 0 = only after the last iteration)")
        need(is_int(self.eval_agents) and self.eval_agents >= 1, "eval_agents", "an int >= 1")
        need(is_int(self.eval_horizon) and self.eval_horizon >= 1, "eval_horizon",
             "an int >= 1")

    def _validate_tabular_env(self, obs_space: gym.Space, act_space: gym.Space) -> None:
        env_id = self.env_id  # type: ignore[attr-defined]
        if not isinstance(obs_space, gym.spaces.Discrete):
            raise invalid("env_id", got=f"{env_id!r} (observation space {obs_space})",
                          accepted=TABULAR_ACCEPTED)
        if not isinstance(act_space, gym.spaces.Discrete):
            raise invalid("env_id", got=f"{env_id!r} (action space {act_space})",
                          accepted=TABULAR_ACCEPTED)
        tabular_model(env_id, self.env_kwargs)  # type: ignore[attr-defined]


# ---------------------------------------------------------------------------------- algorithm
class TabularAlgorithm(Algorithm):
    """What DQN and DHN share on a tabular task: the tabular model, the evaluations during
    training (exact and Monte Carlo, per seed), their history (checkpointed) and the
    ``tabular`` section of eval.json.

    eval.json: besides the deterministic test episodes of :func:`kspin.deep.run.train`,
    :meth:`final_evaluation` adds ``eval.json["tabular"]``: the final exact and Monte Carlo
    scores per seed and across seeds, the history of evaluations and the stability measure.
    """

    policy_kind: ClassVar[str] = ""
    """What :meth:`policy_tables` is (for eval.json)."""

    def __init__(self, cfg: RunConfig, run_dir: Path) -> None:
        super().__init__(cfg, run_dir)
        self.mdp = tabular_model(cfg.env_id, cfg.env_kwargs)
        self.n_states = self.mdp.n_states
        self.n_actions = self.mdp.n_actions
        self.history: dict[str, list[Any]] = {"update": [], "env_steps": [],
                                              "transitions_learned": [], "exact": [], "mc": []}
        self._mc_envs: list[gym.Env] | None = None

    def mc_envs(self) -> list[gym.Env]:
        """The ``eval_agents`` env instances of the Monte Carlo evaluations (made once)."""
        if self._mc_envs is None:
            self._mc_envs = [make_env(self.cfg.env_id, self.cfg.env_kwargs)
                             for _ in range(self.cfg.eval_agents)]
        return self._mc_envs

    network_key: ClassVar[str] = ""
    """Attribute (and ``policy.pt`` key) of the stacked network: outputs ``[S, B, A]``."""

    @staticmethod
    @abstractmethod
    def table_of(outputs: np.ndarray) -> np.ndarray:
        """The policy the network's outputs on every state (``[..., n_states, A]``) stand
        for, rows summing to 1 (DQN: greedy in Q; DHN: softmax)."""

    def policy_tables(self) -> np.ndarray:
        """``pi [S_seeds, n_states, n_actions]`` of the live networks, rows summing to 1."""
        return self.table_of(net_table(getattr(self, self.network_key), self.n_states))

    @torch.no_grad()
    def act(self, raw_obs: np.ndarray) -> np.ndarray:
        """The greedy action index of the network's outputs, ``[S, B, 1]``."""
        out = getattr(self, self.network_key)(
            torch.as_tensor(raw_obs, dtype=torch.float32, device=self.device))
        return out.argmax(-1, keepdim=True).cpu().numpy().astype(np.float64)

    def policy_state(self) -> dict[str, Any]:
        net = getattr(self, self.network_key)
        return {self.network_key: {k: v.detach().cpu().clone()
                                   for k, v in net.state_dict().items()}}

    @classmethod
    def _net(cls, cfg: RunConfig, state: dict[str, Any], seed_index: int,
             obs_dim: int) -> StackedMLP:
        return net_of_seed(state[cls.network_key], seed_index, obs_dim,
                           cfg.hidden_sizes, cfg.activation)  # type: ignore[attr-defined]

    @classmethod
    def policy_act(cls, cfg: RunConfig, state: dict[str, Any], seed_index: int,
                   obs_dim: int, act_dim: int) -> ActFn:
        net = cls._net(cfg, state, seed_index, obs_dim)

        @torch.no_grad()
        def act(raw_obs: np.ndarray) -> np.ndarray:
            out = net(torch.as_tensor(raw_obs, dtype=torch.float32))
            return out.argmax(-1, keepdim=True).numpy().astype(np.float64)

        return act

    @classmethod
    def policy_table(cls, cfg: RunConfig, state: dict[str, Any], seed_index: int,
                     obs_dim: int) -> np.ndarray:
        """``pi [obs_dim, n_actions]`` of one seed from a ``policy.pt`` state."""
        return cls.table_of(net_table(cls._net(cfg, state, seed_index, obs_dim), obs_dim))[0]

    def scores(self, index: int) -> tuple[np.ndarray, np.ndarray]:
        """(exact ``[S]``, Monte Carlo ``[S]``) of the current policies; ``index`` picks the
        Monte Carlo's random streams (the iteration, 0 for the final one)."""
        cfg = self.cfg
        pis = self.policy_tables()
        exact = np.full(len(cfg.seeds), np.nan)  # NaN for a seed whose training stopped
        mc = np.full(len(cfg.seeds), np.nan)
        for i in np.flatnonzero(~self.stopped):
            exact[i] = finite_horizon_return(self.mdp.P, self.mdp.R, self.mdp.d0, pis[i],
                                             cfg.eval_horizon)
            mc[i] = monte_carlo_score(cfg.env_id, cfg.env_kwargs, pis[i], cfg.eval_agents,
                                      cfg.eval_horizon, cfg.seeds[i], index,
                                      self.mc_envs()).mean()
        return exact, mc

    def eval_metrics(self, iteration: int, transitions_learned: int) -> dict[str, np.ndarray]:
        """``eval/exact`` and ``eval/mc`` per seed at this iteration (NaN when not due)."""
        cfg = self.cfg
        n_s = len(cfg.seeds)
        last = iteration == cfg.num_iterations
        n, it = cfg.eval_interval, cfg.iteration_steps
        due = last or (n > 0 and (iteration * it) // n > ((iteration - 1) * it) // n)
        if not due:
            return {"eval/exact": np.full(n_s, np.nan), "eval/mc": np.full(n_s, np.nan)}
        exact, mc = self.scores(iteration)
        h = self.history
        h["update"].append(iteration)
        h["env_steps"].append(iteration * cfg.iteration_steps)
        h["transitions_learned"].append(int(transitions_learned))
        h["exact"].append([float(x) for x in exact])
        h["mc"].append([float(x) for x in mc])
        return {"eval/exact": exact, "eval/mc": mc}

    def eval_state(self) -> dict[str, Any]:
        return {k: list(v) for k, v in self.history.items()}

    def load_eval_state(self, st: dict[str, Any]) -> None:
        self.history = {k: list(v) for k, v in st.items()}

    def final_tabular_eval(self) -> dict[str, Any]:
        """The ``tabular`` section of eval.json (see the class docstring)."""
        cfg = self.cfg
        pis = self.policy_tables()
        per_seed = {}
        exact_all, mc_all = [], []
        for pi, seed, stopped in zip(pis, cfg.seeds, self.stopped, strict=True):
            if stopped:  # diverged: eval.json's seed entry says so, no score here
                per_seed[str(seed)] = {"diverged": True}
                continue
            ex = finite_horizon_return(self.mdp.P, self.mdp.R, self.mdp.d0, pi,
                                       cfg.eval_horizon)
            rets = monte_carlo_score(cfg.env_id, cfg.env_kwargs, pi, cfg.eval_agents,
                                     cfg.eval_horizon, seed, 0, self.mc_envs())
            lo, hi = mean_interval(rets)
            per_seed[str(seed)] = {"exact": ex, "mc": float(rets.mean()), "mc_ci95": [lo, hi]}
            exact_all.append(ex)
            mc_all.append(float(rets.mean()))

        def across(v: list[float]) -> dict[str, Any] | None:
            if not v:  # every seed diverged
                return None
            s = summarize(np.array(v), rng=0)
            return {"mean": s.mean, "std": s.std, "ci95": [s.mean_ci.low, s.mean_ci.high],
                    "ci_method": s.mean_ci.method}

        hist = np.array(self.history["exact"], dtype=np.float64).reshape(-1, len(cfg.seeds))
        return {
            "policy": self.policy_kind,
            "horizon": cfg.eval_horizon,
            "agents": cfg.eval_agents,
            "exact_score": ("probability of reaching the goal within the horizon"
                            if "FrozenLake" in cfg.env_id
                            else "expected undiscounted reward of the horizon's steps"),
            "seeds": per_seed,
            "exact": across(exact_all),
            "mc": across(mc_all),
            "stability": (stability(hist[:, ~self.stopped])  # the seeds that finished
                          if hist.shape[0] >= 1 and not self.stopped.all() else None),
            "history": self.eval_state(),
        }

    def final_evaluation(self) -> dict[str, Any]:
        """eval.json's ``tabular`` section (see the class docstring)."""
        return {"tabular": self.final_tabular_eval()}

    def close(self) -> None:
        """Close the Monte Carlo envs, then the training envs."""
        try:
            for env in self._mc_envs or []:
                env.close()
        finally:
            super().close()
