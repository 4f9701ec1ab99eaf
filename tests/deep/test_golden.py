"""PPO and PPO+H reproduce the runs stored in ``tests/deep/data`` (see its README)."""

from __future__ import annotations

import csv
import json
import warnings
from pathlib import Path

import pytest

from kspin.deep.cli import build_parser, config_from_args, main
from kspin.deep.run import train
from kspin.deep.system import fingerprint

DATA = Path(__file__).parent / "data"
TIME_COLUMNS = ("time/elapsed_s", "charts/SPS")
ARGS = ["--env", "Hopper-v5", "--seeds", "0", "1", "--total-steps", "4096", "--k", "16",
        "--eval-episodes", "3", "--quiet"]


def _made_here() -> Path | None:
    """The folder of PPO golden files made on a machine with this one's fingerprint: ``DATA``
    itself, or a folder under it with a fingerprint.json of its own (the same runs made on
    another CPU, from the commit that stored the first ones); None where no set matches."""
    here = fingerprint()
    for folder in [DATA, *sorted(p.parent for p in DATA.glob("*/fingerprint.json"))]:
        if (folder / "golden_ppo").is_dir() and json.loads(
                (folder / "fingerprint.json").read_text()) == here:
            return folder
    return None


def _rows(path: Path) -> list[dict[str, str]]:
    with open(path) as f:
        return [{k: v for k, v in r.items() if k not in TIME_COLUMNS} for r in csv.DictReader(f)]


@pytest.mark.parametrize(("name", "lam"), [("golden_ppo", "0"), ("golden_ppo_h", "0.125")])
def test_ppo_reproduces_the_stored_run(name: str, lam: str, tmp_path: Path) -> None:
    out = tmp_path / name
    argv = [*ARGS, "--lam", lam, "--out", str(out)]
    ref_rows = _rows(DATA / name / "metrics.csv")
    made = _made_here()
    if made is not None:  # the whole run, through the command line, bit for bit
        ref_rows = _rows(made / name / "metrics.csv")
        assert main(argv) == 0
        rows = _rows(out / "metrics.csv")
        ref_eval = json.loads((made / name / "eval.json").read_text())
        ev = json.loads((out / "eval.json").read_text())
        # gait labels (Table 2's policy types) were added to eval.json after the stored runs
        gaits = [v.pop("gait") for v in ev["seeds"].values()]
        assert [len(g["episodes"]) for g in gaits] == [3, 3]
        assert list(rows[0]) == list(ref_rows[0])  # the same columns, in the same order
        assert len(rows) == len(ref_rows) == 2
        assert rows == ref_rows  # bit for bit: every value's repr is the same
        assert ev == ref_eval
    else:  # another CPU or library version: float32-level agreement of the first update
        here, there = fingerprint(), json.loads((DATA / "fingerprint.json").read_text())
        differ = [f"{k}: {there.get(k)} here {here.get(k)}" for k in here if here[k] != there.get(k)]
        warnings.warn("golden runs made elsewhere (" + "; ".join(differ) + "): only the first "
                      "update is run and compared, to float32 tolerance", stacklevel=1)
        cfg, _ = config_from_args(build_parser("ppo").parse_args(argv))
        train(cfg, callback=lambda progress: False)  # stops after the first update
        rows = _rows(out / "metrics.csv")
        assert list(rows[0]) == list(ref_rows[0]) and len(rows) == 1
        for col, ref in ref_rows[0].items():
            assert float(rows[0][col]) == pytest.approx(float(ref), rel=1e-3, abs=1e-5), col
    saved = json.loads((out / "config.json").read_text())
    ref_cfg = json.loads((DATA / name / "config.json").read_text())
    for key, val in ref_cfg.items():  # every field of the stored run, unchanged
        if key != "out":
            assert saved[key] == val, key


OTHERS = {
    "golden_ddpg_per_h": ["--algo", "ddpg-per", "--env", "Pendulum-v1", "--seeds", "0", "1",
                          "--total-steps", "600", "--steps-per-iteration", "200",
                          "--learning-starts", "200", "--batch-size", "16", "--hidden-sizes",
                          "16", "16", "--k", "4", "--lam", "0.125", "--eval-episodes", "2"],
    "golden_dqn": ["--algo", "dqn", "--env", "FrozenLake8x8-v1", "--seeds", "0", "1",
                   "--total-steps", "600", "--steps-per-iteration", "200", "--learning-starts",
                   "100", "--target-network-frequency", "50", "--hidden-sizes", "16", "16",
                   "16", "--eval-agents", "5", "--eval-episodes", "2", "--eval-interval", "200"],
    "golden_dhn": ["--algo", "dhn", "--env", "FrozenLake8x8-v1", "--seeds", "0", "1",
                   "--total-steps", "300", "--steps-per-episode", "100", "--gradient-steps",
                   "2", "--batch-windows", "8", "--hidden-sizes", "16", "16", "16",
                   "--eval-agents", "5", "--eval-episodes", "2", "--eval-interval", "100"],
}
"""DDPG+PER+H, DQN and DHN runs stored before the off-policy base and the H-term helper were
factored out of them (tests/deep/data/README.md)."""


@pytest.mark.parametrize("name", sorted(OTHERS))
def test_ddpg_dqn_dhn_reproduce_the_stored_runs(name: str, tmp_path: Path) -> None:
    out = tmp_path / name
    assert main([*OTHERS[name], "--quiet", "--out", str(out)]) == 0
    ref_rows, rows = _rows(DATA / name / "metrics.csv"), _rows(out / "metrics.csv")
    ref_eval = json.loads((DATA / name / "eval.json").read_text())
    ev = json.loads((out / "eval.json").read_text())
    assert list(rows[0]) == list(ref_rows[0]) and len(rows) == len(ref_rows)
    here, there = fingerprint(), json.loads((DATA / name / "fingerprint.json").read_text())
    if here == there:
        assert rows == ref_rows
        assert ev == ref_eval
    else:
        warnings.warn(f"{name} made elsewhere: only the first iteration is compared, to "
                      "float32 tolerance", stacklevel=1)
        for col, ref in ref_rows[0].items():
            assert float(rows[0][col]) == pytest.approx(float(ref), rel=1e-3, abs=1e-5,
                                                        nan_ok=True), col
