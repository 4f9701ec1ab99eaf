"""The steps of docs/deep.md, "Adding an algorithm", followed for a toy algorithm: a linear
policy per seed improved by random search. Config, algorithm, register; then the CLI trains
it, a resume after an interruption equals the uninterrupted run, eval.json and
``load_policy`` work, a bad flag is refused."""

from __future__ import annotations

import csv
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
import pytest
import torch

from kspin.deep import load_policy
from kspin.deep.algorithm import ALGORITHMS, ActFn, Algorithm, register
from kspin.deep.checkpoint import CHECKPOINT
from kspin.deep.cli import main
from kspin.deep.config import RunConfig, is_int, is_num
from kspin.deep.envs import STREAM_POLICY, derive_seed
from kspin.deep.run import Run


# step 1: the config ---------------------------------------------------------------------------
@dataclass
class RandomSearchConfig(RunConfig):
    """A linear policy ``a = W s`` per seed; each iteration tries ``W + step_size * D`` with a
    Gaussian ``D`` and keeps it if its return beats the last kept one."""

    algo: ClassVar[str] = "toy-random-search"

    step_size: float = 0.05
    """Scale of each iteration's perturbation of W."""
    steps_per_iteration: int = 100
    """Env steps per seed per iteration."""

    @property
    def iteration_steps(self) -> int:
        return self.steps_per_iteration

    def _validate_fields(self) -> None:
        self.need(is_num(self.step_size) and self.step_size > 0, "step_size", "a float > 0")
        self.need(is_int(self.steps_per_iteration) and self.steps_per_iteration >= 1,
                  "steps_per_iteration", "an int >= 1")


# step 2: the algorithm ------------------------------------------------------------------------
class RandomSearch(Algorithm):
    config_class = RandomSearchConfig
    per_seed_metrics = ("charts/episodic_return", "losses/score")
    loss_metrics = ("losses/score",)

    def __init__(self, cfg: RandomSearchConfig, run_dir: Path) -> None:
        super().__init__(cfg, run_dir)
        n_s, d, a = len(cfg.seeds), self.envs.obs_dim, self.envs.act_dim
        self.w = torch.nn.Parameter(torch.zeros(n_s, d, a), requires_grad=False)
        self.rngs = [np.random.Generator(np.random.PCG64(derive_seed(s, STREAM_POLICY)))
                     for s in cfg.seeds]
        self.best = np.full(n_s, -np.inf)
        self.obs = self.envs.reset_all()

    def _actions(self, w: torch.Tensor, raw_obs: np.ndarray) -> np.ndarray:
        return torch.einsum("sbd,sda->sba", torch.as_tensor(raw_obs, dtype=torch.float32),
                            w).numpy().astype(np.float64)

    def iterate(self, iteration: int) -> tuple[dict[str, float], dict[str, np.ndarray]]:
        cfg = self.cfg
        delta = torch.as_tensor(np.stack([r.standard_normal(self.w.shape[1:])
                                          for r in self.rngs]), dtype=torch.float32)
        trial = self.w + cfg.step_size * delta
        total = np.zeros(len(cfg.seeds))
        finished: list[list[float]] = [[] for _ in cfg.seeds]
        running = np.zeros(len(cfg.seeds))
        for _ in range(cfg.steps_per_iteration):
            self.obs, r, term, trunc, _ = self.envs.step(self._actions(trial, self.obs))
            total += r[:, 0]
            running += r[:, 0]
            for s in np.flatnonzero(term[:, 0] | trunc[:, 0]):
                finished[s].append(float(running[s]))
                running[s] = 0.0
        keep = total > self.best
        with torch.no_grad():
            self.w[keep] = trial[keep]
        self.best = np.where(keep, total, self.best)
        return {}, {"charts/episodic_return": np.array([np.mean(x) if x else np.nan
                                                        for x in finished]),
                    "losses/score": -total}

    def state_dict(self) -> dict[str, Any]:
        return {"w": self.w.detach().clone(), "best": self.best.copy(),
                "rngs": [r.bit_generator.state for r in self.rngs], "obs": self.obs.copy()}

    def load_state_dict(self, st: dict[str, Any]) -> None:
        with torch.no_grad():
            self.w.copy_(st["w"])
        self.best = np.array(st["best"])
        for r, s in zip(self.rngs, st["rngs"], strict=True):
            r.bit_generator.state = s
        self.obs = np.array(st["obs"])

    def act(self, raw_obs: np.ndarray) -> np.ndarray:
        return self._actions(self.w.detach(), raw_obs)

    def policy_state(self) -> dict[str, Any]:
        return {"w": self.w.detach().clone()}

    @classmethod
    def policy_act(cls, cfg: RunConfig, state: dict[str, Any], seed_index: int,
                   obs_dim: int, act_dim: int) -> ActFn:
        w = state["w"][seed_index : seed_index + 1]

        def act(raw_obs: np.ndarray) -> np.ndarray:
            return torch.einsum("sbd,sda->sba", torch.as_tensor(raw_obs, dtype=torch.float32),
                                w).numpy().astype(np.float64)

        return act


