"""Seeds trained in groups of processes (``seed_groups``): the same results as one process up
to float32 round-off, resume after SIGKILL exact, the merged run directory, bad input."""

from __future__ import annotations

import csv
import io
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch
from killed_runs import alive, children, rows_logged, wait_until

from kspin.deep import DDPGConfig, load_policy, train
from kspin.deep.algorithm import TIME_COLUMNS
from kspin.deep.checkpoint import load_policy_file
from kspin.deep.seed_groups import GROUP_LOG, group_config, merge_metrics, split_seeds

from .deep_helpers import tiny_config
from .test_training import read_metrics

ROOT = Path(__file__).resolve().parents[2]
RTOL, ATOL = 1e-5, 1e-6
"""Grouped vs one process: float32 round-off of batched matmuls of another batch size."""


def _rows(run_dir: Path) -> list[dict[str, str]]:
    with open(run_dir / "metrics.csv") as fh:
        return list(csv.DictReader(fh))


def test_split_seeds_is_contiguous_and_balanced() -> None:
    assert split_seeds((0, 1, 2, 3, 4), 2) == [(0, 1, 2), (3, 4)]
    assert split_seeds((7, 3, 5), 3) == [(7,), (3,), (5,)]
    with pytest.raises(ValueError, match=r"seed_groups: got 4, accepted: an int in \[1"):
        split_seeds((0, 1, 2), 4)


@pytest.mark.parametrize("algo", ["ppo", pytest.param("ddpg", marks=pytest.mark.slow)])
def test_grouped_run_equals_one_process_up_to_round_off(algo: str, tmp_path: Path) -> None:
    if algo == "ppo":
        def make(**kw: object):  # noqa: ANN202
            return tiny_config(seeds=(0, 1, 2), eval_episodes=2, **kw)
    else:
        def make(**kw: object):  # noqa: ANN202
            return DDPGConfig(env_id="Pendulum-v1", seeds=(0, 1, 2), total_steps=400,
                              steps_per_iteration=100, learning_starts=100, batch_size=16,
                              hidden_sizes=(16, 16), lam=0.125, k=4, eval_episodes=2,
                              checkpoint_every=0, quiet=True, **kw)
    one = train(make(out=str(tmp_path / "one")))
    grp = train(make(out=str(tmp_path / "grp"), seed_groups=2))
    assert (grp / "groups" / "0").is_dir() and (grp / "groups" / "1").is_dir()
    for g in ("0", "1"):  # a group runs as python -m kspin.deep.group_worker: no double import
        assert "found in sys.modules" not in (grp / "groups" / g / GROUP_LOG).read_text()
    ra, rb = _rows(one), _rows(grp)
    assert len(ra) == len(rb) > 0 and list(ra[0]) == list(rb[0])
    for x, y in zip(ra, rb, strict=True):
        for col in x:
            if col in TIME_COLUMNS:
                continue
            np.testing.assert_allclose(float(y[col]), float(x[col]), rtol=1e-4, atol=1e-5,
                                       err_msg=col)
    # the grouped parameters: group 0 holds seeds 0, 1; group 1 seed 2
    a, b = load_policy_file(one / "policy.pt"), load_policy_file(grp / "policy.pt")
    assert len(b["groups"]) == 2
    key = "model" if algo == "ppo" else "actor"
    for name, full in a[key].items():
        if full.dim() == 0 or full.shape[0] != 3:
            continue  # a buffer without the seed axis (DDPG's action scale)
        got = torch.cat([b["groups"][0][key][name], b["groups"][1][key][name]])
        np.testing.assert_allclose(got.numpy(), full.numpy(), rtol=RTOL, atol=ATOL,
                                   err_msg=name)
    ea, eb = (json.loads((d / "eval.json").read_text()) for d in (one, grp))
    for s in ("0", "1", "2"):
        np.testing.assert_allclose(eb["seeds"][s]["returns"], ea["seeds"][s]["returns"],
                                   rtol=1e-4)
    obs = np.linspace(-0.5, 0.5, 11 if algo == "ppo" else 3)
    for s in (0, 2):
        np.testing.assert_allclose(load_policy(grp, s)(obs), load_policy(one, s)(obs),
                                   rtol=RTOL, atol=ATOL)


