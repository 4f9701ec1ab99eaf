"""Sweeps: spec parsing and refusals, grid expansion, the spec of the docs as written, resume
after a kill, no recomputation, the lock, failed points, the Ray backend."""

from __future__ import annotations

import csv
import fcntl
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from killed_runs import alive, children, rows_logged, wait_until
from sweep_specs import tiny_spec

from kspin.deep.sweep import (
    FAILED,
    LOCK,
    POINT,
    main,
    parse_spec,
    point_status,
    run_local,
    run_point,
    run_serial,
)

ROOT = Path(__file__).resolve().parents[2]
TIME_COLUMNS = ("time/elapsed_s", "charts/SPS")

TINY = tiny_spec("{out}", "{steps}", grid="lam = [0.0, 0.125]\n")


def write_spec(tmp: Path, text: str, name: str = "spec.toml") -> Path:
    path = tmp / name
    path.write_text(text)
    return path


def rows(point_dir: Path) -> list[dict[str, str]]:
    with open(point_dir / "metrics.csv") as f:
        return [{k: v for k, v in r.items() if k not in TIME_COLUMNS} for r in csv.DictReader(f)]


# ------------------------------------------------------------------------------ parsing
def test_grid_expands_to_one_point_per_combination(tmp_path: Path) -> None:
    spec = parse_spec(write_spec(tmp_path, """
out = "o"
seeds = [3]
[base]
algo = "ppo"
env = "Pendulum-v1"
total_steps = 2048
[grid]
lam = [0.0, 0.5]
k = [4, 8, 16]
"""), jobs=2)
    assert [p.name for p in spec.points] == [f"lam={lam},k={k}" for lam in ("0.0", "0.5")
                                            for k in (4, 8, 16)]
    p = spec.points[4]
    assert p.config.lam == 0.5 and p.config.k == 8 and p.config.seeds == (3,)
    assert p.config.env_id == "Pendulum-v1" and p.dir == Path("o") / "lam=0.5,k=8"
    assert p.config.out == str(p.dir) and p.config.quiet is True
    assert p.config.torch_threads >= 1  # cpus // jobs


def test_arms_are_crossed_with_the_grid(tmp_path: Path) -> None:
    spec = parse_spec(write_spec(tmp_path, """
out = "o"
seeds = [0]
[base]
env = "Pendulum-v1"
total_steps = 2048
[grid]
k = [4, 8]
[[arms]]
name = "ppo"
lam = 0.0
[[arms]]
name = "authors"
lam = 0.015625
h_reward_norm = "minmax"
h_gamma = 0.8
"""))
    assert [p.name for p in spec.points] == ["ppo,k=4", "ppo,k=8", "authors,k=4", "authors,k=8"]
    c = spec.points[3].config
    assert (c.lam, c.h_reward_norm, c.h_gamma, c.k) == (0.015625, "minmax", 0.8, 8)
    assert spec.points[0].config.h_reward_norm == "none"
    assert spec.points[3].grid_values == {"lam": 0.015625, "h_reward_norm": "minmax",
                                          "h_gamma": 0.8, "k": 8}


