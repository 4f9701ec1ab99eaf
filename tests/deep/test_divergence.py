"""A seed whose loss, gradient or parameters stop being finite stops loudly: a warning naming
seed, iteration and quantity; its last good policy kept; eval.json and the sweep's status
saying it diverged; the other seeds of the batch unchanged bit for bit."""

from __future__ import annotations

import csv
import json
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch

from kspin.deep import DDPGConfig, DQNConfig, load_policy, train
from kspin.deep.algos import DDPG, DQN, PPO
from kspin.deep.checkpoint import CHECKPOINT, load_checkpoint, load_policy_file
from kspin.deep.divergence import (
    DivergedWarning,
    describe,
    diverged_record,
    finite_per_seed,
    first_nonfinite,
    metric_finite,
    put_seed_slice,
    seed_slice,
)
from kspin.deep.gaits import label_run
from kspin.deep.run import Run
from kspin.deep.stats import seed_means
from kspin.deep.sweep import point_status
from kspin.deep.sweep_spec import point_summary as sweep_summary

from .deep_helpers import tiny_config


# ------------------------------------------------------------------------------- the pieces
def test_finite_per_seed_looks_at_each_seed_slice() -> None:
    a = torch.zeros(3, 4, 2)
    b = torch.zeros(3, 1, 5)
    a[1, 2, 0] = float("nan")
    b[2, 0, 4] = float("inf")
    assert finite_per_seed([a, b], 3).tolist() == [True, False, False]
    with pytest.raises(ValueError, match=r"tensors: got a tensor of shape \(2, 4\), accepted: "
                                         r"the seed on axis 0 \(size 3\)"):
        finite_per_seed([torch.zeros(2, 4)], 3)


def test_a_metric_without_updates_is_not_a_divergence() -> None:
    v = np.array([1.0, np.nan, np.nan, np.inf])
    assert metric_finite(v, None).tolist() == [True, False, False, False]
    assert metric_finite(v, np.array([3, 0, 2, 0])).tolist() == [True, True, False, True]


def test_the_first_quantity_in_order_names_the_cause() -> None:
    ok = np.array([True, False])
    bad = np.array([False, False])
    vals = np.array([1.0, np.nan])
    checks = {"parameter": [("parameters", bad, vals)], "loss": [("losses/a", ok, vals)],
              "gradient": [("losses/g", ok, np.array([np.inf, np.inf]))]}
    assert first_nonfinite(checks, 0) == ("parameter", "parameters", 1.0)
    q, what, v = first_nonfinite(checks, 1)
    assert (q, what, np.isnan(v)) == ("loss", "losses/a", True)
    assert first_nonfinite({"loss": [("l", np.array([True]), np.zeros(1))]}, 0) is None


def test_a_record_is_json_and_reads_as_one_line() -> None:
    rec = diverged_record(7, 3, 192, "gradient", "losses/grad_norm", float("inf"))
    assert json.loads(json.dumps(rec)) == rec and rec["value"] == "inf"
    assert describe(rec) == ("seed 7 diverged at iteration 3 (global step 192): non-finite "
                             "gradient (losses/grad_norm = inf)")
    assert diverged_record(1, 1, 1, "parameter", "parameters", None)["value"] is None
    with pytest.raises(ValueError, match=r"quantity: got 'weights', accepted: one of"):
        diverged_record(1, 1, 1, "weights", "x", 1.0)


def test_seed_slices_round_trip() -> None:
    state = {"net": {"w": torch.arange(12.0).reshape(3, 4)},
             "norm": {"mean": np.arange(6.0).reshape(3, 2)}}
    part = seed_slice(state, 1)
    assert part["net"]["w"].shape == (1, 4) and part["norm"]["mean"].tolist() == [[2.0, 3.0]]
    other = {"net": {"w": torch.zeros(3, 4)}, "norm": {"mean": np.zeros((3, 2))}}
    put_seed_slice(other, part, 2)
    assert other["net"]["w"][2].tolist() == [4.0, 5.0, 6.0, 7.0]
    assert other["norm"]["mean"][2].tolist() == [2.0, 3.0] and other["net"]["w"][:2].eq(0).all()
    with pytest.raises(ValueError, match="policy state"):
        seed_slice({"x": 1.0}, 0)


