"""Every bad input gives one clear ValueError naming the parameter, before any work."""

import dataclasses
from pathlib import Path

import pytest

from kspin.deep import PPOConfig, train
from kspin.deep.cli import build_parser, config_from_args

from .deep_helpers import register_toy_envs, tiny_config

BAD = [
    ({"env_id": "NoSuchEnv-v0"}, r"env_id: got 'NoSuchEnv-v0', accepted: a registered Gymnasium id"),
    ({"env_id": "CartPole-v1"}, r"env_id: 'CartPole-v1' has action space Discrete\(2\), accepted: .*Box"),
    ({"env_id": ""}, r"env_id: got '', accepted"),
    ({"k": 0}, r"k: got 0, accepted: an int >= 1"),
    ({"k": 1001}, r"k: got 1001, accepted: an int in \[1, 1000\]"),
    ({"k": 300, "max_episode_steps": 200}, r"k: got 300, accepted: an int in \[1, 200\]"),
    ({"k": 2.5}, r"k: got 2.5, accepted: an int >= 1"),
    ({"lam": -0.1}, r"lam: got -0.1, accepted: a float >= 0"),
    ({"lam": float("nan")}, r"lam: got nan, accepted: a float >= 0"),
    ({"seeds": ()}, r"seeds: got \(\), accepted: a non-empty tuple"),
    ({"seeds": (1, 1)}, r"seeds: got \(1, 1\), accepted: distinct ints"),
    ({"seeds": (-1,)}, r"seeds: got \(-1,\), accepted: ints in \[0, 2\*\*31\)"),
    ({"seeds": [0, 1]}, r"seeds: got \[0, 1\], accepted: a non-empty tuple"),
    ({"num_envs": 0}, r"num_envs: got 0, accepted: an int >= 1"),
    ({"n_steps": 0}, r"n_steps: got 0, accepted: an int >= 1"),
    ({"total_steps": 100}, r"total_steps: got 100, accepted: an int >= n_steps \* num_envs = 2048"),
    ({"max_episode_steps": 0}, r"max_episode_steps: got 0, accepted: None or an int >= 1"),
    ({"learning_rate": 0.0}, r"learning_rate: got 0.0, accepted: a float > 0"),
    ({"adam_eps": -1.0}, r"adam_eps: got -1.0, accepted: a float > 0"),
    ({"gamma": 1.5}, r"gamma: got 1.5, accepted: a float in \(0, 1\]"),
    ({"gamma": 0.0}, r"gamma: got 0.0, accepted: a float in \(0, 1\]"),
    ({"gae_lambda": -0.5}, r"gae_lambda: got -0.5, accepted: a float in \[0, 1\]"),
    ({"minibatch_size": 0}, r"minibatch_size: got 0, accepted: an int in \[2, n_steps \* num_envs = 2048\] \(norm_adv"),
    ({"minibatch_size": 1}, r"minibatch_size: got 1, accepted: an int in \[2, .*norm_adv divides"),
    ({"minibatch_size": 0, "norm_adv": False}, r"minibatch_size: got 0, accepted: an int in \[1, n_steps"),
    ({"minibatch_size": 4096}, r"minibatch_size: got 4096, accepted: an int in \[2,"),
    ({"minibatch_size": 30}, r"minibatch_size: got 30, accepted: a divisor of n_steps \* num_envs = 2048"),
    ({"update_epochs": 0}, r"update_epochs: got 0, accepted: an int >= 1"),
    ({"clip_coef": 0.0}, r"clip_coef: got 0.0, accepted: a float > 0"),
    ({"ent_coef": -1.0}, r"ent_coef: got -1.0, accepted: a float >= 0"),
    ({"vf_coef": -1.0}, r"vf_coef: got -1.0, accepted: a float >= 0"),
    ({"max_grad_norm": 0.0}, r"max_grad_norm: got 0.0, accepted: a float > 0"),
    ({"hidden_sizes": ()}, r"hidden_sizes: got \(\), accepted: a non-empty tuple of ints >= 1"),
    ({"hidden_sizes": (64, 0)}, r"hidden_sizes: got \(64, 0\), accepted"),
    ({"activation": "gelu"}, r"activation: got 'gelu', accepted: 'tanh' or 'relu'"),
    ({"clip_obs": 0.0}, r"clip_obs: got 0.0, accepted: a float > 0"),
    ({"clip_reward": -2.0}, r"clip_reward: got -2.0, accepted: a float > 0"),
    ({"d2_capacity": 0}, r"d2_capacity: got 0, accepted: an int >= 1"),
    ({"keep_fraction": 0.0}, r"keep_fraction: got 0.0, accepted: a float in \(0, 1\]"),
    ({"keep_fraction": 1.2}, r"keep_fraction: got 1.2, accepted: a float in \(0, 1\]"),
    ({"windows_per_minibatch": 0}, r"windows_per_minibatch: got 0, accepted: None or an int >= 1"),
    ({"h_gamma": 0.0}, r"h_gamma: got 0.0, accepted: None or a float in \(0, 1\]"),
    ({"h_reward_norm": "zscore"}, r"h_reward_norm: got 'zscore', accepted: 'none' or 'minmax' or 'scaled'"),
    ({"eval_episodes": -1}, r"eval_episodes: got -1, accepted: an int >= 0"),
    ({"checkpoint_every": -1}, r"checkpoint_every: got -1, accepted: an int >= 0"),
    ({"torch_threads": -1}, r"torch_threads: got -1, accepted: an int >= 0 \(0 = all CPUs"),
    ({"device": "tpu:7"}, r"device: got 'tpu:7', accepted: a torch device string"),
    ({"device": "cuda:999"}, r"device: got 'cuda:999', accepted: a torch device string"),
    ({"normalize_obs": "no"}, r"normalize_obs: got 'no', accepted: True or False"),
    ({"anneal_lr": 1}, r"anneal_lr: got 1, accepted: True or False"),
    ({"quiet": None}, r"quiet: got None, accepted: True or False"),
    ({"env_id": "kspin-test/Broken-v0"},
     r"env_id: 'kspin-test/Broken-v0' is registered but could not be created \(ImportError: needs an extra"),
    ({"env_id": "kspin-test/NoTimeLimit-v0"},
     r"max_episode_steps: env 'kspin-test/NoTimeLimit-v0' has no time limit"),
    ({"env_id": "kspin-test/Image-v0"},
     r"env_id: 'kspin-test/Image-v0' has observation space Box\(.*\(2, 2\).*accepted: .*flat"),
]

