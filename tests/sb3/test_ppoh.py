"""kspin.sb3.PPOH: Stable-Baselines3's PPO with the H-term (docs/integrations.md)."""

from __future__ import annotations

import math
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch as th

sb3 = pytest.importorskip("stable_baselines3")

from stable_baselines3 import PPO  # noqa: E402
from stable_baselines3.common.callbacks import BaseCallback  # noqa: E402
from stable_baselines3.common.env_util import make_vec_env  # noqa: E402
from stable_baselines3.common.logger import configure  # noqa: E402
from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize  # noqa: E402

from kspin.deep.d2_buffer import D2Buffer  # noqa: E402
from kspin.deep.hterm import hterm_objective_naive  # noqa: E402
from kspin.sb3 import PPOH  # noqa: E402

SMALL = {"n_steps": 64, "batch_size": 32, "n_epochs": 2, "device": "cpu",
         "policy_kwargs": {"net_arch": [16, 16]}}


class Counting(gym.Env):
    """Observations (episode number, step): episodes of 5 to 40 steps (seeded), reward
    ``step + 1000 * episode``, so that a window's steps and rewards can be checked."""

    observation_space = gym.spaces.Box(-np.inf, np.inf, (2,), np.float32)
    action_space = gym.spaces.Box(-1.0, 1.0, (1,), np.float32)

    def __init__(self) -> None:
        self.episode, self.t, self.length = -1, 0, 0

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.episode += 1
        self.t, self.length = 0, int(self.np_random.integers(5, 41))
        return self._obs(), {}

    def _obs(self):
        return np.array([self.episode, self.t], dtype=np.float32)

    def step(self, action):
        reward = self.t + 1000.0 * self.episode
        self.t += 1
        return self._obs(), reward, self.t >= self.length, False, {}


def params(model) -> dict[str, th.Tensor]:
    return {k: v.detach().clone() for k, v in model.policy.state_dict().items()}


def pendulum(seed: int = 3, n_envs: int = 2):
    """Pendulum with episodes of 50 steps."""
    return make_vec_env("Pendulum-v1", n_envs=n_envs, seed=seed,
                        env_kwargs={"max_episode_steps": 50})


def test_lam_0_is_sb3_ppo_exactly() -> None:
    """Same seed, same env: PPOH(lam=0) ends with SB3 PPO's parameters, bit for bit, while
    its D2 (rewards only) fills for the h_value metric."""
    a = PPO("MlpPolicy", pendulum(), seed=3, **SMALL).learn(384)
    b = PPOH("MlpPolicy", pendulum(), seed=3, lam=0.0, k=8, **SMALL).learn(384)
    pa, pb = params(a), params(b)
    assert all(th.equal(pa[k], pb[k]) for k in pa)
    assert b.d2.rewards_only and b.d2.size[0] > 0
    c = PPOH("MlpPolicy", pendulum(), seed=3, lam=0.5, k=8, **SMALL).learn(384)
    assert not all(th.equal(pa[k], v) for k, v in params(c).items())  # the H-term acts


def test_hterm_added_is_kspins_on_the_same_windows() -> None:
    """On hand-built D2 windows the h that PPOH adds is eq. (17)'s objective of the windows'
    log-densities (computed here from the policy's Gaussian by hand, and the O(K^2)
    reference sum), and the gradient it leaves before SB3's backward is -lam * grad h."""
    lam, k = 0.25, 4
    model = PPOH("MlpPolicy", pendulum(n_envs=1), seed=0, lam=lam, k=k, h_gamma=0.8,
                 windows_per_minibatch=3, **SMALL)
    rng = np.random.default_rng(1)
    for _ in range(2):
        t_len = 9
        model.d2.add_episode(0, rng.normal(size=(t_len, 3)), rng.normal(size=(t_len, 1)),
                             rng.normal(size=t_len))
    hb = model.h_batch(2)
    obs, act, rew = hb.obs[0, 1], hb.actions[0, 1], hb.rewards[0, 1]  # minibatch 1
    with th.no_grad():
        mean = model.policy.action_net(model.policy.mlp_extractor.forward_actor(obs))
        log_std = model.policy.log_std
        logp = (-0.5 * ((act - mean) / log_std.exp()) ** 2 - log_std
                - 0.5 * math.log(2 * math.pi)).sum(-1)
    want = hterm_objective_naive(logp.view(3, k), rew, 0.8)
    got = model.hterm_of(hb, 1)
    assert th.allclose(got, want, rtol=1e-5, atol=1e-5)

    values: list[float] = []
    model.policy.optimizer.zero_grad()
    (-lam * model.hterm_of(hb, 0)).backward()
    grads = [p.grad.clone() if p.grad is not None else None for p in model.policy.parameters()]
    with model._hterm_in_each_step(hb, values):
        model.policy.optimizer.zero_grad()  # what SB3 calls before loss.backward()
    for g, p in zip(grads, model.policy.parameters(), strict=True):
        assert (g is None and p.grad is None) or th.equal(g, p.grad)
    assert "zero_grad" not in vars(model.policy.optimizer)  # the plain method again
    assert len(values) == 1