# step 3: register (here for the test's duration only) -----------------------------------------
@pytest.fixture
def registered(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(ALGORITHMS, RandomSearchConfig.algo, RandomSearch)
    register(RandomSearch)


ARGS = ["--algo", "toy-random-search", "--env", "Pendulum-v1", "--seeds", "0", "1",
        "--total-steps", "600", "--eval-episodes", "2", "--checkpoint-every", "1", "--quiet"]


def _rows(run_dir: Path) -> list[dict[str, str]]:
    with open(run_dir / "metrics.csv") as f:
        return [{k: v for k, v in r.items() if k not in ("time/elapsed_s", "charts/SPS")}
                for r in csv.DictReader(f)]


def test_the_toy_algorithm_trains_resumes_and_loads(registered: None, tmp_path: Path,
                                                    monkeypatch: pytest.MonkeyPatch) -> None:
    saved: dict[int, bytes] = {}
    original = Run.save_checkpoint

    def save(self: Run) -> None:
        original(self)
        saved[self.update] = (self.run_dir / CHECKPOINT).read_bytes()

    monkeypatch.setattr(Run, "save_checkpoint", save)
    out = tmp_path / "r"
    assert main([*ARGS, "--step-size", "0.1", "--out", str(out)]) == 0
    rows = _rows(out)
    assert [r["update"] for r in rows] == ["1", "2", "3", "4", "5", "6"]
    assert {"charts/episodic_return/seed_0", "losses/score/seed_1"} <= set(rows[0])
    ev = json.loads((out / "eval.json").read_text())
    assert [len(ev["seeds"][s]["returns"]) for s in ("0", "1")] == [2, 2]
    assert json.loads((out / "config.json").read_text())["step_size"] == 0.1

    full_eval = ev
    for name in ("policy.pt", "eval.json"):  # back to iteration 3, as if killed there
        (out / name).unlink()
    (out / CHECKPOINT).write_bytes(saved[3])
    assert main(["--resume", str(out), "--quiet"]) == 0
    assert _rows(out) == rows
    assert json.loads((out / "eval.json").read_text()) == full_eval

    policy = load_policy(out, 1)
    assert policy(np.zeros(3)).shape == (1,)
    assert main([*ARGS, "--step-size", "-1", "--out", str(tmp_path / "bad")]) == 2


def test_the_toy_algorithm_is_an_algo_choice(registered: None, capsys) -> None:
    with pytest.raises(SystemExit) as stop:
        main(["--algo", "toy-random-search", "--help"])
    assert stop.value.code == 0
    out = capsys.readouterr().out
    assert "--step-size" in out and "Scale of each iteration's perturbation of W" in out
