"""Every file kspin reads from a run directory is data: checkpoints and policies load with
``weights_only=True`` (numpy arrays allowed, nothing that runs code), env ids are checked
before Gymnasium could import anything, and the simulator state is MuJoCo's own arrays."""

from __future__ import annotations

import csv
import dataclasses
import io
import json
import pickle
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from kspin.deep import load_policy, train
from kspin.deep import run as run_mod
from kspin.deep.algorithm import TIME_COLUMNS
from kspin.deep.checkpoint import CHECKPOINT, load_data_file, upgrade
from kspin.deep.envs import EnvSet, check_env_id, make_env, set_mjdata_state

from .deep_helpers import tiny_config

TASKS = ("Hopper-v5", "HalfCheetah-v5", "Walker2d-v5", "Swimmer-v5", "Ant-v5", "Humanoid-v5")


def read_metrics(run_dir: Path) -> list[dict[str, str]]:
    with open(run_dir / "metrics.csv") as f:
        return list(csv.DictReader(f))


class Planted:
    """Unpickling this creates ``path``: the proof that a load ran code."""

    def __init__(self, path: Path) -> None:
        self.path = str(path)

    def __reduce__(self):
        return (open, (self.path, "w"))


@pytest.mark.parametrize("task", TASKS)
def test_env_state_as_arrays_continues_bit_for_bit(task: str, tmp_path: Path) -> None:
    """get_state -> a weights_only torch file -> set_state on fresh envs: the next 200 steps
    (episodes ending and resetting included) equal the original's, on all six tasks."""
    rng = np.random.default_rng(0)
    a = EnvSet(task, (3,), 2, 1000)
    a.reset_all()
    for _ in range(30):
        a.step(rng.uniform(a.low, a.high, size=(1, 2, a.act_dim)))
    buf = io.BytesIO()
    torch.save(a.get_state(), buf)
    path = tmp_path / "state.pt"
    path.write_bytes(buf.getvalue())
    state = load_data_file(path, "checkpoint", "a checkpoint")
    b = EnvSet(task, (3,), 2, 1000)
    b.reset_all()
    b.set_state(state)
    for _ in range(200):
        act = rng.uniform(a.low, a.high, size=(1, 2, a.act_dim))
        oa, ra, ta, ua, fa = a.step(act)
        ob, rb, tb, ub, fb = b.step(act)
        assert np.array_equal(oa, ob) and np.array_equal(ra, rb)
        assert np.array_equal(ta, tb) and np.array_equal(ua, ub) and fa.keys() == fb.keys()


def _stop_after(n: int):
    """A ``train`` callback that stops the run after iteration ``n`` (resumable, as a kill)."""
    return lambda progress: progress.update < n


def test_a_planted_pickle_in_a_checkpoint_is_refused_and_runs_nothing(tmp_path):
    out = tmp_path / "run"
    train(tiny_config(out=str(out), checkpoint_every=1), callback=_stop_after(2))
    marker = tmp_path / "ran"
    state = load_data_file(out / CHECKPOINT, "checkpoint", "ours")
    state["algo"]["planted"] = Planted(marker)
    torch.save(state, out / CHECKPOINT)
    with pytest.raises(ValueError, match=rf"checkpoint: {out / CHECKPOINT} was refused: it "
                       r"holds objects other than tensors, arrays and plain values"):
        train(resume=out)
    assert not marker.exists()
    (out / CHECKPOINT).write_bytes((out / CHECKPOINT).read_bytes()[:1000])  # truncated
    with pytest.raises(ValueError, match=r"checkpoint: .* was refused: it is not a complete"):
        train(resume=out)


