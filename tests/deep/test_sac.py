"""SAC and SAC+H: the squashed-Gaussian density and one update against a reference written
out in plain torch, lam = 0 as plain SAC exactly, the H-term reading SAC's own density of the
stored actions, seeds in a batch, determinism, resume after SIGKILL, bad input."""

from __future__ import annotations

import copy
import json
import math
import signal
from pathlib import Path

import numpy as np
import pytest
import torch
import torch.nn.functional as F
from killed_runs import start_stopped

from kspin.deep import load_policy, train
from kspin.deep.algos import SACConfig
from kspin.deep.algos import sac as sac_mod
from kspin.deep.d2_buffer import D2Buffer
from kspin.deep.divergence import finite_per_seed
from kspin.deep.hterm import hterm_objective
from kspin.deep.networks import StackedSquashedGaussianActor
from kspin.deep.run import Run

from .test_training import read_metrics


def tiny_sac(**overrides: object) -> SACConfig:
    """A few-second SAC run on Pendulum-v1 (200-step episodes): 16-unit networks."""
    base: dict = dict(env_id="Pendulum-v1", seeds=(0,), total_steps=600, steps_per_iteration=100,
                      learning_starts=100, batch_size=16, hidden_sizes=(16, 16), k=4,
                      eval_episodes=1, checkpoint_every=0, quiet=True)
    base.update(overrides)
    return SACConfig(**base)


def make_run(cfg: SACConfig, tmp: Path, iterations: int) -> Run:
    run = Run(cfg.validate().resolved(str(tmp)), tmp)
    for _ in range(iterations):
        run.step()
    return run


def params(run: Run) -> dict[str, torch.Tensor]:
    out = {f"{name}.{k}": v.detach().clone()
           for name in ("actor", "critic", "critic_target")
           for k, v in getattr(run.algo, name).state_dict().items()}
    out["log_alpha"] = run.algo.log_alpha.detach().clone()
    return out


# ------------------------------------------------------------------------------ known answers
@pytest.mark.parametrize("squash", ["clip", "tanh"])
def test_the_actor_density_is_the_squashed_gaussians_in_the_unit_box(squash: str) -> None:
    """On bounds other than [-1, 1] the density is that of the squashed value in [-1, 1]
    (SB3's): the env-space density (CleanRL's) less ``sum_i log scale_i``."""
    low, high = torch.tensor([-2.0, 0.0]), torch.tensor([2.0, 1.0])
    actor = StackedSquashedGaussianActor(3, 5, 2, (8,), "relu", low, high, (-5.0, 2.0), squash,
                                         [1, 2, 3])
    obs = torch.randn(3, 7, 5, generator=torch.Generator().manual_seed(0))
    mu, log_std = actor.mean_logstd(obs)
    assert (log_std >= -5.0).all() and (log_std <= 2.0).all()
    noise = torch.randn(3, 7, 2, generator=torch.Generator().manual_seed(1))
    act, logp = actor.sample(mu, log_std, noise)
    assert ((act > low) & (act < high)).all()
    scale, bias = (high - low) / 2, (high + low) / 2
    unit = torch.distributions.TransformedDistribution(
        torch.distributions.Normal(mu, log_std.exp()), [torch.distributions.TanhTransform()])
    env = torch.distributions.TransformedDistribution(
        torch.distributions.Normal(mu, log_std.exp()),
        [torch.distributions.TanhTransform(), torch.distributions.AffineTransform(bias, scale)])
    want = unit.log_prob((act - bias) / scale).sum(-1)
    # the 1e-6 inside the log (SB3's) is the only difference, away from the bounds
    torch.testing.assert_close(logp, want, rtol=1e-4, atol=1e-3)
    torch.testing.assert_close(logp - torch.log(scale).sum(), env.log_prob(act).sum(-1),
                               rtol=1e-4, atol=1e-3)
    torch.testing.assert_close(actor.log_prob(mu, log_std, act), logp, rtol=1e-4, atol=1e-3)
    torch.testing.assert_close(actor.deterministic(obs), (high + low) / 2
                               + (high - low) / 2 * torch.tanh(mu))