def test_windows_never_cross_an_episode_even_across_rollouts() -> None:
    """Episodes of 5-40 steps in rollouts of 16: every D2 window is consecutive steps of
    one episode, with that step's raw reward (VecNormalize scales what PPO sees, not D2)."""
    env = VecNormalize(DummyVecEnv([Counting, Counting]), norm_obs=False, norm_reward=True)
    env.seed(5)
    model = PPOH("MlpPolicy", env, seed=5, lam=0.1, k=4, n_steps=16, batch_size=16,
                 n_epochs=1, device="cpu", policy_kwargs={"net_arch": [8]})
    model.learn(16 * 2 * 30)
    d2 = model.d2
    n = d2.size[0]
    assert n == d2.capacity or d2.episodes[0] >= 20
    w = d2.obs[0, :n]  # [n, K, 2]
    assert (w[:, :, 0] == w[:, :1, 0]).all()
    np.testing.assert_array_equal(np.diff(w[:, :, 1], axis=1), 1.0)
    np.testing.assert_array_equal(d2.rew[0, :n], w[:, :, 1] + 1000.0 * w[:, :, 0])
    assert (w[:, -1, 1] % 16 < w[:, 0, 1] % 16).any()  # some windows span two rollouts


class StopAfter(BaseCallback):
    def __init__(self, n: int) -> None:
        super().__init__()
        self.n = n

    def _on_step(self) -> bool:
        return self.n_calls < self.n


def test_a_callback_stopping_mid_rollout_loses_no_whole_episode(tmp_path: Path) -> None:
    """A callback stopping a rollout part-way: the steps SB3 discards never reach D2, the
    episode they cut is dropped, training resumes with the next; logs go through SB3's
    logger (train/hterm, train/h_value), the progress bar works."""
    env = DummyVecEnv([Counting])
    env.seed(2)
    model = PPOH("MlpPolicy", env, seed=2, lam=0.1, k=4, n_steps=16, batch_size=16,
                 n_epochs=1, device="cpu", policy_kwargs={"net_arch": [8]})
    model.set_logger(configure(str(tmp_path), ["csv"]))
    model.learn(40, callback=StopAfter(40))
    model.learn(16 * 20, reset_num_timesteps=False, progress_bar=True)
    n = model.d2.size[0]
    w = model.d2.obs[0, :n]
    assert (w[:, :, 0] == w[:, :1, 0]).all()
    np.testing.assert_array_equal(np.diff(w[:, :, 1], axis=1), 1.0)
    header = (tmp_path / "progress.csv").read_text().splitlines()[0].split(",")
    assert {"train/hterm", "train/h_value"} <= set(header)


def test_save_load_continues_identically(tmp_path: Path) -> None:
    """Save after two rollouts; the saved model and its loaded copy, each on a fresh env
    seeded alike (SB3's load seeds the env with the model's seed) and the same global
    seeds, train on to equal parameters and D2."""
    a = PPOH("MlpPolicy", pendulum(), seed=4, lam=0.1, k=8, h_reward_norm="minmax",
             h_gamma=0.8, **SMALL).learn(256)
    a.save(tmp_path / "m.zip")
    b = PPOH.load(tmp_path / "m.zip", env=pendulum(9), device="cpu")
    assert (b.lam, b.hterm.k, b.hterm.h_reward_norm) == (0.1, 8, "minmax")
    np.testing.assert_array_equal(a.d2.obs, b.d2.obs)
    a.set_env(pendulum(9))
    for m in (a, b):
        m.env.seed(9)
        th.manual_seed(0)
        np.random.seed(0)  # noqa: NPY002 (SB3 draws its minibatch permutations from it)
        m.learn(256, reset_num_timesteps=False)
    pa, pb = params(a), params(b)
    assert all(th.equal(pa[k], pb[k]) for k in pa)
    np.testing.assert_array_equal(a.d2.obs, b.d2.obs)
    np.testing.assert_array_equal(a.d2.rew, b.d2.rew)