def test_merge_metrics_sums_rates_and_recomputes_means() -> None:
    cfg = tiny_config(seeds=(0, 1, 2), seed_groups=2)
    base = {"update": "1", "global_step": "64", "env_steps_total": "0"}

    def row(sps: float, elapsed: float, lr: str, returns: dict[int, float]) -> dict[str, str]:
        r = {**base, "time/elapsed_s": repr(elapsed), "charts/SPS": repr(sps),
             "charts/learning_rate": lr}
        for name in ("charts/episodic_return",):
            r.update({f"{name}/seed_{s}": repr(v) for s, v in returns.items()})
        return r

    from kspin.deep.algos.ppo import PPO

    def full(r: dict[str, str], seeds: tuple[int, ...]) -> dict[str, str]:
        for name in PPO.per_seed_metrics:
            for s in seeds:
                r.setdefault(f"{name}/seed_{s}", "nan")
        return r

    g0 = full(row(100.0, 2.0, "0.001", {0: 1.0, 1: float("nan")}), (0, 1))
    g1 = full(row(50.0, 3.0, "0.002", {2: 4.0}), (2,))
    (merged,) = merge_metrics(cfg, [[g0], [g1]])
    assert merged["env_steps_total"] == "192"
    assert float(merged["charts/SPS"]) == 150.0
    assert float(merged["time/elapsed_s"]) == 3.0
    assert float(merged["charts/learning_rate"]) == pytest.approx((2 * 0.001 + 0.002) / 3)
    assert float(merged["charts/episodic_return"]) == 2.5  # nan-mean over all three seeds
    assert merged["charts/episodic_return/seed_2"] == "4.0"
    assert merge_metrics(cfg, [[g0], []]) == []  # a row appears once every group has it
    # merging from row k (the parent merges only rows it has not merged yet) gives the rows
    # a full merge gives from k on
    g0b = full(row(90.0, 4.0, "0.001", {0: 2.0, 1: 3.0}), (0, 1)) | {"update": "2"}
    g1b = full(row(40.0, 5.0, "0.002", {2: 5.0}), (2,)) | {"update": "2"}
    both = merge_metrics(cfg, [[g0, g0b], [g1, g1b]])
    assert [r["update"] for r in both] == ["1", "2"]
    assert merge_metrics(cfg, [[g0, g0b], [g1, g1b]], start=1) == both[1:]
    assert float(both[1]["charts/episodic_return"]) == pytest.approx(10.0 / 3)


def test_group_config_shares_threads_and_skips_the_evaluation(tmp_path: Path) -> None:
    cfg = tiny_config(seeds=(0, 1, 2, 3), seed_groups=2, torch_threads=4).validate()
    g1 = group_config(cfg, tmp_path, 1)
    assert g1.seeds == (2, 3) and g1.seed_groups == 1 and g1.torch_threads == 2
    assert (g1.eval_episodes, g1.gait_episodes) == (0, 0)
    assert Path(g1.out) == tmp_path / "groups" / "1"
    assert group_config(tiny_config(seeds=(0, 1, 2), seed_groups=3, torch_threads=2)
                        .validate(), tmp_path, 0).torch_threads == 1


def test_bad_seed_groups_are_refused(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match=r"seed_groups: got 3, accepted: an int in \[1, "
                                         r"number of seeds = 2\]"):
        tiny_config(seeds=(0, 1), seed_groups=3).validate()
    with pytest.raises(ValueError, match="seed_groups: got 0"):
        tiny_config(seed_groups=0).validate()
    from kspin.deep.algos.dqn import DQNConfig

    cfg = DQNConfig(seeds=(0, 1), seed_groups=2, total_steps=1000, quiet=True,
                    out=str(tmp_path / "dqn"))
    with pytest.raises(ValueError, match="seed_groups: got 2, accepted: 1 for --algo dqn"):
        train(cfg)
    assert not (tmp_path / "dqn").exists()  # refused before any work