def _layers(mlp: torch.nn.Module, s: int) -> list[tuple[torch.Tensor, torch.Tensor]]:
    return [(lay.weight[s].detach().clone().requires_grad_(True),
             lay.bias[s, 0].detach().clone().requires_grad_(True)) for lay in mlp.layers]


def _mlp(x: torch.Tensor, layers) -> torch.Tensor:
    for w, b in layers[:-1]:
        x = torch.relu(x @ w + b)
    return x @ layers[-1][0] + layers[-1][1]


def test_one_update_equals_sb3s_steps_written_out(tmp_path: Path, monkeypatch) -> None:
    """One update of a 1-seed SAC against SB3's ``SAC.train`` step written out in plain torch
    (nn.functional, separate Adams) on the same weights, batch and noise: the entropy
    coefficient, critic and actor steps and the target move all agree."""
    # 100 uniform steps stored, no update yet (the first comes at step 101)
    run = make_run(tiny_sac(total_steps=400, learning_starts=101), tmp_path / "r", 1)
    assert run.algo.n_updates == 0
    algo = run.algo
    cfg = algo.cfg
    b, idx, w = algo.sample_batch()
    noises = [torch.randn(1, cfg.batch_size, 1, generator=torch.Generator().manual_seed(i))
              for i in range(2)]
    monkeypatch.setattr(algo, "sample_batch", lambda: (b, idx, w))
    queue = list(noises)
    monkeypatch.setattr(algo, "_noise", lambda n: queue.pop(0))
    actor, crit = _layers(algo.actor.net, 0), [_layers(algo.critic.net, q) for q in (0, 1)]
    targ = [_layers(algo.critic_target.net, q) for q in (0, 1)]
    log_alpha = algo.log_alpha.detach().clone().requires_grad_(True)
    scale, bias = algo.actor.action_scale, algo.actor.action_bias
    stats = {k: torch.zeros(1) for k in algo.update_stats}
    algo.update(stats)

    lr, eps = cfg.learning_rate, cfg.adam_eps
    opt_a = torch.optim.Adam([p for lay in actor for p in lay], lr=lr, eps=eps)
    opt_q = torch.optim.Adam([p for c in crit for lay in c for p in lay], lr=lr, eps=eps)
    opt_alpha = torch.optim.Adam([log_alpha], lr=lr, eps=eps)
    obs, act, rew = b["obs"][0], b["act"][0], b["rew"][0]
    nobs, term = b["next_obs"][0], b["term"][0]

    def policy(x: torch.Tensor, noise: torch.Tensor):
        out = _mlp(x, actor)
        mu, ls = out[:, :1], out[:, 1:].clamp(-20, 2)
        u = mu + ls.exp() * noise
        y = torch.tanh(u)
        logp = (torch.distributions.Normal(mu, ls.exp()).log_prob(u).sum(-1)
                - torch.log(1 - y.pow(2) + 1e-6).sum(-1))  # SB3's, in [-1, 1]
        return bias + scale * y, logp

    alpha = log_alpha.detach().exp()
    act_pi, logp_pi = policy(obs, noises[0][0])
    alpha_loss = -(log_alpha * (logp_pi.detach() + algo.target_entropy)).mean()
    opt_alpha.zero_grad()
    alpha_loss.backward()
    opt_alpha.step()
    with torch.no_grad():
        a2, logp2 = policy(nobs, noises[1][0])
        q2 = torch.minimum(*(_mlp(torch.cat([nobs, a2], -1), t)[:, 0] for t in targ))
        y = rew + cfg.gamma * (1 - term) * (q2 - alpha * logp2)
    qf = 0.5 * sum(F.mse_loss(_mlp(torch.cat([obs, act], -1), c)[:, 0], y) for c in crit)
    opt_q.zero_grad()
    qf.backward()
    opt_q.step()
    min_q = torch.minimum(*(_mlp(torch.cat([obs, act_pi], -1), c)[:, 0] for c in crit))
    actor_loss = (alpha * logp_pi - min_q).mean()
    opt_a.zero_grad()
    actor_loss.backward()
    opt_a.step()

    got_a, got_c = _layers(algo.actor.net, 0), [_layers(algo.critic.net, q) for q in (0, 1)]
    got_t = [_layers(algo.critic_target.net, q) for q in (0, 1)]
    for (gw, gb), (ww, wb) in zip(got_a, actor, strict=True):
        torch.testing.assert_close(gw, ww.detach(), rtol=1e-5, atol=1e-6)
        torch.testing.assert_close(gb, wb.detach(), rtol=1e-5, atol=1e-6)
    for q in (0, 1):
        for (gw, _), (ww, _) in zip(got_c[q], crit[q], strict=True):
            torch.testing.assert_close(gw, ww.detach(), rtol=1e-5, atol=1e-6)
        for (gw, _), (cw, _), (tw, _) in zip(got_t[q], crit[q], targ[q], strict=True):
            torch.testing.assert_close(gw, tw.detach() + cfg.tau * (cw.detach() - tw.detach()),
                                       rtol=1e-5, atol=1e-6)
    torch.testing.assert_close(algo.log_alpha.detach(), log_alpha.detach())
    assert float(stats["qf_loss"][0]) == pytest.approx(float(qf.detach()), rel=1e-5)
    assert float(stats["actor_loss"][0]) == pytest.approx(float(actor_loss.detach()), rel=1e-5,
                                                          abs=1e-6)