register_toy_envs()


@pytest.mark.parametrize(("overrides", "message"), BAD, ids=[str(b[0]) for b in BAD])
def test_bad_input_is_one_clear_error_before_any_work(
    overrides: dict, message: str, tmp_path: Path
) -> None:
    out = tmp_path / "run"
    cfg = PPOConfig(**overrides, out=str(out))
    with pytest.raises(ValueError, match=message):
        cfg.validate()
    with pytest.raises(ValueError, match=message):
        train(cfg)
    assert not out.exists()  # nothing was written


def test_defaults_follow_table6() -> None:
    cfg = PPOConfig().validate()
    assert cfg.learning_rate == 3e-4 and cfg.gamma == 0.99 and cfg.gae_lambda == 0.95
    assert cfg.hidden_sizes == (256, 256, 256) and cfg.minibatch_size == 32
    assert cfg.lam == 2**-3 and cfg.k == 16
    assert cfg.resolved_windows_per_minibatch == 2  # max(1, 32 // 16)
    assert cfg.resolved_h_gamma == 0.99


def test_preset_cleanrl_and_unknown_preset() -> None:
    cfg = PPOConfig.preset("cleanrl")
    assert cfg.minibatch_size == 64 and cfg.hidden_sizes == (64, 64)
    with pytest.raises(ValueError, match=r"preset: got 'x', accepted: one of"):
        PPOConfig.preset("x")


def test_round_trip_dict() -> None:
    cfg = PPOConfig(seeds=(3, 4), hidden_sizes=(8,), h_gamma=0.8)
    assert PPOConfig.from_dict(cfg.to_dict()) == cfg
    with pytest.raises(ValueError, match=r"config: got unknown fields \[.bogus.\], accepted:"):
        PPOConfig.from_dict({"bogus": 1})