@pytest.mark.parametrize(("text", "message"), [
    ('out = "o"\n[[arms]]\nname = "a"\nlamda = 1.0', r"arms.lamda: got 1.0, accepted: a "
                                                    r"field of PPOConfig"),
    ('out = "o"\n[[arms]]\nlam = 0.0\n[[arms]]\nlam = 0.1', r"arms.name: got \[None, None\], "
                                                           r"accepted: a non-empty name"),
    ('out = "o"\n[grid]\nlam = [0.0]\n[[arms]]\nlam = 0.1', r"arms.lam: got 0.1, accepted: a "
                                                          r"field that is not also in \[grid\]"),
    ('out = "o"\nbogus = 1', r"spec: got 'bogus', accepted: top-level keys"),
    ('seeds = [0]', r"out: got None, accepted: a non-empty directory path"),
    ('out = "o"\n[base]\nlamda = 0.1', r"base.lamda: got 0.1, accepted: a field of PPOConfig"),
    ('out = "o"\n[grid]\nlamda = [0.1]', r"grid.lamda: got 0.1, accepted: a field of"),
    ('out = "o"\n[grid]\nlam = 0.1', r"grid.lam: got 0.1, accepted: a non-empty list"),
    ('out = "o"\n[grid]\nlam = [0.1, -1.0]', r"point lam=-1.0: lam: got -1.0, accepted: a float"),
    ('out = "o"\n[base]\nalgo = "nosuch"', r"algo: got 'nosuch', accepted: one of the --algo names"),
    ('out = "o"\n[base]\npreset = "x"', r"preset: got 'x', accepted: one of \['cleanrl', "),
    ('out = "o"\n[base]\nalgo = "ddpg"\nclip_coef = 0.1', r"base.clip_coef: got 0.1, "
                                                          r"accepted: a field of DDPGConfig"),
    ('out = "o"\nnum_cpus = 0', r"num_cpus: got 0, accepted: an int >= 1"),
    ('out = "o"\nbase = 1', r"base: got 1, accepted: a TOML table"),
    ('out = [1', r"spec: got '.*spec.toml', accepted: valid TOML"),
    ('out = "o"\n[[arms]]\nname = "ppo/h"\nlam = 0.1', r"arms.name: got 'ppo/h', accepted: "
                                                      r"point names that are one directory"),
    ('out = "o"\n[[arms]]\nname = ".."\nlam = 0.1', r"arms.name: got '..', accepted: point"),
])
def test_bad_specs_are_refused_before_anything_starts(text: str, message: str,
                                                      tmp_path: Path) -> None:
    with pytest.raises(ValueError, match=message):
        parse_spec(write_spec(tmp_path, text))
    assert not (tmp_path / "o").exists()


def test_cli_refuses_a_bad_spec_with_exit_status_2(tmp_path: Path, capsys) -> None:
    assert main([str(write_spec(tmp_path, 'out = "o"\n[base]\nk = 0'))]) == 2
    assert "error: point base: k: got 0, accepted: an int >= 1" in capsys.readouterr().err


