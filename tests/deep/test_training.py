"""End-to-end properties of the trainer: PPO identity at lam=0, seed independence, determinism,
save/load, resume after SIGKILL, the CLI, the six paper tasks."""

from __future__ import annotations

import csv
import dataclasses
import json
import signal
import warnings
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch
from killed_runs import start_stopped

import kspin.deep.algos.ppo as ppo_algo_mod
import kspin.deep.ppo_update as ppo_mod
from kspin.deep import PPOConfig, load_policy, train
from kspin.deep.algorithm import TIME_COLUMNS
from kspin.deep.config import bf16_unsupported
from kspin.deep.d2_buffer import D2Buffer
from kspin.deep.run import Run

from .deep_helpers import tiny_config

ROOT = Path(__file__).resolve().parents[2]


def run_updates(cfg: PPOConfig, tmp: Path, updates: int) -> Run:
    tr = Run(cfg.validate(), tmp)
    for _ in range(updates):
        tr.step()
    return tr


def params(tr: Run) -> dict[str, torch.Tensor]:
    return {k: v.detach().clone() for k, v in tr.algo.model.state_dict().items()}


def read_metrics(run_dir: Path) -> list[dict[str, str]]:
    with open(run_dir / "metrics.csv") as f:
        return [{k: v for k, v in r.items() if k not in TIME_COLUMNS} for r in csv.DictReader(f)]


def assert_continue_alike(a: Run, b: Run, updates: int) -> None:
    """``updates`` more updates of ``a`` and ``b`` log the same rows and end with the same
    parameters."""
    for _ in range(updates):
        ra, rb = a.step(), b.step()
        assert {k: v for k, v in ra.items() if k not in TIME_COLUMNS} == {
            k: v for k, v in rb.items() if k not in TIME_COLUMNS}
    for (n, pa), pb in zip(a.algo.model.state_dict().items(), b.algo.model.state_dict().values(),
                           strict=True):
        assert torch.equal(pa, pb), n