def test_an_env_id_naming_a_module_is_refused_before_it_is_imported(tmp_path, monkeypatch):
    out = train(tiny_config(out=str(tmp_path / "run"), eval_episodes=1))
    marker = tmp_path / "imported"
    (tmp_path / "kspin_planted_mod.py").write_text(f"open({str(marker)!r}, 'w').close()\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    cfg = json.loads((out / "config.json").read_text())
    cfg["env_id"] = "kspin_planted_mod:Hopper-v5"
    (out / "config.json").write_text(json.dumps(cfg))
    with pytest.raises(ValueError, match=r"env_id: got 'kspin_planted_mod:Hopper-v5', "
                       r"accepted: a Gymnasium id registered in this process"):
        load_policy(out, 0)
    with pytest.raises(ValueError, match=r"env_id: got 'kspin_planted_mod:Hopper-v5'"):
        tiny_config(env_id="kspin_planted_mod:Hopper-v5").validate()
    assert not marker.exists() and "kspin_planted_mod" not in sys.modules
    with pytest.raises(ValueError, match=r"env_id: got 'Hopper-v99'"):
        make_env("Hopper-v99")
    assert check_env_id("Hopper-v5") == "Hopper-v5"


def _as_format_2(path: Path) -> None:
    """Rewrite a checkpoint as kspin wrote it before format 3: pickled MjData."""
    state = torch.load(path, weights_only=False)  # noqa: S614 - our own file
    for st in state["envs"]["envs"]:
        env = make_env("Hopper-v5")
        env.reset(seed=0)
        set_mjdata_state(env.data, st.pop("mujoco"))
        st["mjdata"] = pickle.dumps(env.data)
    state["format"] = 2
    torch.save(state, path)


def test_an_old_checkpoint_is_refused_with_the_command_that_converts_it(tmp_path):
    """A format-2 checkpoint (pickled simulator state) is refused naming the upgrade command;
    upgraded, it resumes to exactly the uninterrupted run."""
    full = train(tiny_config(seeds=(0, 2), total_steps=320, out=str(tmp_path / "full"),
                             checkpoint_every=2))
    out = tmp_path / "old"
    train(tiny_config(seeds=(0, 2), total_steps=320, out=str(out), checkpoint_every=2),
          callback=_stop_after(3))
    _as_format_2(out / CHECKPOINT)
    with pytest.raises(ValueError, match=r"stores the simulator state as a pickle .* "
                       rf"python -m kspin.deep.checkpoint upgrade {out} --trust-pickles"):
        train(resume=out)
    assert upgrade(out) == [out / CHECKPOINT]
    train(resume=out)
    strip = [{k: v for k, v in r.items() if k not in TIME_COLUMNS}
             for r in read_metrics(out)]
    assert strip == [{k: v for k, v in r.items() if k not in TIME_COLUMNS}
                     for r in read_metrics(full)]
    assert (out / "eval.json").read_text() == (full / "eval.json").read_text()


def test_the_upgrade_command_wants_the_trust_flag(tmp_path, capsys) -> None:
    from kspin.deep.checkpoint import main

    with pytest.raises(SystemExit):
        main(["upgrade", str(tmp_path)])
    assert "--trust-pickles: not given" in capsys.readouterr().err
    assert main(["upgrade", str(tmp_path), "--trust-pickles"]) == 0  # nothing to convert


def _interrupted_ddpg(tmp_path: Path) -> tuple[Path, Path]:
    """A DDPG run stopped after iteration 3 (checkpointed): its directory and replay obs file."""
    from .test_ddpg import tiny_ddpg

    out = tmp_path / "run"
    train(tiny_ddpg(out=str(out), checkpoint_every=1), callback=_stop_after(3))
    return out, next(out.rglob("obs.npy"))


def test_a_truncated_replay_file_is_refused_not_zero_extended(tmp_path) -> None:
    """numpy.memmap would extend a short .npy with zeros; resuming refuses it, naming it."""
    out, obs = _interrupted_ddpg(tmp_path)
    data = obs.read_bytes()
    obs.write_bytes(data[: len(data) // 2])
    with pytest.raises(ValueError, match=rf"replay: {obs} is truncated \({len(data) // 2} "
                       rf"bytes, its header needs {len(data)}\)"):
        train(resume=out)
    assert obs.stat().st_size == len(data) // 2  # left as it was found


def test_a_planted_pickle_in_a_replay_file_is_refused_and_runs_nothing(tmp_path) -> None:
    """A replay .npy whose array holds Python objects (stored as a pickle) is refused on
    resume, naming the file; unpickling it would have created the marker."""
    out, obs = _interrupted_ddpg(tmp_path)
    marker = tmp_path / "ran"
    np.save(obs, np.array([Planted(marker)], dtype=object), allow_pickle=True)
    with pytest.raises(ValueError, match=rf"replay: got a checkpoint of 300 stored transitions "
                       rf"per seed, but {obs} was missing or not a float32 array"):
        train(resume=out)
    assert not marker.exists()


def test_a_planted_pickle_in_agreement_npz_is_refused_and_runs_nothing(tmp_path) -> None:
    from kspin.deep.agreement import recompute

    marker = tmp_path / "ran"
    npz = tmp_path / "agreement.npz"
    np.savez(npz, arm_names=np.array([Planted(marker)], dtype=object))
    with pytest.raises(ValueError, match=rf"npz: {npz} holds Python objects \(a pickle\), "
                       "which are never loaded; accepted: the agreement.npz"):
        recompute(npz, "ppo")
    assert not marker.exists()


def test_a_config_json_missing_a_field_is_refused_naming_it(tmp_path) -> None:
    """A run writes every field; a config.json without one would silently take the default
    (another run than the one the directory holds)."""
    from kspin.deep.registry import read_config

    out = train(tiny_config(out=str(tmp_path / "run"), eval_episodes=0))
    cfg = json.loads((out / "config.json").read_text())
    del cfg["gamma"]
    (out / "config.json").write_text(json.dumps(cfg))
    with pytest.raises(ValueError, match=r"run_dir: .*config.json has no \['gamma'\]"):
        read_config(out)
    cfg["hidden_sizes"] = "big"
    cfg["gamma"] = 0.99
    (out / "config.json").write_text(json.dumps(cfg))
    with pytest.raises(ValueError, match=r"hidden_sizes"):
        load_policy(out, 0)


def test_a_full_disk_while_checkpointing_keeps_the_previous_checkpoint(tmp_path, monkeypatch):
    """ENOSPC while a checkpoint is written is reported as such, naming the file; the
    previous checkpoint and nothing else is left (no half-written temporary file)."""
    import errno
    import os

    from kspin.deep import checkpoint as ck

    path = tmp_path / "checkpoint.pt"
    ck.atomic_torch_save(path, {"update": 1})
    before = path.read_bytes()

    def full(fd):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(ck.os, "fsync", full)
    with pytest.raises(ck.DiskFullError, match=rf"no space left on the device of {path} while "
                       r"writing it \(\d+ bytes, \d+ free\); its previous version is intact"):
        ck.atomic_torch_save(path, {"update": 2})
    assert path.read_bytes() == before and sorted(os.listdir(tmp_path)) == ["checkpoint.pt"]


def test_two_writers_of_one_file_do_not_share_a_temporary_file(tmp_path) -> None:
    """Two processes writing one file (two sweeps on one out, say, both updating index.json)
    each write a temporary file of their own: every write lands whole, none fails for a
    temporary file the other moved away, and none is left behind."""
    import os
    import threading

    from kspin.deep import checkpoint as ck

    path, errors = tmp_path / "index.json", []

    def writer(tag: str) -> None:
        try:
            for i in range(200):
                ck.atomic_write_json(path, {"by": tag, "i": i, "pad": tag * 2000})
        except Exception as exc:  # noqa: BLE001 - any failure is the finding
            errors.append(exc)

    threads = [threading.Thread(target=writer, args=(t,)) for t in "ab"]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert errors == []
    got = json.loads(path.read_text())
    assert got["pad"] == got["by"] * 2000 and got["i"] == 199
    assert sorted(os.listdir(tmp_path)) == ["index.json"]


def test_the_disk_check_counts_the_checkpoints(tmp_path, monkeypatch) -> None:
    """A run refuses to start where two of its final checkpoints, the policy and the metrics
    would not fit, before config.json is written (the rerun with room works); the estimate
    is at least the size of the checkpoint the run then writes."""
    import collections
    import shutil

    usage = collections.namedtuple("usage", "total used free")
    cfg = tiny_config(seeds=(0, 1), total_steps=128, checkpoint_every=1)
    free = {"n": 10_000}
    room = shutil.disk_usage(tmp_path).free
    monkeypatch.setattr(run_mod.shutil, "disk_usage", lambda p: usage(0, 0, free["n"]))
    out = tmp_path / "r"
    with pytest.raises(ValueError, match=rf"out: {out} is on a disk with 10000 bytes free; "
                       r"the run's checkpoints \(about (\d+) bytes, two at a time while one "
                       r"is replaced\), policy file and metrics need about \d+; accepted: a "
                       r"run directory on a disk with room") as err:
        train(dataclasses.replace(cfg, out=str(out)))
    assert not (out / "config.json").exists()
    estimate = int(str(err.value).split("about ")[1].split(" ")[0])
    free["n"] = room
    train(dataclasses.replace(cfg, out=str(out)))
    assert (out / CHECKPOINT).stat().st_size <= estimate


def test_replay_files_are_reserved_when_created(tmp_path, monkeypatch) -> None:
    """New replay files get their blocks at once (no SIGBUS when another writer fills the
    disk later); no room is an error naming the file."""
    import errno

    from kspin.deep import replay
    from kspin.deep.replay import ReplayBuffer

    buf = ReplayBuffer(2, 1000, 5, 2, tmp_path / "r")
    st = (tmp_path / "r" / "obs.npy").stat()
    assert st.st_blocks * 512 >= st.st_size  # allocated, not sparse
    assert buf.arrays["obs"].shape == (2, 1000, 5)

    def full(fd, offset, size):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(replay.os, "posix_fallocate", full)
    with pytest.raises(ValueError, match=r"replay: no space left on the device of .*obs.npy"):
        ReplayBuffer(2, 1000, 5, 2, tmp_path / "r2")