# ------------------------------------------------------------------------------ running
def test_the_documented_spec_runs_and_a_done_sweep_is_not_recomputed(tmp_path: Path,
                                                                      capsys) -> None:
    spec = write_spec(tmp_path, f"""
out = "{tmp_path / 'runs/tiny'}"
seeds = [0, 1]
[base]
preset = "cleanrl"
env = "Hopper-v5"
total_steps = 4096
eval_episodes = 2
[grid]
lam = [0.0, 0.015625]
""")
    assert main([str(spec), "--jobs", "2", "--quiet"]) == 0
    out = tmp_path / "runs/tiny"
    index = json.loads((out / "index.json").read_text())
    assert [p["name"] for p in index["points"]] == ["lam=0.0", "lam=0.015625"]
    for p in index["points"]:
        assert p["status"] == "done" and p["summary"]["n_seeds"] == 2
        assert p["config"]["lam"] in (0.0, 0.015625) and p["config"]["minibatch_size"] == 64
        ev = json.loads((out / p["dir"] / "eval.json").read_text())
        assert p["summary"]["per_seed_means"]["1"] == pytest.approx(ev["seeds"]["1"]["mean"])
    mtimes = {f: f.stat().st_mtime_ns for f in out.glob("*/metrics.csv")}
    capsys.readouterr()
    t0 = time.perf_counter()
    assert main([str(spec), "--jobs", "2"]) == 0
    assert time.perf_counter() - t0 < 15  # validation only: nothing is trained again
    assert {f: f.stat().st_mtime_ns for f in out.glob("*/metrics.csv")} == mtimes
    assert main([str(spec), "--status"]) == 0
    assert capsys.readouterr().out.split("\n")[-3:-1] == ["done        lam=0.0",
                                                          "done        lam=0.015625"]
    # --archive: the finished points' summaries, readable like the runs themselves
    from kspin.deep.results import find_runs

    dest = tmp_path / "archive"
    assert main([str(spec), "--archive", str(dest)]) == 0
    archived, original = find_runs([dest]), find_runs([out])
    assert [r.path.name for r in archived] == [r.path.name for r in original]
    for a, o in zip(archived, original, strict=True):
        assert a.config == o.config and a.eval == o.eval
        assert not (a.path / "policy.pt").exists() and not (a.path / "checkpoint.pt").exists()
        assert "losses/value_loss" not in a.metrics
        for col in ("update", "global_step"):  # counters exactly
            np.testing.assert_array_equal(a.metrics[col], o.metrics[col])
        for col in ("charts/episodic_return/seed_1", "charts/hvalue/seed_0"):
            np.testing.assert_allclose(a.metrics[col], o.metrics[col], rtol=1e-5)
        with open(a.path / "metrics.csv") as f:  # every cell a number, as in a run's file
            cells = [v for r in csv.DictReader(f) for v in r.values()]
        assert cells and all(v.strip() for v in cells)
        [float(v) for v in cells]
    from kspin.deep.results import archive_run

    first = original[0].path
    with pytest.raises(ValueError, match="dest: got"):
        archive_run(first, first)
    with pytest.raises(ValueError, match="columns: got"):
        archive_run(first, tmp_path / "x", columns="global_step")
    # whole numbers past 6 digits stay exact
    big = tmp_path / "big"
    big.mkdir()
    (big / "config.json").write_text((first / "config.json").read_text())
    (big / "metrics.csv").write_text("update,global_step,charts/episodic_return\n"
                                     "1,1001472,123.4567891\n")
    rec = find_runs([archive_run(big, tmp_path / "big_archive")])[0]
    assert rec.metrics["global_step"][0] == 1001472
    assert rec.metrics["charts/episodic_return"][0] == pytest.approx(123.457, abs=1e-9)
    # eval.json comes last: an archive cut off before it (here a metrics.csv that cannot be
    # read) is not a finished run, and an earlier archive's eval.json goes first
    again = tmp_path / "again"
    archive_run(first, again)
    assert (again / "eval.json").is_file()
    (first / "metrics.csv").rename(first / "metrics.kept")
    (first / "metrics.csv").write_text("update,global_step\n1,oops\n")
    with pytest.raises(ValueError):
        archive_run(first, again)
    (first / "metrics.kept").replace(first / "metrics.csv")
    assert (again / "config.json").is_file() and not (again / "eval.json").exists()
    # another run archived over it leaves nothing of the earlier one: no policy.pt where it
    # copies none, no metrics.csv where it keeps no column; a generator of columns is read once
    (again / "policy.pt").write_bytes(b"an earlier run's policy")
    archive_run(first, again, columns=(c for c in ("update", "global_step")))
    assert not (again / "policy.pt").exists()
    assert (again / "metrics.csv").read_text().splitlines()[0] == "update,global_step"
    archive_run(first, again, columns=["no_such_column"])
    assert not (again / "metrics.csv").exists() and (again / "eval.json").is_file()


def test_several_specs_run_as_one_queue(tmp_path: Path, capsys) -> None:
    a = write_spec(tmp_path, TINY.format(out=tmp_path / "a", steps=128), "a.toml")
    b = write_spec(tmp_path, TINY.format(out=tmp_path / "b", steps=128)
                   .replace("lam = [0.0, 0.125]", "lam = [0.0]"), "b.toml")
    bad = write_spec(tmp_path, TINY.format(out=tmp_path / "c", steps=128)
                     .replace("k = 4", "kk = 4"), "bad.toml")
    # every spec is validated before anything runs
    assert main([str(a), str(bad), "--jobs", "2", "--quiet"]) == 2
    assert "base.kk" in capsys.readouterr().err and not (tmp_path / "a").exists()
    # the same point directory named by two specs is run once
    from kspin.deep.sweep import _todo
    twice = _todo([parse_spec(a, jobs=2), parse_spec(a, jobs=2)], retry_failed=False)
    assert [p.name for _, p in twice] == ["lam=0.0", "lam=0.125"]

    assert main([str(a), str(b), "--backend", "serial", "--quiet"]) == 0
    for d in (tmp_path / "a" / "lam=0.0", tmp_path / "a" / "lam=0.125", tmp_path / "b" / "lam=0.0"):
        assert point_status(d)[0] == "done"
    for out in ("a", "b"):  # each spec keeps its own index
        index = json.loads((tmp_path / out / "index.json").read_text())
        assert all(p["status"] == "done" for p in index["points"])
    # the same seeds and config in two specs: the same results
    assert rows(tmp_path / "a" / "lam=0.0") == rows(tmp_path / "b" / "lam=0.0")
    capsys.readouterr()
    assert main([str(a), str(b), "--status"]) == 0
    assert capsys.readouterr().out.split("\n")[:-1] == [
        f"# {a}", "done        lam=0.0", "done        lam=0.125", f"# {b}",
        "done        lam=0.0"]
    assert main([str(a), str(b), "--archive", str(tmp_path / "x")]) == 2
    assert "one spec with --archive" in capsys.readouterr().err