def test_cli_flags_map_to_config() -> None:
    args = build_parser().parse_args(
        "--env Walker2d-v5 --algo ppo --lam 0 --k 8 --seeds 0 1 2 --total-steps 4096 "
        "--eval-episodes 5 --out x --num-envs 2 --no-anneal-lr --h-gamma none "
        "--hidden-sizes 64 64 --preset cleanrl".split()
    )
    cfg, given = config_from_args(args)
    assert cfg.env_id == "Walker2d-v5" and cfg.lam == 0.0 and cfg.k == 8
    assert cfg.seeds == (0, 1, 2) and cfg.total_steps == 4096 and cfg.eval_episodes == 5
    assert cfg.out == "x" and cfg.num_envs == 2 and cfg.anneal_lr is False
    assert cfg.h_gamma is None and cfg.hidden_sizes == (64, 64) and cfg.minibatch_size == 64
    assert "gamma" not in given


@dataclasses.dataclass
class _Result:
    returncode: int
    stdout: str
    stderr: str


@pytest.fixture()
def _cli(capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch):
    """``kspin-train ARGV`` in this process (``kspin.deep.cli.main``; argparse's exits
    caught), run from ``cwd``: its exit status, stdout and stderr. The console scripts
    themselves run as processes in tests/deep/test_entrypoints.py."""
    from kspin.deep.cli import main

    def run(*argv: str, cwd: Path) -> _Result:
        monkeypatch.chdir(cwd)
        capsys.readouterr()
        try:
            code = main(list(argv))
        except SystemExit as exc:
            code = exc.code if isinstance(exc.code, int) else 2
        out = capsys.readouterr()
        return _Result(code, out.out, out.err)
    return run


def test_cli_help_and_bad_input_exit_code(tmp_path: Path, _cli) -> None:
    res = _cli("--help", cwd=tmp_path)
    assert res.returncode == 0
    for flag in ("--env", "--algo", "--lam", "--k", "--seeds", "--total-steps",
                 "--eval-episodes", "--out", "--resume", "--quiet", "--preset",
                 "--tensorboard", "--checkpoint-every", "--num-envs", "--device"):
        assert flag in res.stdout
    res = _cli("--env", "Hopper-v5", "--k", "0", "--out", str(tmp_path / "r"), cwd=tmp_path)
    assert res.returncode == 2
    assert "error: k: got 0, accepted: an int >= 1" in res.stderr
    assert not (tmp_path / "r").exists()
    res = _cli("--resume", str(tmp_path / "none"), cwd=tmp_path)
    assert res.returncode == 2 and "resume:" in res.stderr
    res = _cli("--resume", str(tmp_path / "none"), "--preset", "cleanrl", cwd=tmp_path)
    assert res.returncode == 2 and "'--preset'" in res.stderr and "with --resume" in res.stderr


def test_minibatch_of_one_is_accepted_without_advantage_normalisation() -> None:
    cfg = PPOConfig(minibatch_size=1, norm_adv=False)
    assert cfg.validate() is cfg  # accepted: validate returns the config
    with pytest.raises(ValueError, match="minibatch_size"):  # normalising one sample is 0/0
        PPOConfig(minibatch_size=1, norm_adv=True).validate()


def test_out_that_is_a_file_or_holds_a_run_is_refused(tmp_path: Path) -> None:
    f = tmp_path / "file"
    f.write_text("x")
    with pytest.raises(ValueError, match=r"out: .*file is a file; accepted: a directory path"):
        train(tiny_config(out=str(f)))
    with pytest.raises(ValueError, match=r"out: got '', accepted: None or a non-empty"):
        PPOConfig(out="").validate()
    stale = tmp_path / "stale"
    stale.mkdir()
    (stale / "eval.json").write_text("{}")  # a leftover would skip the final evaluation
    with pytest.raises(ValueError, match=r"out: .*stale already holds a run \(eval.json\)"):
        train(tiny_config(out=str(stale)))


def test_env_whose_state_is_not_data_is_refused_before_training(tmp_path: Path) -> None:
    out = tmp_path / "run"
    with pytest.raises(ValueError, match=r"env_id: the state of 'kspin-test/Unpicklable-v0' "
                                         r"cannot be saved in a checkpoint \(ValueError: "
                                         r"attribute 'lock' of Toy is a lock"):
        train(tiny_config(env_id="kspin-test/Unpicklable-v0", out=str(out)))
    assert not (out / "config.json").exists()  # a plain rerun is not refused


