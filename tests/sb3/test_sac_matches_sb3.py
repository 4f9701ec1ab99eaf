"""kspin's SAC update is Stable-Baselines3's: the same weights, batches and noise give the
same networks after many updates (the known answer behind docs/results.md's "kspin's SAC
against Stable-Baselines3's SAC": a difference of returns there is not one of the math)."""

from __future__ import annotations

from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch as th

pytest.importorskip("stable_baselines3")

from stable_baselines3 import SAC as SB3SAC  # noqa: E402
from stable_baselines3.common.logger import configure  # noqa: E402
from stable_baselines3.common.type_aliases import ReplayBufferSamples  # noqa: E402

from kspin.deep.algos.sac import SAC, SACConfig  # noqa: E402

ENV, HIDDEN, BATCH, UPDATES = "HalfCheetah-v5", (64, 64), 64, 25


def _linears(seq: th.nn.Module) -> list[th.nn.Linear]:
    return [m for m in seq if isinstance(m, th.nn.Linear)]


def _sb3_actor_layers(m: SB3SAC) -> list[tuple[th.Tensor, th.Tensor]]:
    """SB3's actor as kspin lays it out: ``(weight [in, out], bias [out])`` per layer, the
    last one the mean's and log std's outputs side by side."""
    out = [(lin.weight.T, lin.bias) for lin in _linears(m.actor.latent_pi)]
    return out + [(th.cat([m.actor.mu.weight, m.actor.log_std.weight]).T,
                   th.cat([m.actor.mu.bias, m.actor.log_std.bias]))]


def _sb3_critic_layers(critic: th.nn.Module) -> list[list[tuple[th.Tensor, th.Tensor]]]:
    return [[(lin.weight.T, lin.bias) for lin in _linears(q)] for q in critic.q_networks]


@th.no_grad()
def _max_gap(k: SAC, m: SB3SAC) -> dict[str, float]:
    gap = {"actor": max(max(float((lay.weight[0] - w).abs().max()),
                            float((lay.bias[0, 0] - b).abs().max()))
                        for lay, (w, b) in zip(k.actor.net.layers, _sb3_actor_layers(m),
                                               strict=True))}
    for name, kc, sc in (("critic", k.critic, m.critic), ("target", k.critic_target,
                                                          m.critic_target)):
        gap[name] = max(max(float((lay.weight[q] - w).abs().max()),
                            float((lay.bias[q, 0] - b).abs().max()))
                        for q, layers in enumerate(_sb3_critic_layers(sc))
                        for lay, (w, b) in zip(kc.net.layers, layers, strict=True))
    gap["log_alpha"] = abs(float(k.log_alpha[0]) - float(m.log_ent_coef))
    return gap


def test_sac_updates_equal_sb3s_on_the_same_weights_batches_and_noise(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    th.set_num_threads(1)
    cfg = SACConfig.preset("sb3", env_id=ENV, seeds=(0,), total_steps=1000,
                           hidden_sizes=HIDDEN, batch_size=BATCH, out=str(tmp_path / "k"),
                           quiet=True).validate()
    k = SAC(cfg, tmp_path / "k")
    m = SB3SAC("MlpPolicy", gym.make(ENV), seed=0, learning_rate=cfg.learning_rate,
               learning_starts=cfg.learning_starts, batch_size=BATCH, tau=cfg.tau,
               gamma=cfg.gamma, ent_coef="auto", target_entropy="auto", device="cpu",
               policy_kwargs=dict(net_arch=list(HIDDEN), activation_fn=th.nn.ReLU,
                                  optimizer_kwargs={"eps": cfg.adam_eps}))
    m.set_logger(configure(None, []))
    # SB3's initial weights into kspin's one-seed stacks; kspin's targets start as copies
    with th.no_grad():
        for lay, (w, b) in zip(k.actor.net.layers, _sb3_actor_layers(m), strict=True):
            lay.weight[0].copy_(w)
            lay.bias[0, 0].copy_(b)
        for q, layers in enumerate(_sb3_critic_layers(m.critic)):
            for lay, (w, b) in zip(k.critic.net.layers, layers, strict=True):
                lay.weight[q].copy_(w)
                lay.bias[q, 0].copy_(b)
        k.critic_target.load_state_dict(k.critic.state_dict())
    assert max(_max_gap(k, m).values()) == 0.0
    actor0 = k.actor.net.layers[0].weight.detach().clone()
    target0 = k.critic_target.net.layers[0].weight.detach().clone()

    d, a = k.envs.obs_dim, k.envs.act_dim
    data = np.random.default_rng(0)
    batch: dict[str, np.ndarray] = {}
    drawn: list[np.ndarray] = []  # kspin's standard normals, replayed in SB3's rsample
    noise = np.random.default_rng(1)

    def k_noise(n: int) -> th.Tensor:
        z = noise.standard_normal((n, a)).astype(np.float32)
        drawn.append(z)
        return th.as_tensor(z)[None]

    monkeypatch.setattr(k, "_noise", k_noise)
    monkeypatch.setattr(k, "sample_batch", lambda: (
        {key: th.as_tensor(v)[None] for key, v in batch.items()}, None, None))
    monkeypatch.setattr(m.replay_buffer, "sample", lambda batch_size, env=None: (
        ReplayBufferSamples(*(th.as_tensor(batch[key]) for key in ("obs", "act", "next_obs")),
                            th.as_tensor(batch["term"])[:, None],
                            th.as_tensor(batch["rew"])[:, None])))
    monkeypatch.setattr(th.distributions.Normal, "rsample",
                        lambda self, sample_shape=(): (
                            self.loc + th.as_tensor(drawn.pop(0)) * self.scale))
    for _ in range(UPDATES):
        batch.update(obs=data.standard_normal((BATCH, d)).astype(np.float32),
                     act=data.uniform(-1, 1, (BATCH, a)).astype(np.float32),
                     next_obs=data.standard_normal((BATCH, d)).astype(np.float32),
                     rew=data.standard_normal(BATCH).astype(np.float32),
                     term=(data.random(BATCH) < 0.1).astype(np.float32))
        k.update({s: th.zeros(1) for s in SAC.update_stats})
        assert len(drawn) == 2  # the batch's actions, then the next states'
        m.train(gradient_steps=1, batch_size=BATCH)
        assert not drawn  # SB3 drew as many, in the same order
    gap = _max_gap(k, m)
    assert gap["log_alpha"] < 1e-6, gap
    assert max(gap.values()) < 1e-5, gap
    # and the networks did move: the check is not of untouched weights
    assert float(m.log_ent_coef.detach()) < -1e-3
    for net, w0 in ((k.actor, actor0), (k.critic_target, target0)):
        assert float((net.net.layers[0].weight.detach() - w0).abs().max()) > 1e-4