def test_archived_points_count_as_done_on_a_new_machine(tmp_path: Path, capsys,
                                                       monkeypatch) -> None:
    """A spec's ``archive`` (relative to the working directory, as the campaign's are):
    points finished and archived are not run again once their run directories are gone (a
    fresh clone); a spec edited after archiving is refused."""
    monkeypatch.chdir(tmp_path)
    text = TINY.format(out="runs", steps=128).replace(
        "seeds = [0, 1]", 'archive = "kept"\nseeds = [0, 1]')
    spec = write_spec(tmp_path, text)
    assert main([str(spec), "--backend", "serial", "--quiet"]) == 0
    capsys.readouterr()
    assert main([str(spec), "--archive"]) == 0  # no DEST: the spec's archive
    assert capsys.readouterr().out.split("\n")[0] == "archived    lam=0.0 -> kept/lam=0.0"
    import shutil

    from kspin.deep.results import find_runs

    shutil.rmtree(tmp_path / "runs" / "lam=0.125")  # its run directory lost
    assert main([str(spec), "--status"]) == 0
    assert capsys.readouterr().out.split("\n")[:2] == ["done        lam=0.0",
                                                       "archived    lam=0.125"]
    t0 = time.perf_counter()
    assert main([str(spec), "--backend", "serial", "--quiet"]) == 0  # nothing trained again
    assert time.perf_counter() - t0 < 15 and not (tmp_path / "runs" / "lam=0.125").exists()
    index = json.loads((tmp_path / "runs" / "index.json").read_text())
    kept = json.loads((tmp_path / "kept" / "lam=0.125" / "eval.json").read_text())
    p = index["points"][1]
    assert p["status"] == "archived"
    assert p["archived_dir"] == str((tmp_path / "kept" / "lam=0.125").resolve())
    assert p["summary"]["per_seed_means"]["1"] == pytest.approx(kept["seeds"]["1"]["mean"])
    # readers given the sweep directory find the archived copy of the lost point
    assert sorted(r.path.resolve() for r in find_runs([tmp_path / "runs"])) == sorted([
        (tmp_path / "runs" / "lam=0.0").resolve(), (tmp_path / "kept" / "lam=0.125").resolve()])
    capsys.readouterr()
    assert main([str(spec), "--archive"]) == 0
    assert capsys.readouterr().out.split("\n")[1] == "archived    lam=0.125 (kept: kept/lam=0.125)"
    assert main([str(spec), "--archive", str(tmp_path / "other")]) == 0
    assert capsys.readouterr().out.split("\n")[1] == (
        "archived    lam=0.125 (only in kept/lam=0.125; not copied)")
    # a partial run left in out (failed or interrupted) does not hide the finished copy
    (tmp_path / "runs" / "lam=0.125").mkdir()
    (tmp_path / "runs" / "lam=0.125" / FAILED).write_text('{"error": "killed"}')
    assert [ln for ln in _status(spec) if "lam=0.125" in ln] == ["archived    lam=0.125"]
    shutil.copy(tmp_path / "kept" / "lam=0.125" / "config.json",  # started again, cut off
                tmp_path / "runs" / "lam=0.125" / "config.json")
    main([str(spec), "--status"])  # the index, as a sweep leaves it
    capsys.readouterr()
    assert (tmp_path / "kept" / "lam=0.125").resolve() in [
        r.path.resolve() for r in find_runs([tmp_path / "runs"])]  # the finished copy
    (tmp_path / "runs" / "lam=0.125" / "config.json").unlink()
    # bookkeeping may change (where it runs, how often it checkpoints, how seeds are grouped)
    write_spec(tmp_path, text.replace("checkpoint_every = 1", "checkpoint_every = 3\n"
                                      "seed_groups = 2"))
    assert [ln for ln in _status(spec) if "lam=0.125" in ln] == ["archived    lam=0.125"]
    # the setup or the seeds may not: the archived result is not the edited spec's point
    for old, new, key in (("total_steps = 128", "total_steps = 192", "total_steps=128"),
                          ("seeds = [0, 1]", "seeds = [0, 2]", "seeds=[0, 1]")):
        write_spec(tmp_path, text.replace(old, new))
        assert main([str(spec), "--status"]) == 2
        err = capsys.readouterr().err
        assert "point lam=0.0: got" in err and f"differs in {key} (spec: " in err, err
    write_spec(tmp_path, text.replace('archive = "kept"', "archive = 3"))
    assert main([str(spec), "--status"]) == 2
    assert "archive: got 3, accepted: a non-empty directory path" in capsys.readouterr().err
    assert main(["--archive", str(spec)]) == 2  # the spec taken for DEST
    assert "archive: got" in capsys.readouterr().err
    write_spec(tmp_path, TINY.format(out="runs", steps=128))
    assert main([str(spec), "--archive"]) == 2
    assert "--archive DEST, or an 'archive' key" in capsys.readouterr().err