@pytest.mark.parametrize(("text", "message"), [
    ("{not json", r"resume: .*config.json is not a kspin config \(JSONDecodeError"),
    ('{"seeds": 5}', r"seeds: got 5, accepted: a non-empty tuple"),
    ('{"normalize_obs": "yes"}', r"normalize_obs: got 'yes', accepted: True or False"),
])
def test_resume_with_a_damaged_config_json_is_one_clear_error(
    text: str, message: str, tmp_path: Path
) -> None:
    run = tmp_path / "run"
    run.mkdir()
    (run / "config.json").write_text(text)
    with pytest.raises(ValueError, match=message):
        train(resume=run)


def test_config_json_holds_the_resolved_config(tmp_path: Path) -> None:
    import json

    out = tmp_path / "run"
    cfg = tiny_config(out=str(out), total_steps=64, eval_episodes=0)
    train(cfg)
    saved = json.loads((out / "config.json").read_text())
    assert saved["max_episode_steps"] == 1000 and saved["windows_per_minibatch"] == 8
    assert saved["h_gamma"] == 0.99 and saved["out"] == str(out)
    assert saved["torch_threads"] == 1
    ev = json.loads((out / "eval.json").read_text())  # strict JSON: null, not NaN
    assert ev["mean_of_seed_means"] is None and ev["seeds"]["0"]["mean"] is None
    assert train(cfg.validate(), resume=out) == out  # the unresolved config still matches


def test_torch_threads_zero_resolves_to_the_usable_cpus() -> None:
    from kspin.deep.config import available_cpus

    cfg = tiny_config(torch_threads=0).validate()
    assert cfg.resolved_torch_threads == available_cpus() >= 1
    assert cfg.resolved("x").torch_threads == available_cpus()
    assert tiny_config(torch_threads=3).validate().resolved("x").torch_threads == 3


def test_help_lists_every_algorithm_and_algo_help_its_own_flags(tmp_path: Path, _cli) -> None:
    res = _cli("--help", cwd=tmp_path)
    assert res.returncode == 0
    for section in ("--algo ppo", "--algo ddpg", "--algo ddpg-per"):
        assert f"= {section} =" in res.stdout
    assert "--tau" in res.stdout and "--clip-coef" in res.stdout
    res = _cli("--algo", "ddpg", "--help", cwd=tmp_path)
    assert res.returncode == 0
    assert "--tau" in res.stdout and "--buffer-size" in res.stdout
    assert "--clip-coef" not in res.stdout  # PPO's own flag
    assert "paper preset: 0.995" in res.stdout  # Table 7's gamma, not Table 6's
    res = _cli("--algo", "ppo", "--tau", "0.1", cwd=tmp_path)
    assert res.returncode == 2 and "unrecognized arguments: --tau" in res.stderr
    res = _cli("--algo", "no-such-algo", cwd=tmp_path)
    assert res.returncode == 2 and "error: algo: got 'no-such-algo', accepted: one of" in res.stderr