@pytest.mark.slow  # ~90 s of processes; PPO's and DDPG's own SIGKILL tests stay in the default tier
@pytest.mark.skipif(sys.platform != "linux", reason="groups die with their parent on Linux")
def test_grouped_resume_after_sigkill_equals_uninterrupted(tmp_path: Path) -> None:
    args = ["--env", "Hopper-v5", "--seeds", "0", "3", "5", "--seed-groups", "2",
            "--total-steps", "1600", "--n-steps", "64", "--update-epochs", "2",
            "--hidden-sizes", "16", "16", "--k", "4", "--eval-episodes", "1",
            "--checkpoint-every", "3", "--quiet"]
    env = {**os.environ, "PYTHONPATH": str(ROOT)}

    def cli(out: Path) -> list[str]:
        return [sys.executable, "-m", "kspin.deep.train", *args, "--out", str(out)]

    full, killed = tmp_path / "full", tmp_path / "killed"
    subprocess.run(cli(full), check=True, env=env, timeout=300, capture_output=True)
    proc = subprocess.Popen(cli(killed), env=env, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    groups = [killed / "groups" / g for g in ("0", "1")]
    wait_until(lambda: all(rows_logged(g / "metrics.csv") >= 4 for g in groups),
               "both groups' 4th update (checkpointed at 3)", proc)
    kids = children(proc.pid)
    assert len(kids) == 2
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    t0 = time.time()
    while any(alive(c) for c in kids) and time.time() - t0 < 10:
        time.sleep(0.05)
    assert not any(alive(c) for c in kids), "a group outlived its killed parent"
    rows = [rows_logged(g / "metrics.csv") for g in groups]
    time.sleep(2.0)  # an orphan would go on logging (an iteration takes ~0.1 s)
    assert [rows_logged(g / "metrics.csv") for g in groups] == rows
    assert all(4 <= r < 25 for r in rows) and not any((g / "policy.pt").exists() for g in groups)
    assert not (killed / "eval.json").exists()
    moved = Path(shutil.copytree(killed, tmp_path / "moved"))  # resumed elsewhere, as after
    res = subprocess.run([sys.executable, "-m", "kspin.deep.train", "--resume", str(moved),
                          "--quiet"], env=env, timeout=300, capture_output=True, text=True)
    assert res.returncode == 0, res.stderr  # a sweep's --unpack into another out
    assert len(read_metrics(full)) == 25
    assert read_metrics(moved) == read_metrics(full)
    assert (json.loads((moved / "eval.json").read_text())
            == json.loads((full / "eval.json").read_text()))


@pytest.fixture(scope="module")
def grouped_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A finished run of two seeds in two seed groups (copied by the tests that change it)."""
    return train(tiny_config(seeds=(0, 1), seed_groups=2,
                             out=str(tmp_path_factory.mktemp("grouped") / "r")))


def test_resume_after_the_groups_finished_merges_and_evaluates(grouped_run: Path,
                                                               tmp_path: Path) -> None:
    """The parent killed after its groups trained: resume starts no group, merges, evaluates
    (in another directory than the one it trained in, as after a sweep's --unpack)."""
    run_dir = Path(shutil.copytree(grouped_run, tmp_path / "moved"))
    want = {n: (run_dir / n).read_bytes() for n in ("metrics.csv", "eval.json")}
    for n in ("metrics.csv", "policy.pt", "eval.json"):
        (run_dir / n).unlink()
    mtimes = [(run_dir / "groups" / g / "checkpoint.pt").stat().st_mtime_ns for g in "01"]
    train(resume=run_dir)
    assert [(run_dir / "groups" / g / "checkpoint.pt").stat().st_mtime_ns
            for g in "01"] == mtimes  # no group trained again
    assert read_metrics(run_dir) == [
        {k: v for k, v in r.items() if k not in TIME_COLUMNS} for r in
        csv.DictReader(io.StringIO(want["metrics.csv"].decode()))]
    assert json.loads((run_dir / "eval.json").read_bytes()) == json.loads(want["eval.json"])


def test_rows_a_resumed_group_drops_are_not_in_the_merged_metrics(grouped_run: Path,
                                                                  tmp_path: Path) -> None:
    """Rows a killed group logged past its checkpoint (planted here, with other values, as a
    segment on another CPU would have them) are cut when the group resumes; the run's
    metrics.csv is the groups' files merged once they finish, without those rows, although the
    parent merges while the groups start (before they cut them)."""
    run_dir = Path(shutil.copytree(grouped_run, tmp_path / "r"))
    want = read_metrics(run_dir)
    for n in ("metrics.csv", "policy.pt", "eval.json"):
        (run_dir / n).unlink()
    for g in "01":
        gdir = run_dir / "groups" / g
        (gdir / "policy.pt").unlink()
        rows = list(csv.DictReader(io.StringIO((gdir / "metrics.csv").read_text())))
        last = rows[-1]
        stale = {k: (str(int(v) + 1) if k in ("update", "global_step") else
                     v if v.lstrip("-").isdigit() else "-1.5") for k, v in last.items()}
        with open(gdir / "metrics.csv", "a", newline="") as f:
            csv.DictWriter(f, fieldnames=list(rows[-1])).writerow(stale)
    train(resume=run_dir)
    assert read_metrics(run_dir) == want


def test_stale_or_edited_groups_are_refused(grouped_run: Path, tmp_path: Path) -> None:
    out = tmp_path / "r"
    (out / "groups" / "0").mkdir(parents=True)
    with pytest.raises(ValueError, match=r"already holds a run \(groups\)"):
        train(tiny_config(seeds=(0, 1), seed_groups=2, out=str(out)))
    run_dir = Path(shutil.copytree(grouped_run, tmp_path / "ok"))
    (run_dir / "eval.json").unlink()
    gcfg = run_dir / "groups" / "1" / "config.json"
    d = json.loads(gcfg.read_text())
    d["learning_rate"] = 1e-3  # the group trained with another config than the run's
    gcfg.write_text(json.dumps(d))
    with pytest.raises(ValueError, match="groups/1/config.json is not group 1 of this run"):
        train(resume=run_dir)


def test_a_group_failing_at_setup_is_a_clear_error(tmp_path: Path,
                                                   monkeypatch: pytest.MonkeyPatch) -> None:
    import kspin.deep.seed_groups as sg

    started: list[subprocess.Popen] = []

    def start(gdir: Path, threads: int) -> subprocess.Popen:
        code = ("import sys, time; sys.exit('OSError: not enough disk space')" if
                gdir.name == "0" else "import time; time.sleep(60)")
        with open(gdir / sg.GROUP_LOG, "ab") as log:
            p = subprocess.Popen([sys.executable, "-c", code], stderr=log)
        started.append(p)
        return p

    monkeypatch.setattr(sg, "_start", start)
    with pytest.raises(ValueError, match=r"seed_groups: group 0 \(seeds \[0\]\) exited "
                                         r"with status 1 before training: OSError: not "
                                         r"enough disk space"):
        train(tiny_config(seeds=(0, 1), seed_groups=2, out=str(tmp_path / "r")))
    assert all(p.poll() is not None for p in started)  # the other group was stopped


def test_partial_last_rows_are_not_read(tmp_path: Path) -> None:
    from kspin.deep.seed_groups import _read_rows

    path = tmp_path / "metrics.csv"
    path.write_text("update,global_step,x\n1,64,0.5\n2,128,0.2")  # row 2 still being written
    assert _read_rows(path) == [{"update": "1", "global_step": "64", "x": "0.5"}]
    path.write_text("update,global_step,x\n1,64,0.5\n2,12\n")  # a row short of fields
    assert len(_read_rows(path)) == 1


def test_runs_pool_across_groups_and_with_runs_from_before_the_new_fields() -> None:
    from kspin.deep.results import comparison_key

    new = tiny_config(seed_groups=2).to_dict()
    old = {k: v for k, v in tiny_config().to_dict().items()
           if k not in ("seed_groups", "precision")}
    assert comparison_key(new) == comparison_key(old)
    assert comparison_key(tiny_config(precision="bf16").to_dict()) != comparison_key(old)


def test_a_run_written_before_these_fields_existed_resumes(tmp_path: Path) -> None:
    """A checkpoint and config.json without ``seed_groups`` and ``precision`` (written by an
    earlier version) resume with the defaults, as config.json reads."""
    from kspin.deep.checkpoint import CHECKPOINT, load_checkpoint

    out = tmp_path / "old"
    cfg = tiny_config(total_steps=192, checkpoint_every=1, out=str(out))
    full = train(tiny_config(total_steps=192, out=str(tmp_path / "full")))
    run_dir = train(cfg)
    (run_dir / "eval.json").unlink()
    (run_dir / "policy.pt").unlink()
    state = load_checkpoint(run_dir)
    for d in (state["config"],):
        d.pop("seed_groups")
        d.pop("precision")
    torch.save(state, run_dir / CHECKPOINT)
    saved = json.loads((run_dir / "config.json").read_text())
    saved.pop("seed_groups")
    saved.pop("precision")
    (run_dir / "config.json").write_text(json.dumps(saved))
    train(resume=run_dir)
    assert read_metrics(run_dir) == read_metrics(full)
    assert (json.loads((run_dir / "eval.json").read_text())
            == json.loads((full / "eval.json").read_text()))


def test_comparison_key_keeps_dhns_window_keys_and_reads_0_as_0_0() -> None:
    """DHN has no lam: its K and D2 settings are its loss, so two DHN setups with other K
    are two arms; a setting written 0 in one config and 0.0 in another is one setting
    (whole numbers in lists too), while True stays apart from 1."""
    from kspin.deep.algos import DHNConfig
    from kspin.deep.results import comparison_key

    a = DHNConfig(env_id="FrozenLake8x8-v1", k=16).to_dict()
    assert comparison_key(a) != comparison_key({**a, "k": 8})
    assert comparison_key(a) != comparison_key({**a, "keep_fraction": 0.5})
    ppo = tiny_config(lam=0.0).to_dict()
    assert comparison_key(ppo) == comparison_key({**ppo, "ent_coef": 0})
    assert comparison_key(ppo) == comparison_key({**ppo, "hidden_sizes": [16.0, 16.0]})
    assert comparison_key(ppo) != comparison_key({**ppo, "norm_adv": 1})
    assert comparison_key(ppo) == comparison_key({**ppo, "k": 99})  # lam = 0: K is no setting