def _status(spec: Path) -> list[str]:
    from kspin.deep.sweep import status_lines

    return status_lines(parse_spec(spec))


@pytest.mark.slow  # ~50 s of processes; the default suite moves an interrupted sweep
# (tests/deep/test_sweep_move.py) and kills PPO's and DDPG's runs themselves
def test_a_killed_sweep_resumes_and_ends_like_an_uninterrupted_one(tmp_path: Path) -> None:
    full = write_spec(tmp_path, TINY.format(out=tmp_path / "full", steps=1280), "full.toml")
    killed = write_spec(tmp_path, TINY.format(out=tmp_path / "killed", steps=1280), "k.toml")
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    cmd = [sys.executable, "-m", "kspin.deep.sweep", "--jobs", "2", "--quiet"]
    subprocess.run([*cmd, str(full)], check=True, env=env, timeout=300, capture_output=True)
    proc = subprocess.Popen([*cmd, str(killed)], env=env, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL, start_new_session=True)
    names = ("lam=0.0", "lam=0.125")
    wait_until(lambda: all(rows_logged(tmp_path / "killed" / n / "metrics.csv") >= 5
                           for n in names), "both points' 5th update", proc)
    os.killpg(proc.pid, signal.SIGKILL)  # the scheduler and its workers, part-way
    proc.wait()
    t0 = time.time()  # the workers' locks go with them, once the kernel has ended them
    while "running" in [point_status(tmp_path / "killed" / n)[0] for n in names]:
        assert time.time() - t0 < 30, "a killed worker still holds its lock"
        time.sleep(0.05)
    status = [point_status(tmp_path / "killed" / n)[0] for n in names]
    assert status == ["interrupted", "interrupted"], status
    assert all(5 <= len(rows(tmp_path / "killed" / n)) < 20 for n in names)
    res = subprocess.run([*cmd, str(killed)], env=env, timeout=300, capture_output=True,
                         text=True)
    assert res.returncode == 0, res.stderr
    for name in names:
        a, b = tmp_path / "full" / name, tmp_path / "killed" / name
        assert rows(a) == rows(b) and len(rows(a)) == 20
        assert json.loads((a / "eval.json").read_text()) == json.loads(
            (b / "eval.json").read_text())


def test_a_locked_point_is_not_run_twice(tmp_path: Path) -> None:
    spec = parse_spec(write_spec(tmp_path, TINY.format(out=tmp_path / "o", steps=128)), jobs=1)
    held = spec.points[0].dir
    held.mkdir(parents=True)
    with open(held / LOCK, "a") as fh:  # another sweep's worker holds this point
        fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        assert point_status(held)[0] == "running"
        run_serial(spec, quiet=True)
        assert point_status(held)[0] == "running" and not (held / "config.json").exists()
        assert point_status(spec.points[1].dir)[0] == "done"
        assert run_point(held) == "running"
    assert point_status(held)[0] == "pending"
    run_serial(spec, quiet=True)
    assert point_status(held)[0] == "done"