def test_lam_zero_is_plain_ppo(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    ref = run_updates(tiny_config(lam=0.0, k=4, seeds=(0, 1)), tmp_path, 3)
    with_h = run_updates(tiny_config(lam=0.125, k=4, seeds=(0, 1)), tmp_path, 3)
    assert with_h.algo.d2.size.min() > 0
    # plain PPO: the H-term machinery removed altogether (D2 never filled, sampled or used)
    monkeypatch.setattr(D2Buffer, "add_episode", lambda self, *a, **k: 0)

    def forbidden(*args: object, **kwargs: object) -> None:
        raise AssertionError("H-term code used with lam = 0")

    monkeypatch.setattr(D2Buffer, "sample_indices", forbidden)
    monkeypatch.setattr(ppo_mod, "masked_hterm", forbidden)
    plain = run_updates(
        tiny_config(lam=0.0, k=8, d2_capacity=3, windows_per_minibatch=5, seeds=(0, 1)),
        tmp_path, 3,
    )
    p_ref, p_plain, p_h = params(ref), params(plain), params(with_h)
    for name in p_ref:
        assert torch.equal(p_ref[name], p_plain[name]), name
    assert [r.bit_generator.state for r in ref.algo.rngs] == [r.bit_generator.state for r in plain.algo.rngs]
    # ... and the H-term does change the result when lam > 0 (the test can fail)
    assert any(not torch.equal(p_ref[n], p_h[n]) for n in p_ref)


def test_seed_alone_equals_seed_in_batch_of_8(tmp_path: Path) -> None:
    common = dict(hidden_sizes=(256, 256, 256), lam=0.125, k=4, total_steps=128)
    alone = run_updates(tiny_config(seeds=(3,), **common), tmp_path, 2)
    batch = run_updates(tiny_config(seeds=tuple(range(8)), **common), tmp_path, 2)
    assert batch.algo.d2.size[3] > 0
    pa, pb = params(alone), params(batch)
    for name in pa:
        torch.testing.assert_close(pa[name][0], pb[name][3], rtol=1e-4, atol=1e-5, msg=name)
    np.testing.assert_allclose(alone.algo.d2.obs[0], batch.algo.d2.obs[3], rtol=1e-5, atol=1e-5)
    cols = [c for c in alone.rows[0] if c.endswith("/seed_3")]
    assert len(cols) >= 10
    for ra, rb in zip(alone.rows, batch.rows, strict=True):
        for c in cols:
            np.testing.assert_allclose(float(ra[c]), float(rb[c]), rtol=1e-3, atol=1e-5,
                                       err_msg=c)


def test_same_seed_same_results_and_eval(tmp_path: Path) -> None:
    a = train(tiny_config(seeds=(0, 1), out=str(tmp_path / "a")))
    b = train(tiny_config(seeds=(0, 1), out=str(tmp_path / "b")))
    ma, mb = read_metrics(a), read_metrics(b)
    assert len(ma) == 3 and ma == mb
    assert json.loads((a / "eval.json").read_text()) == json.loads((b / "eval.json").read_text())
    c = train(tiny_config(seeds=(2, 1), out=str(tmp_path / "c")))  # other seeds differ
    assert read_metrics(c) != ma


def test_run_directory_contents_and_rerun_refused(tmp_path: Path) -> None:
    out = tmp_path / "run"
    cfg = tiny_config(seeds=(0, 4), out=str(out), eval_episodes=3, checkpoint_every=2)
    train(cfg)
    for name in ("config.json", "metrics.csv", "checkpoint.pt", "policy.pt", "eval.json"):
        assert (out / name).exists(), name
    saved = PPOConfig.from_dict(json.loads((out / "config.json").read_text()))
    assert saved == cfg.validate().resolved(str(out))
    ev = json.loads((out / "eval.json").read_text())
    assert set(ev["seeds"]) == {"0", "4"}
    assert all(len(ev["seeds"][s]["returns"]) == 3 for s in ("0", "4"))
    rows = read_metrics(out)
    assert [int(r["update"]) for r in rows] == [1, 2, 3]
    assert [int(r["global_step"]) for r in rows] == [64, 128, 192]
    for col in ("charts/episodic_return/seed_4", "losses/policy_loss", "losses/value_loss",
                "losses/entropy", "losses/hterm", "charts/hvalue", "losses/approx_kl",
                "losses/clipfrac", "charts/episodic_length/seed_0"):
        assert col in rows[0]
    assert float(rows[-1]["charts/hvalue/seed_0"]) < 0  # Hopper rewards are positive
    with pytest.raises(ValueError, match="out: .* already holds a run"):
        train(cfg)
    # resuming a finished run is a no-op
    before = (out / "eval.json").read_text()
    train(resume=out)
    assert (out / "eval.json").read_text() == before and len(read_metrics(out)) == 3


def test_load_policy_round_trip(tmp_path: Path) -> None:
    out = train(tiny_config(seeds=(0, 5), out=str(tmp_path / "run"), eval_episodes=2))
    ev = json.loads((out / "eval.json").read_text())["seeds"]["5"]
    policy = load_policy(out, 5)
    env = gym.make("Hopper-v5")
    for j in range(2):  # replay the test episodes of seed 5: same returns
        obs, _ = env.reset(seed=ev["reset_seeds"][j])
        total, done = 0.0, False
        while not done:
            obs, r, term, trunc, _ = env.step(policy(obs))
            total += float(r)
            done = term or trunc
        assert total == pytest.approx(ev["returns"][j], rel=1e-6)
    batch_obs = np.random.default_rng(0).normal(size=(4, 11))
    acts = policy(batch_obs)
    assert acts.shape == (4, 3)
    np.testing.assert_allclose(acts[1], policy(batch_obs[1]), rtol=1e-6, atol=1e-7)
    with pytest.raises(ValueError, match="seed: got 9"):
        load_policy(out, 9)


# one real SIGKILL and resume of PPO in the default suite; the bf16 twin in the slow tier
@pytest.mark.parametrize("precision", ["fp32", pytest.param("bf16", marks=pytest.mark.slow)])
def test_resume_after_sigkill_equals_uninterrupted(precision: str, tmp_path: Path) -> None:
    # checkpoints every 3 updates: the rows logged after the last one are dropped on resume
    # and computed again
    if precision == "bf16" and bf16_unsupported("cpu"):
        pytest.skip(bf16_unsupported("cpu"))
    cfg = dict(seeds=(0, 3), total_steps=1920, eval_episodes=2, checkpoint_every=3,
               precision=precision)
    full, killed = tmp_path / "full", tmp_path / "killed"
    train(tiny_config(out=str(full), **cfg))
    proc = start_stopped(tiny_config(out=str(killed), **cfg), 8)  # its last checkpoint: 6
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert not (killed / "eval.json").exists()
    assert len(read_metrics(killed)) == 8
    train(resume=killed)
    assert read_metrics(killed) == read_metrics(full)
    assert len(read_metrics(full)) == 30
    assert (json.loads((killed / "eval.json").read_text())
            == json.loads((full / "eval.json").read_text()))


def test_cli_run_hopper_two_seeds(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """``kspin-train`` (its main, in this process; the console script itself runs in
    tests/deep/test_entrypoints.py)."""
    from kspin.deep.cli import main

    out = tmp_path / "cli"
    assert main(["--env", "Hopper-v5", "--algo", "ppo", "--lam", "0.125", "--k", "16",
                 "--seeds", "0", "1", "--total-steps", "2048", "--n-steps", "1024",
                 "--update-epochs", "2", "--eval-episodes", "2", "--out", str(out),
                 "--tensorboard", "--checkpoint-every", "1"]) == 0
    res = capsys.readouterr()
    assert "run directory" in res.out and "eval (2 episodes per seed)" in res.out
    assert "step/s" in res.err  # the progress bar
    rows = read_metrics(out)
    assert len(rows) == 2 and rows[-1]["env_steps_total"] == "4096"
    assert float(rows[-1]["charts/d2_size/seed_1"]) > 0
    assert any((out / "tb").iterdir())
    ev = json.loads((out / "eval.json").read_text())
    assert len(ev["seeds"]["1"]["returns"]) == 2


@pytest.mark.parametrize(
    "env_id", ["Swimmer-v5", "Hopper-v5", "Walker2d-v5", "HalfCheetah-v5", "Ant-v5", "Humanoid-v5"]
)
def test_paper_tasks_run(env_id: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)  # MuJoCo writes MUJOCO_LOG.TXT (a deprecation note) to the cwd
    cfg = tiny_config(env_id=env_id, total_steps=128, max_episode_steps=100, k=16,
                      out=str(tmp_path / "r"))
    out = train(cfg)
    rows = read_metrics(out)
    assert len(rows) == 2
    assert not np.isnan(float(rows[-1]["losses/value_loss"]))
    ev = json.loads((out / "eval.json").read_text())
    assert 1 <= ev["seeds"]["0"]["lengths"][0] <= 100


def test_num_envs_per_seed(tmp_path: Path) -> None:
    tr = run_updates(tiny_config(seeds=(0, 1), num_envs=2, total_steps=256), tmp_path, 1)
    assert tr.global_step == 128 and tr.algo.envs.ep_len.shape == (2, 2)


@pytest.mark.parametrize("env_id", ["Hopper-v5", "Pendulum-v1"])
def test_state_dict_round_trip_continues_exactly(env_id: str, tmp_path: Path) -> None:
    cfg = tiny_config(env_id=env_id, seeds=(0, 2), total_steps=320, k=4)
    a = run_updates(cfg, tmp_path, 2)
    state = a.state_dict()
    b = Run(cfg, tmp_path)  # fresh envs, networks, generators ...
    b.load_state_dict(state)  # ... replaced by the checkpointed ones
    assert_continue_alike(a, b, 2)


def test_checkpoints_with_unpacked_d2_windows_continue_exactly(tmp_path: Path) -> None:
    """A PPO+H checkpoint written before D2 packed its windows (``obs`` and ``act`` as
    ``[S, capacity, K, .]`` arrays) resumes into a run that continues it exactly."""
    cfg = tiny_config(env_id="Hopper-v5", seeds=(0, 2), total_steps=320, k=4)
    a = run_updates(cfg, tmp_path / "a", 2)
    state = a.state_dict()
    d2 = state["algo"]["d2"]
    del d2["window_steps"], d2["window_chain_start"]
    d2["obs"], d2["act"] = a.algo.d2.obs.copy(), a.algo.d2.act.copy()
    b = Run(cfg, tmp_path / "b")
    b.load_state_dict(state)
    assert_continue_alike(a, b, 2)


def test_lam_zero_checkpoints_keep_d2_rewards_only_and_take_full_ones(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """With lam = 0 D2 and the episode tracker keep rewards only (Fig. 6's H value), so a
    checkpoint holds no window observations; a checkpoint with them (written while every
    run kept full windows) resumes into a run that continues it exactly."""
    cfg = tiny_config(env_id="Hopper-v5", seeds=(0, 2), total_steps=320, k=4, lam=0.0)
    lean = run_updates(cfg, tmp_path / "lean", 1)
    assert set(lean.state_dict()["algo"]["d2"]) == {"rew", "ptr", "size", "episodes"}
    assert lean.algo.d2.size.min() > 0 and lean.algo.episodes.obs is None

    class FullD2(D2Buffer):
        def __init__(self, *args: object, rewards_only: bool = False, **kw: object) -> None:
            super().__init__(*args, **kw)  # type: ignore[arg-type]

    class FullTracker(ppo_algo_mod.EpisodeTracker):
        def __init__(self, *args: object, rewards_only: bool = False, **kw: object) -> None:
            super().__init__(*args, **kw)  # type: ignore[arg-type]

    with monkeypatch.context() as m:
        m.setattr(ppo_algo_mod, "D2Buffer", FullD2)
        m.setattr(ppo_algo_mod, "EpisodeTracker", FullTracker)
        a = run_updates(cfg, tmp_path / "full", 2)
    state = a.state_dict()
    assert state["algo"]["d2"]["window_steps"].size > 0
    b = Run(cfg, tmp_path / "b")
    b.load_state_dict(state)
    assert b.algo.d2.obs is None
    assert_continue_alike(a, b, 2)


def test_update_threads_do_not_change_the_result(tmp_path: Path) -> None:
    """torch_threads sets the update's intra-op threads; on this machine 2 threads compute
    the same parameters as 1, within 1e-6."""
    common = dict(seeds=(0, 1, 2), hidden_sizes=(256, 256), total_steps=192)
    try:
        one = run_updates(tiny_config(torch_threads=1, **common), tmp_path, 3)
        two = run_updates(tiny_config(torch_threads=2, **common), tmp_path, 3)
        assert torch.get_num_threads() == 2  # the update ran with 2 threads
    finally:
        torch.set_num_threads(1)
    for (n, p1), p2 in zip(params(one).items(), params(two).values(), strict=True):
        torch.testing.assert_close(p1, p2, rtol=1e-6, atol=1e-7, msg=n)


def test_torch_threads_zero_is_recorded_and_resume_accepts_it(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import kspin.deep.config as config_mod

    out = tmp_path / "run"
    cfg = tiny_config(torch_threads=0, total_steps=64, eval_episodes=0, out=str(out))
    try:
        train(cfg)
        saved = json.loads((out / "config.json").read_text())
        assert saved["torch_threads"] == config_mod.available_cpus()  # the number, not 0
        assert torch.get_num_threads() == 1  # evaluation and after: one thread
        # resumed where the CPU count differs: 0 matches the recorded count, which is kept
        monkeypatch.setattr(config_mod, "available_cpus", lambda: saved["torch_threads"] + 7)
        assert train(cfg, resume=out) == out
        assert json.loads((out / "config.json").read_text()) == saved
        with pytest.raises(ValueError, match="resume: config differs"):
            train(tiny_config(torch_threads=saved["torch_threads"] + 1, total_steps=64,
                              eval_episodes=0, out=str(out)),
                  resume=out)
    finally:
        torch.set_num_threads(1)


@pytest.mark.parametrize("rows", [65536, 12])
def test_rollout_values_equal_the_critic_on_the_rollout_observations(
    rows: int, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The critic values of a rollout are batched passes after it (one, or chunks of 3 steps
    with rows=12): they must be V(o_t) of the observations the actor saw, step by step."""
    monkeypatch.setattr(ppo_algo_mod, "VALUE_PASS_ROWS", rows)
    tr = Run(tiny_config(seeds=(0, 1), num_envs=2).validate(), tmp_path)
    batch, _, _ = tr.algo.rollout()
    with torch.no_grad():
        per_step = torch.stack([tr.algo.model.value(batch.obs[:, i : i + 1])[:, 0]
                                for i in range(batch.obs.shape[1])], dim=1)
    torch.testing.assert_close(batch.values, per_step, rtol=1e-5, atol=1e-6)
    assert batch.values.shape == (2, 128) and batch.values.std() > 0


def test_scaled_h_rewards_are_the_rewards_the_learner_sees(tmp_path: Path) -> None:
    """h_reward_norm='scaled': D2's raw window rewards divided by the reward normaliser's
    current scale and clipped like the learner's rewards (and the H value from the same)."""
    tr = run_updates(tiny_config(seeds=(0, 1), h_reward_norm="scaled", clip_reward=0.15),
                     tmp_path, 2)
    algo = tr.algo
    state = [r.bit_generator.state for r in algo.rngs]
    hb = algo.h_batch(3)
    for r, st in zip(algo.rngs, state, strict=True):  # the same draws, by hand
        r.bit_generator.state = st
    idx = algo.d2.sample_indices(algo.rngs, 3 * tr.cfg.resolved_windows_per_minibatch)
    _, _, raw = algo.d2.gather(idx)
    scale = algo.rew_norm.scale()
    assert scale.min() > 0 and not np.allclose(scale, 1.0)
    want = np.clip(raw / scale[:, None, None], -0.15, 0.15)
    np.testing.assert_allclose(hb.rewards.numpy().reshape(want.shape), want, rtol=1e-6)
    assert (np.abs(want) == 0.15).any() and (np.abs(want) < 0.15).any()  # the clip is exercised
    disc = tr.cfg.gamma ** np.arange(tr.cfg.k)
    s0 = np.clip(algo.d2.rew[0, : algo.d2.size[0]] / scale[0], -0.15, 0.15)
    assert algo.d2.h_values(tr.cfg.gamma, False, scale, 0.15)[0] == pytest.approx(
        -(s0 @ disc).mean())


def test_final_evaluation_labels_the_gait_of_every_seed(tmp_path: Path) -> None:
    out = train(tiny_config(seeds=(0, 4), gait_episodes=2, eval_episodes=2,
                            out=str(tmp_path / "h")))
    ev = json.loads((out / "eval.json").read_text())
    for seed in ("0", "4"):
        gait = ev["seeds"][seed]["gait"]
        assert len(gait["episodes"]) == 2 and gait["label"] in (
            "hopping", "diving", "balancing", "other")
        assert gait["reset_seeds"] == ev["seeds"][seed]["reset_seeds"][:2]
    off = train(tiny_config(gait_episodes=0, out=str(tmp_path / "off")))
    assert "gait" not in json.loads((off / "eval.json").read_text())["seeds"]["0"]
    pend = train(tiny_config(env_id="Pendulum-v1", out=str(tmp_path / "p")))  # no gait rules
    assert "gait" not in json.loads((pend / "eval.json").read_text())["seeds"]["0"]


def test_a_run_stopped_while_labelling_has_no_eval_json_and_labels_on_resume(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """eval.json is written once, gait labels included: a stop during the labelling (here
    an interrupt from it) leaves no eval.json, so the run is not taken as finished, and its
    resume evaluates and labels again, to the eval.json of a run never stopped."""
    import kspin.deep.run as run_mod

    cfg = tiny_config(seeds=(0,), gait_episodes=1, eval_episodes=1)
    whole = train(dataclasses.replace(cfg, out=str(tmp_path / "whole")))
    real = run_mod.label_eval

    def stopped(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(run_mod, "label_eval", stopped)
    out = tmp_path / "cut"
    with pytest.raises(KeyboardInterrupt):
        train(dataclasses.replace(cfg, out=str(out)))
    assert (out / "policy.pt").exists() and not (out / "eval.json").exists()
    monkeypatch.setattr(run_mod, "label_eval", real)
    train(resume=out)
    got, want = (json.loads((d / "eval.json").read_text()) for d in (out, whole))
    assert "gait" in got["seeds"]["0"] and got == want


def test_a_tuple_inside_env_kwargs_resumes(tmp_path: Path) -> None:
    """``env_kwargs`` with a tuple value (Hopper's healthy_z_range, as the command line's
    literal_eval gives it): the checkpoint's config and config.json agree, so it resumes."""
    cfg = tiny_config(env_kwargs={"healthy_z_range": (0.5, 2.0)}, checkpoint_every=1,
                      out=str(tmp_path / "r"))
    n = {"i": 0}

    def stop_after_one(progress) -> bool:
        n["i"] += 1
        return n["i"] < 1

    train(cfg, callback=stop_after_one)
    assert json.loads((tmp_path / "r" / "config.json").read_text())["env_kwargs"] == {
        "healthy_z_range": [0.5, 2.0]}
    train(resume=tmp_path / "r")
    assert (tmp_path / "r" / "eval.json").is_file()


def test_a_finished_run_without_its_checkpoint_is_not_trained_again(tmp_path: Path) -> None:
    """An archived copy (or a run whose checkpoint.pt was deleted) holds policy.pt and
    eval.json but no checkpoint: resume refuses it rather than retrain from step 0 over its
    results."""
    out = train(tiny_config(out=str(tmp_path / "r")))
    (out / "checkpoint.pt").unlink()
    before = (out / "metrics.csv").read_text()
    with pytest.raises(ValueError, match=r"^resume: .* holds a finished run's eval.json but "
                       r"no checkpoint.pt"):
        train(resume=out)
    with pytest.raises(ValueError, match=r"^config: got dict, accepted: None or the run's own"):
        train({"lam": 0.0}, resume=out)  # type: ignore[arg-type]
    assert (out / "metrics.csv").read_text() == before


def test_ppo_loss_with_lam_needs_the_d2_windows() -> None:
    from kspin.deep.networks import StackedActorCritic

    model = StackedActorCritic(2, 3, 1, (4,), "tanh", [0, 1])
    mb = ppo_mod.RolloutBatch(torch.zeros(2, 5, 3), torch.zeros(2, 5, 1),
                              *(torch.zeros(2, 5) for _ in range(4)))
    loss, stats = ppo_mod.ppo_loss(model, mb, 0.2, True, 0.0, 0.5, True)
    assert loss.shape == (2,) and stats.shape == (len(ppo_mod.STAT_NAMES), 2)
    with pytest.raises(ValueError, match="h_obs, h_actions, h_rewards, h_mask: got None"):
        ppo_mod.ppo_loss(model, mb, 0.2, True, 0.0, 0.5, True, lam=0.125)


def test_system_json_records_each_segment_and_a_changed_stack_warns(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import kspin.deep.system as system_mod

    out = tmp_path / "run"
    out.mkdir()
    (out / "system.json").write_text('[{"left by": "a failed start"}]')
    train(tiny_config(out=str(out), total_steps=128, checkpoint_every=1))
    (first,) = system_mod.read_system(out)  # a new run starts the file afresh
    assert first["global_step"] == 0
    assert {k: first[k] for k in system_mod.FINGERPRINT_KEYS} == system_mod.fingerprint()
    assert first["python"] and first["gymnasium"] and first["time_utc"].endswith("Z")
    assert first["kspin"]["version"] and set(first["kspin"]) == {"version", "commit", "modified"}
    # killed at the end: the final checkpoint written, the evaluation not yet
    state = torch.load(out / "checkpoint.pt", weights_only=False)
    assert state["finished"]
    for name in ("eval.json", "policy.pt"):
        (out / name).unlink()
    with pytest.warns(RuntimeWarning, match=r"resume: .* another CPU or library versions .*"
                      r"mujoco: 0\.0\.0 -> "):
        entries = system_mod.read_system(out)
        entries[-1]["mujoco"] = "0.0.0"  # as if the last segment ran under another MuJoCo
        (out / "system.json").write_text(json.dumps(entries))
        train(resume=out)
    second = system_mod.read_system(out)[-1]
    assert second["global_step"] == 128 and second["mujoco"] == system_mod.fingerprint()["mujoco"]
    assert (out / "eval.json").is_file()
    with warnings.catch_warnings():  # the same stack again: no warning
        warnings.simplefilter("error")
        train(resume=out)
    assert len(system_mod.read_system(out)) == 3


def test_a_callback_stops_training_and_resume_continues_exactly(tmp_path: Path) -> None:
    """``train(callback=...)`` sees every iteration; returning False after iteration 2 (its
    checkpoint written) leaves an interrupted run that resumes to the uninterrupted result."""
    from kspin.deep.run import Progress

    seen: list[Progress] = []
    cfg = dict(seeds=(0, 1), total_steps=256, checkpoint_every=2)
    full = train(tiny_config(out=str(tmp_path / "full"), **cfg), callback=seen.append)
    assert [(p.update, p.checkpointed) for p in seen] == [(1, False), (2, True), (3, False),
                                                          (4, True)]
    assert seen[1].global_step == 128 and seen[1].row["update"] == "2"
    assert seen[0].num_iterations == 4 and seen[0].run_dir == full

    part = train(tiny_config(out=str(tmp_path / "part"), **cfg),
                 callback=lambda p: p.update < 2)
    assert not (part / "eval.json").exists() and not (part / "policy.pt").exists()
    assert [r["update"] for r in read_metrics(part)] == ["1", "2"]
    train(resume=part)
    strip = ("time/elapsed_s", "charts/SPS")
    assert ([{k: v for k, v in r.items() if k not in strip} for r in read_metrics(part)]
            == [{k: v for k, v in r.items() if k not in strip} for r in read_metrics(full)])
    assert (json.loads((part / "eval.json").read_text())
            == json.loads((full / "eval.json").read_text()))
    with pytest.raises(ValueError, match="callback: got int, accepted: a function"):
        train(tiny_config(out=str(tmp_path / "x")), callback=3)
    with pytest.raises(ValueError, match="callback: got a callback with seed_groups = 2"):
        train(tiny_config(out=str(tmp_path / "y"), seeds=(0, 1), seed_groups=2),
              callback=seen.append)


def test_a_policy_file_of_another_run_or_shape_is_refused_naming_it(tmp_path: Path) -> None:
    """load_policy reads policy.pt as data and checks it is this run's: one copied from a
    run of another setup is refused naming the keys; a dict without the run's networks is
    refused naming the file, not with a KeyError from inside the algorithm."""
    import shutil

    a = train(tiny_config(out=str(tmp_path / "a")))
    b = train(tiny_config(hidden_sizes=(8,), out=str(tmp_path / "b")))
    load_policy(a, 0)
    shutil.copy(b / "policy.pt", a / "policy.pt")
    with pytest.raises(ValueError, match=r"^policy: got '.*policy.pt', accepted: the policy.pt "
                       r"of the run whose config.json is beside it .*hidden_sizes"):
        load_policy(a, 0)
    torch.save({"nothing": torch.zeros(1)}, a / "policy.pt")
    with pytest.raises(ValueError, match=r"^policy: got '.*policy.pt', accepted: the policy.pt "
                       r"a finished ppo run of this config writes"):
        load_policy(a, 0)