def test_env_kwargs_reach_gymnasium_make_and_config_json(tmp_path: Path, _cli) -> None:
    import json

    from kspin.deep.cli import config_from_args

    args = build_parser("ppo").parse_args(
        ["--env", "Pendulum-v1", "--env-kwargs", "g=9.0", "render_mode=None", "tag=abc",
         "flag=false", "other=TRUE"])
    cfg, _ = config_from_args(args)
    assert cfg.env_kwargs == {"g": 9.0, "render_mode": None, "tag": "abc", "flag": False,
                              "other": True}
    out = tmp_path / "run"
    train(tiny_config(env_id="Pendulum-v1", env_kwargs={"g": 3.0}, total_steps=64,
                      eval_episodes=0, out=str(out)))
    assert json.loads((out / "config.json").read_text())["env_kwargs"] == {"g": 3.0}
    from kspin.deep.envs import make_env

    assert make_env("Pendulum-v1", {"g": 3.0}).g == 3.0
    with pytest.raises(ValueError, match=r"env_kwargs: got \{'nope': 1\}, accepted: keywords "
                                         r"that 'Pendulum-v1' takes"):
        tiny_config(env_id="Pendulum-v1", env_kwargs={"nope": 1}).validate()
    with pytest.raises(ValueError, match=r"env_kwargs: got .*, accepted: a dict of keyword"):
        tiny_config(env_kwargs={"x": object()}).validate()
    res = _cli("--env-kwargs", "novalue", cwd=tmp_path)
    assert res.returncode == 2 and "env_kwargs: got 'novalue', accepted: KEY=VALUE" in res.stderr
    # gymnasium.make's own arguments would be dropped with its wrappers: refused, with what to do
    with pytest.raises(ValueError, match=r"^env_kwargs.max_episode_steps: got 5, accepted: no "
                       r"such key: the time limit is max_episode_steps"):
        tiny_config(env_id="Pendulum-v1", env_kwargs={"max_episode_steps": 5}).validate()
    # a boolean spelled as a string in Python would be read as true by the env
    with pytest.raises(ValueError, match=r"^env_kwargs.is_slippery: got 'false', accepted: a "
                       r"Python bool"):
        tiny_config(env_id="Pendulum-v1", env_kwargs={"is_slippery": "false"}).validate()


def test_a_crafted_policy_file_is_refused_without_running_it(tmp_path: Path) -> None:
    import json

    import torch

    from kspin.deep import load_policy

    out = tmp_path / "run"
    train(tiny_config(seeds=(0,), total_steps=64, eval_episodes=0, out=str(out)))
    load_policy(out, 0)  # the real file loads
    marker = tmp_path / "ran"

    class Exploit:
        def __reduce__(self):  # noqa: ANN204 - what a malicious pickle does
            return (marker.write_text, ("pwned",))

    with open(out / "policy.pt", "wb") as f:
        torch.save({"config": json.loads((out / "config.json").read_text()),
                    "model": Exploit()}, f)
    with pytest.raises(ValueError, match=r"policy: .*policy.pt was refused: it holds "
                                         r"objects other than tensors, arrays and plain values "
                                         r"\(UnpicklingError.*weights_only=True"):
        load_policy(out, 0)
    assert not marker.exists()
    (out / "policy.pt").unlink()
    with pytest.raises(ValueError, match=r"run_dir: .* has no policy.pt \(the run has not "
                                         r"finished\)"):
        load_policy(out, 0)


def test_env_kwargs_the_env_cannot_run_with_are_refused_before_the_run_starts(tmp_path) -> None:
    """A value Hopper accepts at construction but fails on at its first step, and an
    absurd total_steps: refused by validate(), so no run directory is written."""
    out = tmp_path / "run"
    for kwargs in ({"healthy_reward": "abc"}, {"healthy_reward": "nan"}):
        cfg = tiny_config(env_kwargs=kwargs, out=str(out))
        with pytest.raises(ValueError, match=r"env_kwargs: got .*accepted: an env that runs: "
                           r"'Hopper-v5' was built but a reset and one step failed"):
            cfg.validate()
    assert not out.exists()
    with pytest.raises(ValueError, match=r"total_steps: got 100000000000000000000, accepted: "
                       r"an int <= 1_000_000_000_000"):
        tiny_config(total_steps=10**20).validate()


def test_k_longer_than_a_rollout_is_refused() -> None:
    with pytest.raises(ValueError, match=r"k: got 100, accepted: an int in \[1, n_steps = 64\]"):
        tiny_config(k=100, n_steps=64, total_steps=128).validate()
    tiny_config(k=64, n_steps=64, total_steps=128, minibatch_size=32).validate()


def test_scaled_h_rewards_need_the_reward_normaliser() -> None:
    """``h_reward_norm = "scaled"`` divides by the reward normaliser's scale: with
    normalize_reward off there is none, so the setting is refused naming it (lam > 0)."""
    with pytest.raises(ValueError, match=r"^h_reward_norm: got 'scaled', accepted: 'none' or "
                       r"'minmax' with normalize_reward off"):
        tiny_config(lam=0.125, h_reward_norm="scaled", normalize_reward=False).validate()
    tiny_config(lam=0.0, h_reward_norm="scaled", normalize_reward=False).validate()
    tiny_config(lam=0.125, h_reward_norm="scaled").validate()
