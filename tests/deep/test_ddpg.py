"""DDPG, DDPG+PER and DDPG+H (Algorithm 2): known answers, lam = 0 is DDPG exactly, seed
independence, resume after SIGKILL (the replay buffer on disk), memory refusal, policy files."""

from __future__ import annotations

import json
import math
import signal
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch
from killed_runs import start_stopped

import kspin.deep.algos.ddpg as ddpg_mod
import kspin.deep.off_policy as off_policy_mod
from kspin.deep import DDPGConfig, load_policy, train
from kspin.deep.d2_buffer import D2Buffer
from kspin.deep.networks import StackedQCritic, gaussian_log_prob, soft_update
from kspin.deep.replay import ReplayBuffer
from kspin.deep.run import Run

from .test_training import read_metrics

ROOT = Path(__file__).resolve().parents[2]


def tiny_ddpg(**overrides: object) -> DDPGConfig:
    """A few-second DDPG run on Pendulum-v1 (200-step episodes): 16-unit networks."""
    base: dict = dict(env_id="Pendulum-v1", seeds=(0,), total_steps=600, steps_per_iteration=100,
                      learning_starts=100, batch_size=16, hidden_sizes=(16, 16), k=4,
                      eval_episodes=1, checkpoint_every=0, quiet=True)
    base.update(overrides)
    return DDPGConfig(**base)


def make_run(cfg: DDPGConfig, tmp: Path, iterations: int) -> Run:
    run = Run(cfg.validate().resolved(str(tmp)), tmp)
    for _ in range(iterations):
        run.step()
    return run


def params(run: Run) -> dict[str, torch.Tensor]:
    algo = run.algo
    out = {}
    for name in ("actor", "critic", "actor_target", "critic_target"):
        for k, v in getattr(algo, name).state_dict().items():
            out[f"{name}.{k}"] = v.detach().clone()
    return out


# ------------------------------------------------------------------------------ known answers
def test_soft_update_is_polyak_averaging() -> None:
    src = StackedQCritic(2, 3, 1, (4,), "relu", [1, 2])
    tgt = StackedQCritic(2, 3, 1, (4,), "relu", [3, 4])
    before = [p.detach().clone() for p in tgt.parameters()]
    soft_update(tgt, src, 0.25)
    for b, s, t in zip(before, src.parameters(), tgt.parameters(), strict=True):
        torch.testing.assert_close(t, 0.75 * b + 0.25 * s, rtol=1e-6, atol=1e-7)
    soft_update(tgt, src, 1.0)
    for s, t in zip(src.parameters(), tgt.parameters(), strict=True):
        assert torch.equal(t, s)


def test_deterministic_h_log_density_by_hand() -> None:
    """eq. (16): log N(a; eta(s), delta^2) at a stored action, summed over the action axis."""
    eta = torch.tensor([[[0.5, -0.25]]])
    a = torch.tensor([[[0.7, -0.05]]])
    delta = np.array([0.1, 0.2])
    got = gaussian_log_prob(eta, torch.log(torch.tensor(delta, dtype=torch.float32)), a)
    z = (np.array([0.7, -0.05]) - np.array([0.5, -0.25])) / delta  # (2.0, 1.0)
    want = float(np.sum(-0.5 * z**2 - np.log(delta) - 0.5 * math.log(2 * math.pi)))
    assert got.shape == (1, 1)
    assert float(got) == pytest.approx(want, rel=1e-6)
    assert want == pytest.approx(-2.5 - math.log(0.02) - math.log(2 * math.pi))


def test_h_log_density_uses_the_exploration_std_in_the_action_space(tmp_path: Path) -> None:
    run = make_run(tiny_ddpg(exploration_noise=0.3), tmp_path, 0)
    # Pendulum's torque bounds are [-2, 2]: delta * half-range = 0.3 * 2
    np.testing.assert_allclose(run.algo.noise_std, [0.6])
    torch.testing.assert_close(run.algo.h_logstd, torch.log(torch.tensor([0.6])))


def test_actor_maps_into_the_action_bounds_and_q_targets_use_terminations(tmp_path: Path) -> None:
    run = make_run(tiny_ddpg(), tmp_path, 2)
    obs = np.random.default_rng(0).normal(size=(1, 50, 3)) * 100
    act = run.algo.act(obs)
    assert act.shape == (1, 50, 1) and np.all(np.abs(act) <= 2.0)
    r = run.algo.replay
    assert r.size == 200 and r.arrays["term"][0, :200].sum() == 0  # Pendulum never terminates
    # next_obs of step t is obs of step t+1, except across an episode end (time limit 200)
    np.testing.assert_array_equal(r.arrays["next_obs"][0, :198], r.arrays["obs"][0, 1:199])