def test_a_worker_waits_out_a_status_probe_and_probes_do_not_block_each_other(
        tmp_path: Path) -> None:
    """A probe (status, index) holds a point's lock only shared and for a moment: two probes
    at once both see the point free, and a worker that starts during a probe's moment waits
    it out and trains the point instead of leaving it as "running"."""
    import threading

    from kspin.deep.sweep_spec import locked_by_other

    spec = parse_spec(write_spec(tmp_path, TINY.format(out=tmp_path / "o", steps=128)), jobs=1)
    point = spec.points[0].dir
    point.mkdir(parents=True)
    with open(point / LOCK, "a") as fh:  # a probe's shared lock, held a little longer
        fcntl.flock(fh, fcntl.LOCK_SH | fcntl.LOCK_NB)
        assert not locked_by_other(point)  # a second probe is not blocked by the first
        release = threading.Timer(0.5, fcntl.flock, (fh, fcntl.LOCK_UN))
        release.start()
        run_serial(spec, quiet=True)  # its worker waited 0.5 s, then trained the point
        release.join()
    assert point_status(point)[0] == "done"


def test_a_failed_point_is_retried_only_when_asked(tmp_path: Path) -> None:
    spec = parse_spec(write_spec(tmp_path, TINY.format(out=tmp_path / "o", steps=128)), jobs=1)
    bad = spec.points[0].dir
    bad.mkdir(parents=True)
    cfg = spec.points[0].config.to_dict()
    (bad / POINT).write_text(json.dumps({**cfg, "k": 0}))  # fails inside its worker
    assert run_point(bad) == "failed"
    status, err = point_status(bad)
    assert status == "failed" and err == "ValueError: k: got 0, accepted: an int >= 1"
    assert "Traceback" in json.loads((bad / FAILED).read_text())["traceback"]
    run_serial(spec, quiet=True)
    assert point_status(bad)[0] == "failed"  # not retried
    index = json.loads((tmp_path / "o" / "index.json").read_text())
    assert index["points"][0]["status"] == "failed" and index["points"][0]["error"] == err
    run_serial(spec, retry_failed=True, quiet=True)
    assert point_status(bad)[0] == "done" and not (bad / FAILED).exists()


def test_ctrl_c_in_a_serial_sweep_leaves_the_point_interrupted(tmp_path: Path,
                                                               monkeypatch) -> None:
    """KeyboardInterrupt inside a point (Ctrl-C) stops the sweep; the point is interrupted,
    not failed, and the next sweep resumes it to the uninterrupted result."""
    import kspin.deep.sweep as sweep_mod

    ref = parse_spec(write_spec(tmp_path, TINY.format(out=tmp_path / "ref", steps=320), "r.toml"))
    run_serial(ref, quiet=True)
    spec = parse_spec(write_spec(tmp_path, TINY.format(out=tmp_path / "o", steps=320)))
    real = sweep_mod.train

    def ctrl_c_after_2(progress):
        if progress.update == 2:
            raise KeyboardInterrupt
        return True

    monkeypatch.setattr(sweep_mod, "train", lambda cfg=None, resume=None: real(
        cfg, resume=resume, callback=ctrl_c_after_2))
    with pytest.raises(KeyboardInterrupt):
        run_serial(spec, quiet=True)
    first = spec.points[0].dir
    assert point_status(first) == ("interrupted", None) and not (first / FAILED).exists()
    monkeypatch.setattr(sweep_mod, "train", real)
    run_serial(spec, quiet=True)
    for p, q in zip(ref.points, spec.points, strict=True):
        assert rows(q.dir) == rows(p.dir)