# ------------------------------------------------------------------------ runs with a fault
Fault = Callable[[Any, int], None]
"""Called with the algorithm and the iteration after the algorithm's own iteration."""


def _with_fault(monkeypatch: pytest.MonkeyPatch, cls: type, fault: Fault) -> None:
    original = cls.iterate

    def iterate(self, iteration: int):  # type: ignore[no-untyped-def]
        out = original(self, iteration)
        fault(self, iteration)
        return out

    monkeypatch.setattr(cls, "iterate", iterate)


def _rows(run_dir: Path) -> list[dict[str, str]]:
    with open(run_dir / "metrics.csv") as f:
        return list(csv.DictReader(f))


def _seed_columns(rows: list[dict[str, str]], seed: int) -> list[list[str]]:
    return [[v for k, v in r.items() if k.endswith(f"/seed_{seed}")] for r in rows]


def _train(cfg: Any) -> tuple[Path, list[str]]:
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        out = train(cfg)
    return out, [str(w.message) for w in caught if issubclass(w.category, DivergedWarning)]


@torch.no_grad()
def _poison(module: torch.nn.Module, seed_index: int) -> None:
    next(iter(module.parameters()))[seed_index].fill_(float("nan"))


def test_ppo_seed_with_nan_parameters_stops_and_the_others_go_on(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Seed 1 of 3 gets NaN weights after iteration 2 of 4: "parameter" (the iteration's
    losses were finite). Seeds 0 and 2 equal a run without the fault in every metric, test
    return and policy weight; seed 1 keeps iteration 1's policy; its env is not stepped."""
    cfg = dict(seeds=(0, 1, 2), total_steps=256, checkpoint_every=1, eval_episodes=2)
    clean = train(tiny_config(out=str(tmp_path / "clean"), **cfg))
    kept: dict[str, Any] = {}

    def fault(algo: PPO, iteration: int) -> None:
        if iteration == 1:
            kept["policy"] = algo.policy_state()
        if iteration == 2:
            _poison(algo.model, 1)

    _with_fault(monkeypatch, PPO, fault)
    bad, msgs = _train(tiny_config(out=str(tmp_path / "bad"), **cfg))
    assert msgs[0].startswith("seed 1 diverged at iteration 2 (global step 128): non-finite "
                              "parameter (parameters); its training stopped, its policy file "
                              "keeps the parameters of iteration 1, 2 of 3 seeds go on")
    assert "1 of 3 seeds diverged (seeds [1])" in msgs[1]

    rows_c, rows_b = _rows(clean), _rows(bad)
    for s in (0, 2):
        assert _seed_columns(rows_b, s) == _seed_columns(rows_c, s)
    assert all(v == "nan" for row in _seed_columns(rows_b, 1)[2:] for v in row)
    assert _seed_columns(rows_b, 1)[:2] == _seed_columns(rows_c, 1)[:2]  # measured before

    ev_c = json.loads((clean / "eval.json").read_text())
    ev_b = json.loads((bad / "eval.json").read_text())
    assert ev_b["diverged_seeds"] == [1] and "diverged_seeds" not in ev_c
    for s in ("0", "2"):
        assert ev_b["seeds"][s] == ev_c["seeds"][s]
    assert ev_b["seeds"]["1"]["returns"] == [] and ev_b["seeds"]["1"]["mean"] is None
    assert ev_b["seeds"]["1"]["diverged"] == {
        "seed": 1, "iteration": 2, "global_step": 128, "quantity": "parameter",
        "what": "parameters", "value": None}
    assert ev_b["mean_of_seed_means"] == pytest.approx(
        np.mean([ev_c["seeds"][s]["mean"] for s in ("0", "2")]))

    pol_c, pol_b = load_policy_file(clean / "policy.pt"), load_policy_file(bad / "policy.pt")
    for k, v in pol_b["model"].items():
        assert torch.isfinite(v).all(), k
        assert torch.equal(v[[0, 2]], pol_c["model"][k][[0, 2]]), k
        assert torch.equal(v[1], kept["policy"]["model"][k][1]), k
    assert pol_b["diverged"]["1"]["iteration"] == 2
    obs = np.zeros((3, 11))
    assert np.isfinite(load_policy(bad, 1)(obs)).all()

    ck = load_checkpoint(bad)  # the seed's last good policy is in every later checkpoint
    assert ck["diverged"]["1"]["record"]["quantity"] == "parameter"
    assert bool(ck["envs"]["stopped"][1]) and not ck["envs"]["stopped"][[0, 2]].any()


def test_a_stopped_seed_envs_are_not_stepped() -> None:
    from kspin.deep.envs import EnvSet

    a, b = EnvSet("Hopper-v5", (0, 1), 2, 1000), EnvSet("Hopper-v5", (0, 1), 2, 1000)
    a.reset_all()
    b.reset_all()
    rng = np.random.default_rng(0)
    acts = [rng.uniform(-1, 1, (2, 2, 3)) for _ in range(5)]
    a.step(acts[0])
    b.step(acts[0])
    a.stop(0)
    for act in acts[1:]:
        oa, ra, ta, tra, _ = a.step(act)
        ob, rb, _, _, _ = b.step(act)
        assert np.array_equal(oa[1], ob[1]) and np.array_equal(ra[1], rb[1])
        assert not oa[0].any() and not ra[0].any() and not ta[0].any() and not tra[0].any()
    assert a.ep_len[0].tolist() == [1, 1] and a.ep_len[1].tolist() == [5, 5]
    assert a.get_state()["stopped"].tolist() == [True, False]


def test_resume_after_a_divergence_equals_the_uninterrupted_run(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Checkpoints after the divergence carry it: resuming from iteration 3's equals the
    run that went on (metrics, eval.json, policy)."""
    saved: dict[int, bytes] = {}
    original_save = Run.save_checkpoint

    def save(self: Run) -> None:
        original_save(self)
        saved[self.update] = (self.run_dir / CHECKPOINT).read_bytes()

    monkeypatch.setattr(Run, "save_checkpoint", save)
    _with_fault(monkeypatch, PPO,
                lambda algo, it: _poison(algo.model.actor_mean, 0) if it == 2 else None)
    cfg = tiny_config(seeds=(0, 1), total_steps=256, checkpoint_every=1,
                      out=str(tmp_path / "a"))
    full, _ = _train(cfg)
    rows_full = _rows(full)
    ev_full = json.loads((full / "eval.json").read_text())
    pol_full = load_policy_file(full / "policy.pt")
    part = full  # back to iteration 3: its checkpoint, no final files
    for name in ("policy.pt", "eval.json"):
        (part / name).unlink()
    (part / CHECKPOINT).write_bytes(saved[3])
    monkeypatch.undo()  # the resumed run has no fault of its own: it carries seed 0's
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        train(resume=part)
    assert [str(w.message) for w in caught if issubclass(w.category, DivergedWarning)] == [
        f"1 of 2 seeds diverged (seeds [0]): eval.json records them instead of a return -> "
        f"{part / 'eval.json'}"]
    strip = {"time/elapsed_s", "charts/SPS"}
    assert ([{k: v for k, v in r.items() if k not in strip} for r in _rows(part)]
            == [{k: v for k, v in r.items() if k not in strip} for r in rows_full])
    assert json.loads((part / "eval.json").read_text()) == ev_full
    b = load_policy_file(part / "policy.pt")
    assert all(torch.equal(pol_full["model"][k], b["model"][k]) for k in b["model"])


def test_ppo_non_finite_gradient_is_named_as_such(tmp_path: Path,
                                                  monkeypatch: pytest.MonkeyPatch) -> None:
    """A gradient that turns infinite on the iteration's last minibatch (its losses all
    finite) is reported as "gradient" (PPO's pre-clipping norm)."""
    cfg = tiny_config(seeds=(0, 1), total_steps=128, out=str(tmp_path / "r"))
    per_iteration = cfg.update_epochs * (cfg.n_steps * cfg.num_envs // cfg.minibatch_size)
    original = PPO.iterate

    def iterate(self: PPO, iteration: int):  # type: ignore[no-untyped-def]
        calls = [0]

        def hook(grad: torch.Tensor) -> torch.Tensor:
            calls[0] += 1
            if iteration == 2 and calls[0] == per_iteration:
                grad = grad.clone()
                grad[1] = float("inf")
            return grad

        handle = self.model.actor_mean.layers[0].weight.register_hook(hook)
        try:
            return original(self, iteration)
        finally:
            handle.remove()

    monkeypatch.setattr(PPO, "iterate", iterate)
    _, msgs = _train(cfg)
    assert msgs[0].startswith("seed 1 diverged at iteration 2 (global step 128): non-finite "
                              "gradient (losses/grad_norm = inf)")


def test_every_seed_diverging_keeps_the_last_good_checkpoint(tmp_path: Path) -> None:
    """A learning rate of 1e6 (the case that used to end rc 0 with NaN weights): every seed
    stops at iteration 1 with a non-finite loss; no checkpoint is written after it (here
    none at all); metrics.csv has every row; eval.json has no return; the sweep's
    status and seed_means name the divergence; gaits label nothing."""
    cfg = tiny_config(seeds=(0, 1), total_steps=256, checkpoint_every=1, learning_rate=1e6,
                      out=str(tmp_path / "r"), gait_episodes=0)
    run_dir, msgs = _train(cfg)
    assert [m.split(";")[0] for m in msgs[:2]] == [
        f"seed {s} diverged at iteration 1 (global step 64): non-finite loss "
        "(losses/policy_loss = nan)" for s in (0, 1)]
    assert not (run_dir / CHECKPOINT).exists()  # no finite checkpoint came after iteration 0
    rows = _rows(run_dir)
    assert [r["update"] for r in rows] == ["1", "2", "3", "4"]
    ev = json.loads((run_dir / "eval.json").read_text())
    assert ev["mean_of_seed_means"] is None and ev["diverged_seeds"] == [0, 1]
    pol = load_policy_file(run_dir / "policy.pt")
    assert all(torch.isfinite(v).all() for v in pol["model"].values())
    status, note = point_status(run_dir)
    assert status == "done" and note.startswith("diverged: 2 of 2 seeds; seed 0 diverged at "
                                                "iteration 1")
    with pytest.raises(ValueError, match=r"eval_result: seed 0 diverged at iteration 1 \(global "
                                         r"step 64\): non-finite loss .* \(skip_diverged=True"):
        seed_means(ev)
    assert seed_means(ev, skip_diverged=True)[0] == []
    summary = sweep_summary(run_dir)
    assert summary is not None and summary["diverged_seeds"] == [0, 1]
    assert summary["n_seeds"] == 0 and summary["mean"] is None
    with pytest.raises(ValueError, match=r"seeds: got 1, accepted: seeds that finished"):
        label_run(run_dir, episodes=1, seeds=[1])


def test_divergence_after_a_checkpoint_keeps_that_checkpoint(tmp_path: Path,
                                                             monkeypatch: pytest.MonkeyPatch
                                                             ) -> None:
    """The only seed diverges at iteration 3 of 4: checkpoint.pt stays iteration 2's."""
    _with_fault(monkeypatch, PPO,
                lambda algo, it: _poison(algo.model.critic, 0) if it == 3 else None)
    run_dir, msgs = _train(tiny_config(total_steps=256, checkpoint_every=1,
                                       out=str(tmp_path / "r")))
    assert "diverged at iteration 3" in msgs[0]
    ck = load_checkpoint(run_dir)
    assert ck["update"] == 2 and not ck["diverged"]


def test_ddpg_seed_with_nan_critic_stops_and_the_other_goes_on(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """DDPG+PER: seed 0's critic poisoned after iteration 2 stops it there ("parameter");
    its dead slot's NaN TD errors in the later iterations do not stop the batch (the
    priorities would refuse them); seed 1 equals the clean run."""
    base = dict(env_id="Pendulum-v1", seeds=(0, 1), total_steps=500, steps_per_iteration=100,
                learning_starts=100, batch_size=16, hidden_sizes=(16, 16), k=4,
                eval_episodes=1, checkpoint_every=0, quiet=True, prioritized_replay=True)
    clean = train(DDPGConfig(**base, out=str(tmp_path / "clean")))
    _with_fault(monkeypatch, DDPG,
                lambda algo, it: _poison(algo.critic, 0) if it == 2 else None)
    bad, msgs = _train(DDPGConfig(**base, out=str(tmp_path / "bad")))
    assert msgs[0].startswith("seed 0 diverged at iteration 2 (global step 200): non-finite "
                              "parameter (parameters)")
    assert _seed_columns(_rows(bad), 1) == _seed_columns(_rows(clean), 1)
    ev_c = json.loads((clean / "eval.json").read_text())
    ev_b = json.loads((bad / "eval.json").read_text())
    assert ev_b["seeds"]["1"] == ev_c["seeds"]["1"] and ev_b["diverged_seeds"] == [0]


def test_dqn_diverged_seed_has_no_tabular_score(tmp_path: Path,
                                                monkeypatch: pytest.MonkeyPatch) -> None:
    """A tabular algorithm's exact and Monte Carlo scores skip the stopped seed."""
    cfg = DQNConfig(env_id="FrozenLake8x8-v1", seeds=(0, 1), total_steps=600,
                    steps_per_iteration=200, learning_starts=100, target_network_frequency=50,
                    hidden_sizes=(16, 16, 16), eval_agents=5, eval_episodes=2,
                    eval_interval=1, quiet=True, out=str(tmp_path / "r"))
    _with_fault(monkeypatch, DQN, lambda algo, it: _poison(algo.q, 1) if it == 1 else None)
    run_dir, msgs = _train(cfg)
    assert msgs[0].startswith("seed 1 diverged at iteration 1 (global step 200): non-finite "
                              "parameter")
    tab = json.loads((run_dir / "eval.json").read_text())["tabular"]
    assert tab["seeds"]["1"] == {"diverged": True} and "exact" in tab["seeds"]["0"]
    assert len(tab["stability"]["max_drop"]["per_seed"]) == 1


@pytest.mark.slow
def test_seed_groups_merge_the_divergence_of_each_group(tmp_path: Path) -> None:
    """Two seed groups (processes), every seed diverging: the run's eval.json names both
    seeds, its metrics.csv has every row of both groups."""
    cfg = tiny_config(seeds=(0, 1), seed_groups=2, total_steps=192, learning_rate=1e6,
                      out=str(tmp_path / "r"), gait_episodes=0)
    run_dir, msgs = _train(cfg)
    assert msgs == [f"2 of 2 seeds diverged (seeds [0, 1]): eval.json records them instead "
                    f"of a return -> {run_dir / 'eval.json'}"]
    ev = json.loads((run_dir / "eval.json").read_text())
    assert ev["diverged_seeds"] == [0, 1]
    assert {ev["seeds"][s]["diverged"]["quantity"] for s in ("0", "1")} == {"loss"}
    assert [r["update"] for r in _rows(run_dir)] == ["1", "2", "3"]


def test_the_cli_exits_3_when_seeds_diverged(tmp_path: Path, capsys) -> None:
    from kspin.deep.cli import main

    out = tmp_path / "r"
    args = ["--env", "Hopper-v5", "--seeds", "0", "--total-steps", "128", "--n-steps", "64",
            "--minibatch-size", "32", "--update-epochs", "1", "--hidden-sizes", "8",
            "--k", "4", "--eval-episodes", "1", "--gait-episodes", "0",
            "--learning-rate", "1e6", "--quiet", "--out", str(out)]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DivergedWarning)
        assert main(args) == 3
    assert capsys.readouterr().err.strip().endswith(
        "error: seeds [0] diverged (their training stopped; eval.json records them): exit "
        "status 3")