# ------------------------------------------------------------------------------ identities
def test_lam_zero_is_plain_ddpg(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    # 5 iterations: D2's first episode (steps 200-399, after the warm-up) ends in the 4th
    ref = make_run(tiny_ddpg(lam=0.0, seeds=(0, 1)), tmp_path / "a", 5)
    with_h = make_run(tiny_ddpg(lam=0.125, seeds=(0, 1)), tmp_path / "b", 5)
    assert with_h.algo.d2.size.min() > 0
    monkeypatch.setattr(D2Buffer, "add_episode", lambda self, *a, **k: 0)

    def forbidden(*args: object, **kwargs: object) -> None:
        raise AssertionError("H-term code used with lam = 0")

    monkeypatch.setattr(D2Buffer, "h_batch", forbidden)
    monkeypatch.setattr(ddpg_mod, "masked_hterm", forbidden)
    plain = make_run(tiny_ddpg(lam=0.0, k=8, d2_capacity=3, windows_per_minibatch=5,
                               seeds=(0, 1)), tmp_path / "c", 5)
    p_ref, p_plain, p_h = params(ref), params(plain), params(with_h)
    for name in p_ref:
        assert torch.equal(p_ref[name], p_plain[name]), name
    states = [[r.bit_generator.state for r in x.algo.rngs] for x in (ref, plain)]
    assert states[0] == states[1]
    assert any(not torch.equal(p_ref[n], p_h[n]) for n in p_ref if n.startswith("actor."))
    # the critic does not see the H-term before the actor has changed
    assert float(with_h.rows[-1]["losses/hterm"]) != 0.0


def test_seed_alone_equals_seed_in_a_batch(tmp_path: Path) -> None:
    common = dict(lam=0.125, prioritized_replay=True, total_steps=400)
    alone = make_run(tiny_ddpg(seeds=(3,), **common), tmp_path / "a", 4)
    batch = make_run(tiny_ddpg(seeds=(0, 3, 5, 6), **common), tmp_path / "b", 4)
    pa, pb = params(alone), params(batch)
    for name in pa:
        if "action_" in name:  # the action bounds, shared
            continue
        torch.testing.assert_close(pa[name][0], pb[name][1], rtol=1e-4, atol=1e-5, msg=name)
    np.testing.assert_allclose(alone.algo.per.tree.leaves(400)[0],
                               batch.algo.per.tree.leaves(400)[1], rtol=1e-4, atol=1e-6)
    for ra, rb in zip(alone.rows, batch.rows, strict=True):
        for c in ("charts/episodic_return/seed_3", "losses/qf_loss/seed_3",
                  "losses/hterm/seed_3"):
            np.testing.assert_allclose(float(ra[c]), float(rb[c]), rtol=1e-3, atol=1e-5,
                                       err_msg=c)


def test_prioritized_replay_changes_the_critic_and_anneals_beta(tmp_path: Path) -> None:
    uni = make_run(tiny_ddpg(), tmp_path / "u", 3)
    per = make_run(tiny_ddpg(prioritized_replay=True), tmp_path / "p", 3)
    assert uni.algo.per is None
    leaves = per.algo.per.tree.leaves(per.algo.replay.size)
    assert leaves.min() > 0 and leaves.std() > 0  # priorities follow the TD errors
    betas = [float(r["charts/per_beta"]) for r in per.rows]
    assert betas == sorted(betas) and 0.4 < betas[0] < betas[-1] < 1.0
    assert math.isnan(float(uni.rows[0]["charts/per_beta"]))
    pu, pp = params(uni), params(per)
    assert any(not torch.equal(pu[n], pp[n]) for n in pu)
    # beta reaches 1 at the run's last step, also where total_steps is not a whole number
    # of iterations (650 steps: 6 iterations of 100)
    end = make_run(tiny_ddpg(prioritized_replay=True, total_steps=650), tmp_path / "e", 6)
    assert float(end.rows[-1]["charts/per_beta"]) == 1.0


# ------------------------------------------------------------------------------ replay on disk
def test_replay_checkpoint_restores_overwritten_slots(tmp_path: Path) -> None:
    rb = ReplayBuffer(2, 5, 3, 1, tmp_path / "replay")
    rng = np.random.default_rng(0)

    def add() -> None:
        rb.add(rng.normal(size=(2, 3)), rng.normal(size=(2, 1)), rng.normal(size=2),
               rng.normal(size=(2, 3)), np.zeros(2))

    for _ in range(7):  # wrapped: slots 0, 1 hold the 6th and 7th transitions
        add()
    state = rb.state_dict(upcoming_writes=3)
    assert list(state["slots"]) == [2, 3, 4]
    snapshot = {k: np.array(v) for k, v in rb.arrays.items()}
    for _ in range(3):  # a run killed later overwrote slots 2-4 on disk
        add()
    rb.flush()
    again = ReplayBuffer(2, 5, 3, 1, tmp_path / "replay")  # the resumed process
    again.load_state_dict(state)
    for k in snapshot:
        np.testing.assert_array_equal(np.asarray(again.arrays[k]), snapshot[k])
    assert (again.ptr, again.size) == (2, 5)
    # a replay file lost or damaged: the resume stops instead of training on zeros
    (tmp_path / "replay" / "act.npy").write_bytes(b"not an array")
    with pytest.raises(ValueError, match=r"^replay: got a checkpoint of 5 stored .*act\.npy"):
        ReplayBuffer(2, 5, 3, 1, tmp_path / "replay").load_state_dict(state)


def _cli(args: list[str], out: Path) -> list[str]:
    return [sys.executable, "-m", "kspin.deep.train", *args, "--out", str(out)]


@pytest.mark.parametrize("extra", [  # DDPG+PER with the H-term (default suite) covers every
    # piece of state plain DDPG checkpoints, and priorities and D2 besides
    pytest.param({}, marks=pytest.mark.slow), {"prioritized_replay": True, "lam": 0.125}])
def test_resume_after_sigkill_equals_uninterrupted(extra: dict, tmp_path: Path) -> None:
    # a 300-slot replay wraps twice in 900 steps, so slots are overwritten between checkpoints
    cfg = dict(seeds=(0, 2), total_steps=900, steps_per_iteration=50, buffer_size=300,
               checkpoint_every=3, **extra)
    full, killed = tmp_path / "full", tmp_path / "killed"
    train(tiny_ddpg(out=str(full), **cfg))
    proc = start_stopped(tiny_ddpg(out=str(killed), **cfg), 11)  # its last checkpoint: 9
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert not (killed / "eval.json").exists()
    assert len(read_metrics(killed)) == 11
    train(resume=killed)
    assert read_metrics(killed) == read_metrics(full)
    assert len(read_metrics(full)) == 18
    assert (json.loads((killed / "eval.json").read_text())
            == json.loads((full / "eval.json").read_text()))
    for name in ("obs", "act", "rew", "next_obs", "term"):  # the buffers too
        np.testing.assert_array_equal(np.load(killed / "replay" / f"{name}.npy"),
                                      np.load(full / "replay" / f"{name}.npy"))


# ------------------------------------------------------------------------------ run directory
@pytest.mark.parametrize("learning_starts", [100, 200])
def test_warm_up_episodes_do_not_enter_d2(learning_starts: int, tmp_path: Path) -> None:
    """D2 holds episodes of pi~ only: Pendulum's first 200-step episode (steps 0-199) has
    warm-up actions, so it is not stored; the next (200-399) is, also when the warm-up ends
    exactly at its first step; training returns count every episode."""
    run = make_run(tiny_ddpg(lam=0.125, seeds=(0, 1), learning_starts=learning_starts),
                   tmp_path / "a", 2)
    d2 = run.algo.d2
    assert d2.episodes.tolist() == [0, 0] and d2.size.tolist() == [0, 0]
    assert float(run.rows[-1]["charts/episodes/seed_0"]) == 1  # the episode still counted
    assert math.isnan(float(run.rows[-1]["charts/hvalue/seed_0"]))
    for _ in range(2):
        run.step()
    assert d2.episodes.tolist() == [1, 1]
    assert d2.size.tolist() == [d2.n_keep(200 - 4 + 1)] * 2
    # the stored windows are exactly the second episode's (still in the episode tracker)
    ep, n = run.algo.episodes, d2.size[0]
    ref = D2Buffer(2, d2.capacity, d2.k, ep.obs.shape[-1], ep.act.shape[-1], d2.keep_fraction)
    for s in (0, 1):
        ref.add_episode(s, ep.obs[s, 0], ep.act[s, 0], ep.rew[s, 0])
    for key in ("obs", "act", "rew"):
        np.testing.assert_array_equal(getattr(d2, key)[:, :n], getattr(ref, key)[:, :n])


def test_cli_run_writes_the_run_directory_and_policy(tmp_path: Path) -> None:
    from kspin.deep.cli import main

    out = tmp_path / "r"
    assert main(["--env", "Hopper-v5", "--algo", "ddpg", "--lam", "0.125", "--k", "16",
                 "--seeds", "0", "1", "--total-steps", "600", "--steps-per-iteration", "200",
                 "--learning-starts", "200", "--hidden-sizes", "32", "32", "--eval-episodes",
                 "2", "--out", str(out), "--quiet"]) == 0
    cfg = json.loads((out / "config.json").read_text())
    assert cfg["algo"] == "ddpg" and cfg["lam"] == 0.125 and cfg["windows_per_minibatch"] == 4
    rows = read_metrics(out)
    assert len(rows) == 3 and rows[-1]["env_steps_total"] == "1200"
    assert float(rows[-1]["charts/d2_size/seed_1"]) > 0
    assert not math.isnan(float(rows[-1]["losses/qf_loss/seed_0"]))
    assert (out / "replay" / "obs.npy").exists()
    ev = json.loads((out / "eval.json").read_text())["seeds"]["1"]
    policy = load_policy(out, 1)
    env = gym.make("Hopper-v5")
    for j in range(2):  # the test episodes replay with the loaded policy
        obs, _ = env.reset(seed=ev["reset_seeds"][j])
        total, done = 0.0, False
        while not done:
            obs, r, term, trunc, _ = env.step(policy(obs))
            total += float(r)
            done = term or trunc
        assert total == pytest.approx(ev["returns"][j], rel=1e-6)


def test_same_seed_same_results(tmp_path: Path) -> None:
    a = train(tiny_ddpg(seeds=(0, 1), prioritized_replay=True, out=str(tmp_path / "a")))
    b = train(tiny_ddpg(seeds=(0, 1), prioritized_replay=True, out=str(tmp_path / "b")))
    assert read_metrics(a) == read_metrics(b)
    assert json.loads((a / "eval.json").read_text()) == json.loads((b / "eval.json").read_text())


# ------------------------------------------------------------------------------ bad input
@pytest.mark.parametrize(("overrides", "message"), [
    ({"env_id": "CartPole-v1"}, r"env_id: 'CartPole-v1' has action space Discrete\(2\), "
                                r"accepted: .*Box"),
    ({"num_envs": 2}, r"num_envs: got 2, accepted: 1"),
    ({"tau": 0.0}, r"tau: got 0.0, accepted: a float in \(0, 1\]"),
    ({"batch_size": 0}, r"batch_size: got 0, accepted: an int >= 1"),
    ({"learning_starts": 0}, r"learning_starts: got 0, accepted: an int in \[1, 599\]"),
    ({"learning_starts": 10_000}, r"learning_starts: got 10000, accepted: an int in \[1, "
                                  r"599\]: below the 600 env steps per seed the run takes"),
    ({"learning_starts": 600, "total_steps": 650},  # 6 whole iterations of 100: no update
     r"learning_starts: got 600, accepted: an int in \[1, 599\]"),
    ({"buffer_size": 0}, r"buffer_size: got 0, accepted: an int >= 1"),
    ({"per_alpha": 1.5}, r"per_alpha: got 1.5, accepted: a float in \[0, 1\]"),
    ({"steps_per_iteration": 1000}, r"total_steps: got 600, accepted: an int >= "
                                    r"steps_per_iteration = 1000"),
    ({"lam": 0.1, "exploration_noise": 0.0}, r"exploration_noise: got 0.0, accepted: a float "
                                             r"> 0 when lam > 0"),
    ({"policy_frequency": 0}, r"policy_frequency: got 0, accepted: an int >= 1"),
    ({"h_reward_norm": "scaled"}, r"h_reward_norm: got 'scaled', accepted: 'none' or 'minmax'$"),
])
def test_bad_input_is_one_clear_error(overrides: dict, message: str, tmp_path: Path) -> None:
    out = tmp_path / "run"
    cfg = tiny_ddpg(**overrides, out=str(out))
    with pytest.raises(ValueError, match=message):
        train(cfg)
    assert not out.exists()


def test_replay_that_does_not_fit_stops_at_once() -> None:
    """20 seeds of Humanoid at 10^6 transitions: ~53 GiB of replay."""
    cfg = DDPGConfig(env_id="Humanoid-v5", seeds=tuple(range(20)), total_steps=1_000_000)
    with pytest.raises(ValueError, match=r"buffer_size: got 1000000, accepted: a size whose "
                       r"replay buffers fit in memory: 20 seeds x 1000000 transitions of "
                       r"Humanoid-v5 need 57\d{9} bytes \(5\d\.\d\d GiB\), \d+ bytes .* are "
                       r"available; reduce --buffer-size"):
        cfg.validate()


def test_memory_check_counts_the_priorities(monkeypatch: pytest.MonkeyPatch) -> None:
    cfg = tiny_ddpg(seeds=(0, 1), buffer_size=1000)  # 600 slots allocated
    plain = cfg.memory_bytes(3, 1)
    assert plain == 4 * 2 * 600 * (2 * 3 + 1 + 2)
    per = tiny_ddpg(seeds=(0, 1), buffer_size=1000, prioritized_replay=True)
    assert per.memory_bytes(3, 1) == plain + 2 * 2 * 1024 * 8
    monkeypatch.setattr(off_policy_mod, "available_memory", lambda: plain - 1)
    with pytest.raises(ValueError, match=r"buffer_size: .* need 43200 bytes"):
        cfg.validate()