@pytest.mark.slow  # ~26 s starting a local Ray; the optional backend (the kspin[ray] extra)
def test_the_ray_backend_runs_a_tiny_grid_on_a_local_ray(tmp_path: Path,
                                                         monkeypatch: pytest.MonkeyPatch) -> None:
    # no token for a Ray on this machine alone, as in tests/deep/test_ray_cluster.py: Ray
    # keeps the auth mode of its first start in a process, so both tests ask for the same
    monkeypatch.setenv("RAY_AUTH_MODE", "disabled")
    ray = pytest.importorskip("ray")
    from kspin.deep.sweep import run_ray

    spec = parse_spec(write_spec(tmp_path, TINY.format(out=tmp_path / "o", steps=128)))
    # address="local": a new local Ray, never a cluster left running on this machine (a
    # ray_current_cluster file, e.g. from tests/deep/test_ray_cluster.py's killed nodes)
    ray.init(address="local", num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        run_ray(spec, address=None, quiet=True)
    finally:
        ray.shutdown()
    index = json.loads((tmp_path / "o" / "index.json").read_text())
    assert [p["status"] for p in index["points"]] == ["done", "done"]
    local = parse_spec(write_spec(tmp_path, TINY.format(out=tmp_path / "l", steps=128), "l.toml"))
    run_local(local, jobs=2, quiet=True)
    for p, q in zip(spec.points, local.points, strict=True):  # the same results either way
        assert rows(p.dir) == rows(q.dir)


def test_max_points_runs_only_the_first_points_still_to_run(tmp_path: Path, capsys) -> None:
    spec = write_spec(tmp_path, TINY.format(out=tmp_path / "o", steps=128))
    serial = ["--backend", "serial", "--quiet"]
    assert main([str(spec), *serial, "--max-points", "1"]) == 1  # one left
    assert capsys.readouterr().out.split("\n")[:2] == ["done        lam=0.0",
                                                       "pending     lam=0.125"]
    assert main([str(spec), *serial, "--max-points", "1"]) == 0  # the next
    assert capsys.readouterr().out.split("\n")[:2] == ["done        lam=0.0",
                                                       "done        lam=0.125"]
    assert main([str(spec), "--max-points", "0"]) == 2
    assert "max-points: got 0, accepted: an int >= 1" in capsys.readouterr().err
    with pytest.raises(ValueError, match="max_points: got True"):
        run_local(parse_spec(spec), jobs=1, max_points=True)


def test_archive_policies_is_a_spec_switch(tmp_path: Path) -> None:
    """``archive_policies = true`` makes ``--archive`` keep each point's policy.pt (tested
    through archive_run in tests/deep/test_agreement.py); anything but a bool is refused."""
    from kspin.deep.sweep import parse_spec

    text = TINY.format(out="runs", steps=128)
    assert parse_spec(write_spec(tmp_path, text)).archive_policies is False
    spec = write_spec(tmp_path, "archive_policies = true\n" + text)
    assert parse_spec(spec).archive_policies is True
    write_spec(tmp_path, 'archive_policies = "yes"\n' + text)
    with pytest.raises(ValueError, match="archive_policies: got 'yes', accepted: true or false"):
        parse_spec(spec)


def test_sweep_edges_are_refused_naming_what_is_wrong(tmp_path: Path) -> None:
    """An arm name that would leave out, two points with one name, an out that is a file,
    and a lock that is not a regular file: each a clear error, nothing hangs."""
    from kspin.deep.sweep_spec import locked_by_other, parse_spec

    text = TINY.format(out=str(tmp_path / "runs"), steps=128)
    for bad in ("../../x", "/abs"):
        spec = write_spec(tmp_path, text + f'\n[[arms]]\nname = "{bad}"\n')
        with pytest.raises(ValueError, match=r"arms.name: got .*accepted: point names that "
                           r"are one directory of out"):
            parse_spec(spec)
    spec = write_spec(tmp_path, text + '\n[[arms]]\nname = "a"\n[[arms]]\nname = "a"\n')
    with pytest.raises(ValueError, match=r"arms.name: got \['a,lam=0.0', 'a,lam=0.125'\], "
                       r"accepted: distinct point names"):
        parse_spec(spec)
    (tmp_path / "file").write_text("")
    spec = write_spec(tmp_path, TINY.format(out=str(tmp_path / "file"), steps=128))
    with pytest.raises(ValueError, match=r"out: got .*file', accepted: a directory"):
        parse_spec(spec)
    point = tmp_path / "point"
    point.mkdir()
    os.mkfifo(point / "sweep.lock")
    with pytest.raises(ValueError, match=r"sweep.lock: got .*it is a FIFO"):
        locked_by_other(point)
    (point / "sweep.lock").unlink()
    (point / "sweep.lock").symlink_to(tmp_path / "file")
    with pytest.raises(ValueError, match=r"sweep.lock: got .*it is a symlink"):
        locked_by_other(point)
    (point / "sweep.lock").unlink()
    (point / "sweep.lock").mkdir()
    with pytest.raises(ValueError, match=r"sweep.lock: got .*it is a directory"):
        locked_by_other(point)


@pytest.mark.slow
def test_killing_the_driver_alone_ends_its_workers(tmp_path: Path) -> None:
    """SIGKILL to the local backend's driver only (not its process group): its workers die
    with it (PR_SET_PDEATHSIG) instead of training on as orphans holding the points' locks,
    and the points resume as interrupted."""
    spec = write_spec(tmp_path, TINY.format(out=tmp_path / "o", steps=1280))
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.Popen([sys.executable, "-m", "kspin.deep.sweep", "--jobs", "2",
                             "--quiet", str(spec)], env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    wait_until(lambda: all(rows_logged(tmp_path / "o" / n / "metrics.csv") >= 3
                           for n in ("lam=0.0", "lam=0.125")), "both points' 3rd update", proc)
    workers = children(proc.pid)
    assert len(workers) == 2
    proc.send_signal(signal.SIGKILL)  # the driver alone
    proc.wait()
    t0 = time.time()
    while any(alive(w) for w in workers):
        assert time.time() - t0 < 30, "a worker outlived its driver"
        time.sleep(0.05)
    names = ("lam=0.0", "lam=0.125")
    while "running" in (status := [point_status(tmp_path / "o" / n)[0] for n in names]):
        assert time.time() - t0 < 30, f"a dead worker's lock is still held: {status}"
        time.sleep(0.05)
    assert status == ["interrupted", "interrupted"], status


def test_a_damaged_eval_json_fails_the_point_naming_it(tmp_path: Path) -> None:
    """Garbage in a point's eval.json is not a finished point with no result."""
    from kspin.deep.system import read_system

    point = tmp_path / "p"
    point.mkdir()
    (point / "eval.json").write_text("{not json")
    status, err = point_status(point)
    assert status == "failed" and err.startswith(f"eval.json: {point / 'eval.json'} is damaged")
    (point / "eval.json").write_text('{"seeds": {"0": {"mean": "high"}}}')
    assert point_status(point)[0] == "failed"
    (point / "system.json").write_text("\x00garbage")
    with pytest.raises(ValueError, match=r"run_dir: .*system.json is not JSON"):
        read_system(point)


def test_a_point_without_test_episodes_is_done(tmp_path: Path) -> None:
    """``eval_episodes = 0`` (a throughput sweep): the finished point's eval.json lists its
    seeds with no returns; the point is done, with an empty summary, and the sweep exits 0."""
    text = tiny_spec(str(tmp_path / "out"), 128).replace("eval_episodes = 1",
                                                         "eval_episodes = 0")
    spec = write_spec(tmp_path, text)
    assert main([str(spec), "--backend", "serial", "--quiet"]) == 0
    point = parse_spec(spec).points[0].dir
    assert point_status(point) == ("done", None)
    index = json.loads((tmp_path / "out" / "index.json").read_text())
    (entry,) = index["points"]
    assert entry["status"] == "done" and entry["summary"]["test_episodes"] == 0
    assert entry["summary"]["mean"] is None


def test_a_spec_edited_after_its_points_started_is_refused(tmp_path: Path) -> None:
    """A point in out that started under other settings (here total_steps) is not resumed
    or taken as the edited spec's result: the spec is refused naming the point and the key;
    the setup as it was still parses, and a new point of the edited spec is not affected."""
    out = tmp_path / "out"
    spec = write_spec(tmp_path, tiny_spec(str(out), 128))
    assert main([str(spec), "--backend", "serial", "--quiet"]) == 0
    edited = write_spec(tmp_path, tiny_spec(str(out), 256), "edited.toml")
    with pytest.raises(ValueError, match=r"^point base: got '.*out/base', accepted: a run "
                       r"directory with the spec's setup and seeds; it differs in "
                       r"total_steps=128 \(spec: 256\)"):
        parse_spec(edited)
    assert main([str(edited), "--backend", "serial", "--quiet"]) == 2
    parse_spec(spec)
    (out / "base" / "config.json").write_text("[1, 2]")  # not a config: named, no traceback
    with pytest.raises(ValueError, match=r"it differs in config.json=list \(spec: a JSON "
                       r"object\)"):
        parse_spec(spec)
    moved = write_spec(tmp_path, tiny_spec(str(tmp_path / "elsewhere"), 256), "moved.toml")
    assert len(parse_spec(moved).points) == 1