def test_lam_zero_is_plain_sac(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    # Pendulum's second episode (steps 200-399) is the first after the warm-up in D2
    common = dict(seeds=(0, 1), total_steps=500)
    ref = make_run(tiny_sac(lam=0.0, **common), tmp_path / "a", 5)
    with_h = make_run(tiny_sac(lam=0.125, **common), tmp_path / "b", 5)
    assert with_h.algo.d2.size.min() > 0

    def forbidden(*args: object, **kwargs: object) -> None:
        raise AssertionError("H-term code used with lam = 0")

    monkeypatch.setattr(D2Buffer, "add_episode", lambda self, *a, **k: 0)
    monkeypatch.setattr(D2Buffer, "h_batch", forbidden)
    monkeypatch.setattr(sac_mod, "masked_hterm", forbidden)
    plain = make_run(tiny_sac(lam=0.0, k=8, d2_capacity=3, windows_per_minibatch=5, **common),
                     tmp_path / "c", 5)
    p_ref, p_plain, p_h = params(ref), params(plain), params(with_h)
    for name in p_ref:
        assert torch.equal(p_ref[name], p_plain[name]), name
    assert ([r.bit_generator.state for r in ref.algo.rngs]
            == [r.bit_generator.state for r in plain.algo.rngs])
    assert any(not torch.equal(p_ref[n], p_h[n]) for n in p_ref if n.startswith("actor."))
    assert float(with_h.rows[-1]["losses/hterm/seed_0"]) != 0.0


def test_the_h_term_reads_the_actors_density_of_the_stored_actions(tmp_path: Path,
                                                                   monkeypatch) -> None:
    """SAC+H's h is eq. (17) on the squashed-Gaussian log-densities of the D2 windows'
    stored actions (the actions SAC took), under the actor before the update."""
    run = make_run(tiny_sac(lam=0.125, total_steps=500, seeds=(0, 1)), tmp_path / "r", 4)
    algo = run.algo
    assert algo.d2.size.min() > 0
    before = copy.deepcopy(algo.actor)
    seen: dict = {}
    real_batch, real_h = algo.d2.h_batch, sac_mod.masked_hterm

    def h_batch(*args, **kwargs):
        seen["hb"] = real_batch(*args, **kwargs)
        return seen["hb"]

    def masked(logp, rewards, gamma, mask):
        seen["h"] = real_h(logp, rewards, gamma, mask)
        return seen["h"]

    monkeypatch.setattr(algo.d2, "h_batch", h_batch)
    monkeypatch.setattr(sac_mod, "masked_hterm", masked)
    algo.n_updates = 0  # an actor turn
    algo.update({k: torch.zeros(2) for k in algo.update_stats})
    hb = seen["hb"]
    obs, actions = hb.obs[:, 0], hb.actions[:, 0]  # [S, W K, ...]
    mu, log_std = before.mean_logstd(obs)
    ref = torch.distributions.TransformedDistribution(  # the density in [-1, 1]
        torch.distributions.Normal(mu, log_std.exp()), [torch.distributions.TanhTransform()])
    y = (actions - before.action_bias) / before.action_scale
    assert (y.abs() < 1).all()  # SAC's own actions: inside the bounds
    logp = ref.log_prob(y).sum(-1)
    want = hterm_objective(logp.view(hb.rewards[:, 0].shape), hb.rewards[:, 0], hb.gamma)
    torch.testing.assert_close(seen["h"].detach(), want.detach() * hb.mask, rtol=1e-3,
                               atol=1e-3)


def test_seed_alone_equals_seed_in_a_batch(tmp_path: Path) -> None:
    common = dict(lam=0.125, total_steps=400)
    alone = make_run(tiny_sac(seeds=(3,), **common), tmp_path / "a", 4)
    batch = make_run(tiny_sac(seeds=(0, 3, 5), **common), tmp_path / "b", 4)
    pa, pb = params(alone), params(batch)
    for name in pa:
        if "action_" in name:
            continue
        if name.startswith("critic"):  # [2 S, ...]: Q1 of every seed, then Q2
            for q in (0, 1):
                torch.testing.assert_close(pa[name][q], pb[name][3 * q + 1], rtol=1e-4,
                                           atol=1e-5, msg=name)
        else:
            torch.testing.assert_close(pa[name][0], pb[name][1], rtol=1e-4, atol=1e-5, msg=name)
    for ra, rb in zip(alone.rows, batch.rows, strict=True):
        for c in ("charts/episodic_return/seed_3", "losses/qf_loss/seed_3",
                  "losses/alpha/seed_3"):
            np.testing.assert_allclose(float(ra[c]), float(rb[c]), rtol=1e-3, atol=1e-5,
                                       err_msg=c)


def test_same_seed_same_results_and_the_policy_replays_the_test_episodes(tmp_path: Path) -> None:
    import gymnasium as gym

    a = train(tiny_sac(seeds=(0, 1), out=str(tmp_path / "a")))
    b = train(tiny_sac(seeds=(0, 1), out=str(tmp_path / "b")))
    assert read_metrics(a) == read_metrics(b)
    ev = json.loads((a / "eval.json").read_text())
    assert ev == json.loads((b / "eval.json").read_text())
    policy, env = load_policy(a, 1), gym.make("Pendulum-v1")
    obs, _ = env.reset(seed=ev["seeds"]["1"]["reset_seeds"][0])
    total, done = 0.0, False
    while not done:
        obs, r, term, trunc, _ = env.step(policy(obs))
        total += float(r)
        done = term or trunc
    assert total == pytest.approx(ev["seeds"]["1"]["returns"][0], rel=1e-5)


RESUME = dict(seeds=(0, 2), lam=0.125, total_steps=900, steps_per_iteration=50, buffer_size=300,
              checkpoint_every=3)
"""A 300-slot replay wraps twice in 900 steps: slots are overwritten between checkpoints."""


@pytest.fixture(scope="module")
def uninterrupted(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return train(tiny_sac(out=str(tmp_path_factory.mktemp("sac") / "full"), **RESUME))


def test_resume_after_a_stop_equals_uninterrupted(uninterrupted: Path, tmp_path: Path) -> None:
    stopped = tmp_path / "stopped"  # stopped after iteration 8; its last checkpoint: 6
    train(tiny_sac(out=str(stopped), **RESUME), callback=lambda p: p.update < 8)
    assert not (stopped / "eval.json").exists() and len(read_metrics(stopped)) == 8
    train(resume=stopped)
    assert read_metrics(stopped) == read_metrics(uninterrupted)
    assert (json.loads((stopped / "eval.json").read_text())
            == json.loads((uninterrupted / "eval.json").read_text()))


@pytest.mark.slow  # a process of its own; the default tier kills DDPG+PER+H's (same base)
def test_resume_after_sigkill_equals_uninterrupted(uninterrupted: Path, tmp_path: Path) -> None:
    cfg, full, killed = RESUME, uninterrupted, tmp_path / "killed"
    proc = start_stopped(tiny_sac(out=str(killed), **cfg), 8)  # its last checkpoint: 6
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert not (killed / "eval.json").exists() and len(read_metrics(killed)) == 8
    train(resume=killed)
    assert read_metrics(killed) == read_metrics(full)
    assert (json.loads((killed / "eval.json").read_text())
            == json.loads((full / "eval.json").read_text()))


def test_a_nan_in_one_seeds_second_critic_is_that_seeds(tmp_path: Path) -> None:
    run = make_run(tiny_sac(seeds=(0, 1, 2)), tmp_path / "r", 0)
    with torch.no_grad():
        run.algo.critic.net.layers[0].weight[3 + 1, 0, 0] = float("nan")  # Q2 of seed 1
    assert finite_per_seed(run.algo.seed_tensors(), 3).tolist() == [True, False, True]


def test_a_fixed_entropy_coefficient_stays_fixed(tmp_path: Path) -> None:
    run = make_run(tiny_sac(ent_coef=0.05, total_steps=300), tmp_path / "r", 3)
    assert run.algo.alpha_opt is None
    assert run.algo.log_alpha.item() == pytest.approx(math.log(0.05))
    assert float(run.rows[-1]["losses/alpha/seed_0"]) == pytest.approx(0.05)


def test_later_actor_steps_use_the_alpha_the_previous_entropy_step_left(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """``policy_frequency = 2`` (CleanRL): the first actor step uses alpha before the update's
    entropy step (SB3's order), the second the alpha after the first step's entropy step."""
    run = make_run(tiny_sac(policy_frequency=2, total_steps=400), tmp_path / "r", 1)
    algo, seen, before_steps = run.algo, [], []
    step, alpha_step = algo._actor_step, algo._alpha_step

    def record_actor(obs, act, logp, h, alpha, stats):
        seen.append(alpha.clone())
        return step(obs, act, logp, h, alpha, stats)

    def record_alpha(logp, stats):
        before_steps.append(algo.log_alpha.detach().exp().clone())
        return alpha_step(logp, stats)

    monkeypatch.setattr(algo, "_actor_step", record_actor)
    monkeypatch.setattr(algo, "_alpha_step", record_alpha)
    while algo.n_updates % 2:  # to an actor turn
        algo.update({k: torch.zeros(1) for k in algo.update_stats})
    seen.clear(), before_steps.clear()
    algo.update({k: torch.zeros(1) for k in algo.update_stats})
    assert len(seen) == 2 and len(before_steps) == 2
    torch.testing.assert_close(seen[0], before_steps[0], rtol=0, atol=0)
    torch.testing.assert_close(seen[1], before_steps[1], rtol=0, atol=0)  # after step 1's
    assert not torch.equal(seen[0], seen[1])


def test_a_checkpoint_with_env_space_densities_resumes_only_on_unit_bounds(
        tmp_path: Path) -> None:
    """Checkpoints written before the densities were measured in [-1, 1] (no ``density``
    key) load where the bounds are [-1, 1] (the same numbers) and are refused elsewhere."""
    run = make_run(tiny_sac(total_steps=300), tmp_path / "r", 1)
    st = run.algo.learner_state()
    assert st["density"] == "unit"
    run.algo.load_learner_state(st)
    old = {k: v for k, v in st.items() if k != "density"}
    with pytest.raises(ValueError, match="^checkpoint: got a SAC checkpoint .*Pendulum-v1"):
        run.algo.load_learner_state(old)
    with torch.no_grad():  # the same run on bounds [-1, 1]
        run.algo.actor.action_scale.fill_(1.0)
        run.algo.actor.action_bias.zero_()
    run.algo.load_learner_state(old)


def test_presets(tmp_path: Path) -> None:
    sb3, clean = SACConfig(), SACConfig.preset("cleanrl")
    assert SACConfig.preset() == sb3 and SACConfig.DEFAULT_PRESET == "sb3"
    assert (sb3.learning_rate, sb3.resolved_q_learning_rate, sb3.learning_starts,
            sb3.policy_frequency, sb3.log_std_min, sb3.log_std_squash) == (
        3e-4, 3e-4, 100, 1, -20.0, "clip")
    assert (clean.resolved_q_learning_rate, clean.learning_starts, clean.policy_frequency,
            clean.log_std_min, clean.log_std_squash) == (1e-3, 5000, 2, -5.0, "tanh")
    run = make_run(tiny_sac(policy_frequency=2, log_std_min=-5.0, log_std_squash="tanh",
                            q_learning_rate=1e-3, total_steps=300), tmp_path / "c", 3)
    assert run.algo.n_updates == 201  # critic updates (steps 100-300); the actor's in pairs
    assert math.isfinite(float(run.rows[-1]["losses/actor_loss/seed_0"]))


# ------------------------------------------------------------------------------ bad input
@pytest.mark.parametrize(("overrides", "message"), [
    ({"env_id": "CartPole-v1"}, r"env_id: 'CartPole-v1' has action space Discrete\(2\)"),
    ({"tau": 0.0}, r"tau: got 0.0, accepted: a float in \(0, 1\]"),
    ({"q_learning_rate": 0.0}, r"q_learning_rate: got 0.0, accepted: None \(= learning_rate\)"),
    ({"ent_coef": -1.0}, r"ent_coef: got -1.0, accepted: None \(learnt\) or a float > 0"),
    ({"ent_coef_init": 0.0}, r"ent_coef_init: got 0.0, accepted: a float > 0"),
    ({"target_entropy": math.inf}, r"target_entropy: got inf, accepted: None"),
    ({"ent_coef": 0.1, "target_entropy": -1.0},
     r"target_entropy: got -1.0, accepted: None with a fixed ent_coef \(= 0.1\)"),
    ({"log_std_max": -30.0}, r"log_std_max: got -30.0, accepted: a finite float > log_std_min"),
    ({"log_std_squash": "sigmoid"}, r"log_std_squash: got 'sigmoid', accepted: 'clip' or "
                                    r"'tanh'"),
    ({"policy_frequency": 0}, r"policy_frequency: got 0, accepted: an int >= 1"),
    ({"target_network_frequency": 0}, r"target_network_frequency: got 0, accepted: an int"),
    ({"lam": -1.0}, r"lam: got -1.0, accepted: a float >= 0"),
    ({"k": 500}, r"k: got 500, accepted: an int in \[1, 200\]"),
    ({"buffer_size": 10**12, "total_steps": 10**11},
     r"buffer_size: got 1000000000000, accepted: .*memory"),
])
def test_bad_settings_are_refused_naming_the_field(overrides: dict, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        tiny_sac(**overrides).validate()


def test_the_cli_trains_sac(tmp_path: Path) -> None:
    from kspin.deep.cli import main

    out = tmp_path / "r"
    assert main(["--algo", "sac", "--env", "Pendulum-v1", "--seeds", "0", "--total-steps",
                 "300", "--steps-per-iteration", "100", "--learning-starts", "100",
                 "--batch-size", "16", "--hidden-sizes", "16", "16", "--eval-episodes", "1",
                 "--lam", "0.125", "--k", "4", "--out", str(out), "--quiet"]) == 0
    cfg = json.loads((out / "config.json").read_text())
    assert cfg["algo"] == "sac" and cfg["lam"] == 0.125 and cfg["q_learning_rate"] is None
    with pytest.raises(SystemExit):  # SAC's presets are sb3 and cleanrl
        main(["--algo", "sac", "--preset", "paper"])


def test_an_action_dimension_without_range_is_refused_naming_env_id() -> None:
    """low == high in one dimension: the tanh-scaled actor's density would be infinite."""
    import gymnasium as gym

    obs = gym.spaces.Box(-1.0, 1.0, (3,))
    flat = gym.spaces.Box(np.array([0.0, -1.0], dtype=np.float32),
                          np.array([0.0, 1.0], dtype=np.float32))
    with pytest.raises(ValueError, match=r"^env_id: 'Pendulum-v1' has action space .*high > low"):
        tiny_sac()._validate_env(obs, flat)
    tiny_sac()._validate_env(obs, gym.spaces.Box(-1.0, 1.0, (2,)))


def test_an_action_box_of_more_than_one_axis_is_refused_naming_env_id() -> None:
    import gymnasium as gym

    with pytest.raises(ValueError, match=r"^env_id: 'Pendulum-v1' has action space .*a 1-D "
                       r"Box of actions"):
        tiny_sac()._validate_env(gym.spaces.Box(-1.0, 1.0, (3,)),
                                 gym.spaces.Box(-1.0, 1.0, (2, 2)))
