"""examples/cleanrl_ppo_h.py: the CleanRL-style single file runs and logs its scalars."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def load_example():
    spec = importlib.util.spec_from_file_location("cleanrl_ppo_h", ROOT / "examples" / "cleanrl_ppo_h.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod  # dataclasses look their module up
    spec.loader.exec_module(mod)
    return mod


def test_runs_a_few_thousand_steps_and_logs_charts_and_losses(tmp_path, monkeypatch) -> None:
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    ex = load_example()
    monkeypatch.chdir(tmp_path)
    args = ex.parse_args(["--env-id", "Hopper-v5", "--total-timesteps", "2048", "--num-steps",
                          "512", "--num-envs", "2", "--num-minibatches", "8",
                          "--update-epochs", "2", "--lam", "0.125", "--k", "8",
                          "--h-reward-norm", "minmax", "--h-gamma", "0.8"])
    run_dir = ex.main(args)
    acc = EventAccumulator(run_dir)
    acc.Reload()
    tags = set(acc.Tags()["scalars"])
    assert {"charts/episodic_return", "charts/SPS", "charts/h_value", "losses/policy_loss",
            "losses/value_loss", "losses/hterm", "losses/approx_kl"} <= tags
    hterm = [e.value for e in acc.Scalars("losses/hterm")]
    assert len(hterm) == 2 and all(h != 0.0 for h in hterm)  # D2 filled from the first rollout
    assert (Path(run_dir) / "agent.pt").is_file()


@pytest.mark.parametrize(("argv", "message"), [
    (["--lam", "-1"], r"lam: got -1.0, accepted: a float >= 0"),
    (["--h-reward-norm", "scaled"], r"h_reward_norm: got 'scaled', accepted: 'none' or 'minmax'"),
    (["--num-minibatches", "3"], r"num_minibatches: got 3, accepted: a divisor of"),
    (["--windows-per-minibatch", "-2"], r"windows_per_minibatch: got -2, accepted: None"),
])
def test_bad_arguments_are_refused_naming_them(argv, message) -> None:
    with pytest.raises(ValueError, match=message):
        load_example().parse_args(argv)


def test_help_lists_every_field_with_its_docstring() -> None:
    ex = load_example()
    docs = ex.field_help()
    import dataclasses

    assert set(docs) == {f.name for f in dataclasses.fields(ex.Args)}
    assert docs["lam"].startswith("H-term temperature")


def test_a_window_longer_than_the_episodes_is_refused(tmp_path, monkeypatch) -> None:
    ex = load_example()
    monkeypatch.chdir(tmp_path)
    args = ex.parse_args(["--env-id", "Pendulum-v1", "--k", "201", "--total-timesteps", "2048"])
    with pytest.raises(ValueError, match=r"^k: got 201, accepted: an int in \[1, 200\]"):
        ex.main(args)