def test_load_keywords_reach_the_h_term_and_its_own_are_refused(tmp_path: Path) -> None:
    """``PPOH.load(..., batch_size=..., gamma=...)`` changes SB3's values as SB3's load does,
    and the H-term's derived B' and discount follow; an H-term argument (``lam``, ``k``, ...)
    is refused naming it rather than silently ignored."""
    a = PPOH("MlpPolicy", pendulum(), seed=4, lam=0.1, k=8, **SMALL).learn(128)
    a.save(tmp_path / "m.zip")
    b = PPOH.load(tmp_path / "m.zip", env=pendulum(9), device="cpu", batch_size=16,
                  gamma=0.9)  # saved with 32 and 0.99
    assert (b.batch_size, b.hterm.batch_size, b.hterm.resolved_windows_per_minibatch) == (
        16, 16, 2)
    assert (b.hterm.gamma, b.hterm.resolved_h_gamma) == (0.9, 0.9)
    for key, value in (("lam", 0.5), ("k", 4), ("h_reward_norm", "minmax")):
        with pytest.raises(ValueError, match=rf"^{key}: got .*accepted: no H-term argument to "
                           r"PPOH.load"):
            PPOH.load(tmp_path / "m.zip", env=pendulum(9), device="cpu", **{key: value})


@pytest.mark.parametrize(("kwargs", "message"), [
    ({"lam": -1.0}, r"lam: got -1.0, accepted: a float >= 0"),
    ({"lam": float("nan")}, r"lam: got nan, accepted"),
    ({"k": 0}, r"k: got 0, accepted: an int >= 1"),
    ({"k": 51}, r"k: got 51, accepted: an int in \[1, 50\]"),
    ({"d2_capacity": 0}, r"d2_capacity: got 0, accepted: an int >= 1"),
    ({"keep_fraction": 1.5}, r"keep_fraction: got 1.5, accepted: a float in \(0, 1\]"),
    ({"h_gamma": 0.0}, r"h_gamma: got 0.0, accepted: None or a float in \(0, 1\]"),
    ({"h_reward_norm": "raw"}, r"h_reward_norm: got 'raw', accepted: 'none' or 'minmax' or"),
    ({"h_reward_norm": "scaled"}, r"h_reward_norm: got 'scaled', accepted: .*VecNormalize"),
    ({"windows_per_minibatch": 0}, r"windows_per_minibatch: got 0, accepted: None or an int"),
])
def test_bad_arguments_are_refused_naming_them(kwargs, message) -> None:
    with pytest.raises(ValueError, match=message):
        PPOH("MlpPolicy", pendulum(n_envs=1), **{**SMALL, **kwargs})


def test_discrete_actions_are_refused() -> None:
    with pytest.raises(ValueError, match=r"env: got observation space .* accepted: flat \(1-D\) Box"):
        PPOH("MlpPolicy", make_vec_env("CartPole-v1", n_envs=1), **SMALL)


def test_d2_is_kspins_buffer() -> None:
    model = PPOH("MlpPolicy", pendulum(n_envs=1), lam=0.1, k=8, d2_capacity=50, **SMALL)
    assert isinstance(model.d2, D2Buffer) and model.d2.capacity == 50 and model.d2.k == 8


@pytest.mark.slow
def test_subprocess_envs_give_the_dummy_envs_result() -> None:
    """SubprocVecEnv steps the same envs in worker processes: the same D2 and parameters
    as DummyVecEnv (the H-term only ever sees what VecEnv.step returns)."""
    from stable_baselines3.common.vec_env import SubprocVecEnv

    kw = {"seed": 6, "lam": 0.1, "k": 8, **SMALL}
    env_kwargs = {"max_episode_steps": 50}
    a = PPOH("MlpPolicy", make_vec_env("Pendulum-v1", n_envs=2, seed=6, env_kwargs=env_kwargs,
                                       vec_env_cls=SubprocVecEnv), **kw).learn(384)
    b = PPOH("MlpPolicy", make_vec_env("Pendulum-v1", n_envs=2, seed=6, env_kwargs=env_kwargs),
             **kw).learn(384)
    a.env.close()
    np.testing.assert_array_equal(a.d2.obs, b.d2.obs)
    pa, pb = params(a), params(b)
    assert all(th.equal(pa[k], pb[k]) for k in pa)
