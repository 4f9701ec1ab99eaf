"""benchmarks/campaign/: pick_stage5b.py, the rule that picks stage 5b's DDPG+H reading;
adopt_quality_run.py, which takes a finished run of the same setup as a campaign point; and
inflight.py, which carries an unfinished point to a new machine through the repository."""

from __future__ import annotations

import importlib.util
import json
import os
from pathlib import Path

import pytest
from held_runs import alive, argv, niceness, pids, stop_at_env, wait_groups_stopped
from sweep_specs import tiny_spec

from kspin.deep.sweep import parse_spec

CAMPAIGN = Path(__file__).resolve().parents[1] / "benchmarks" / "campaign"
SPEC_5A = CAMPAIGN / "stage5a_ddpg.toml"


def _module(name: str = "pick_stage5b"):  # noqa: ANN202 - a script loaded as a module
    spec = importlib.util.spec_from_file_location(name, CAMPAIGN / f"{name}.py")
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _archive(root: Path, means: dict[tuple[str, str], float], skip: str = "",
             unfinished: str = "", lam_of: str = "") -> Path:
    """One finished run per 5a point, its config the point's (``lam_of``'s lam changed);
    each seed's test returns average to ``means[arm, env]`` (two episodes of mean -+1).
    ``skip`` is not archived, ``unfinished`` has no eval.json."""
    for p in parse_spec(SPEC_5A).points:
        if p.name == skip:
            continue
        arm, env = p.name.split(",", 1)[0], p.config.env_id
        d = root / p.name
        d.mkdir(parents=True)
        cfg = p.config.to_dict()
        if p.name == lam_of:
            cfg["lam"] = 0.5
        if p.name == "ddpg,env_id=HalfCheetah-v5":
            cfg["seed_groups"] = None  # bookkeeping: the adopted run trained in one process
        (d / "config.json").write_text(json.dumps(cfg))
        if p.name == unfinished:
            continue
        m = means[(arm, env)]
        seeds = {str(s): {"returns": [m - 1.0, m + 1.0]} for s in range(5)}
        (d / "eval.json").write_text(json.dumps({"seeds": seeds}))
    return root


def _means(paper: tuple[float, float], authors: tuple[float, float]) -> dict:
    base = {"HalfCheetah-v5": 4000.0, "Hopper-v5": 2000.0}
    out = {}
    for i, env in enumerate(base):
        out[("ddpg", env)] = base[env]
        out[("ddpg-per", env)] = 0.5 * base[env]
        out[("ddpgh-paper-lam2^-3", env)] = paper[i] * base[env]
        out[("ddpgh-authors-lam2^-3", env)] = authors[i] * base[env]
    return out


def test_the_larger_average_ratio_wins_and_the_spec_keeps_5a_arms(tmp_path: Path) -> None:
    mod = _module()
    # paper: ratios 1.5 and 0.6 (average 1.05); authors: 1.0 and 1.0 (average 1.0)
    arch = _archive(tmp_path / "a", _means((1.5, 0.6), (1.0, 1.0)))
    winner, ratios, lines = mod.pick(parse_spec(SPEC_5A), arch)
    assert winner == "ddpgh-paper-lam2^-3"
    assert ratios["ddpgh-paper-lam2^-3"]["HalfCheetah-v5"] == pytest.approx(1.5)
    assert ratios["ddpgh-paper-lam2^-3"]["average"] == pytest.approx(1.05)
    assert ratios["ddpgh-authors-lam2^-3"]["average"] == pytest.approx(1.0)
    assert lines[-1] == "picked: ddpgh-paper-lam2^-3"
    out = tmp_path / "stage5b.toml"
    assert mod.main(["--archive", str(arch), "--write", str(out)]) == 0
    spec_b, spec_a = parse_spec(out), parse_spec(SPEC_5A)
    assert spec_b.raw["seeds"] == [5, 6, 7, 8, 9]
    assert spec_b.raw["out"] == "runs/table2/stage5b_ddpg"
    assert spec_b.raw["archive"] == "docs/results/table2/stage5b_ddpg"  # its own, not 5a's
    assert spec_b.raw["base"] == spec_a.raw["base"] and spec_b.raw["grid"] == spec_a.raw["grid"]
    arms_a = {a["name"]: a for a in spec_a.raw["arms"]}
    assert [a["name"] for a in spec_b.raw["arms"]] == ["ddpg", "ddpg-per", "ddpgh-paper-lam2^-3"]
    for arm in spec_b.raw["arms"]:
        assert arm == arms_a[arm["name"]]  # the same setup as its 5a half
    a_cfg = {p.name: p.config for p in spec_a.points}
    for p in spec_b.points:  # every point's config is 5a's but for the seeds and its directory
        assert p.config.seeds == (5, 6, 7, 8, 9)
        assert {k: v for k, v in vars(p.config).items() if k not in ("seeds", "out")} == \
            {k: v for k, v in vars(a_cfg[p.name]).items() if k not in ("seeds", "out")}
    assert "picked: ddpgh-paper-lam2^-3" in out.read_text()


def test_the_spec_before_the_pick_holds_the_same_ddpg_and_per_points(tmp_path: Path) -> None:
    mod = _module()
    early, full = tmp_path / "early.toml", tmp_path / "full.toml"
    assert mod.main(["--before-pick", "--write", str(early)]) == 0  # no 5a archive needed
    arch = _archive(tmp_path / "a", _means((1.0, 1.0), (1.1, 1.0)))
    assert mod.main(["--archive", str(arch), "--write", str(full)]) == 0
    pts_early, pts_full = parse_spec(early).points, parse_spec(full).points
    assert [a["name"] for a in parse_spec(early).raw["arms"]] == ["ddpg", "ddpg-per"]
    by_name = {p.name: p for p in pts_full}
    assert len(pts_early) == 4 and len(pts_full) == 6
    for p in pts_early:  # the rewritten spec keeps these points as they were: same dir, config
        assert p.dir == by_name[p.name].dir and p.config == by_name[p.name].config
    assert "not picked yet" in early.read_text() and "not picked yet" not in full.read_text()
    with pytest.raises(SystemExit):
        mod.main(["--before-pick"])  # nothing to write


def test_a_tie_goes_to_the_authors_reading(tmp_path: Path) -> None:
    mod = _module()
    # averages 1.0002 and 1.0 are equal to 3 decimals
    arch = _archive(tmp_path, _means((1.2004, 0.8), (1.0, 1.0)))
    winner, _, lines = mod.pick(parse_spec(SPEC_5A), arch)
    assert winner == "ddpgh-authors-lam2^-3"
    assert lines[-1] == "picked: ddpgh-authors-lam2^-3 (a tie, to the authors' reading)"


def test_the_authors_reading_wins_when_larger(tmp_path: Path) -> None:
    winner, _, _ = _module().pick(parse_spec(SPEC_5A), _archive(tmp_path, _means((0.9, 0.9), (1.1, 0.95))))
    assert winner == "ddpgh-authors-lam2^-3"


def test_a_point_not_archived_stops_the_pick(tmp_path: Path) -> None:
    arch = _archive(tmp_path, _means((1.0, 1.0), (1.0, 1.0)), skip="ddpg-per,env_id=Hopper-v5")
    with pytest.raises(SystemExit, match="not archived: ddpg-per,env_id=Hopper-v5"):
        _module().pick(parse_spec(SPEC_5A), arch)


def test_an_unfinished_or_other_setup_stops_the_pick(tmp_path: Path) -> None:
    mod, means = _module(), _means((1.0, 1.0), (1.0, 1.0))
    arch = _archive(tmp_path / "a", means, unfinished="ddpg,env_id=Hopper-v5")
    with pytest.raises(SystemExit, match="unfinished: ddpg,env_id=Hopper-v5"):
        mod.pick(parse_spec(SPEC_5A), arch)
    arch = _archive(tmp_path / "b", means, lam_of="ddpgh-paper-lam2^-3,env_id=HalfCheetah-v5")
    with pytest.raises(SystemExit, match=r"another setup .*lam=0.5, not 0.125"):
        mod.pick(parse_spec(SPEC_5A), arch)
    arch = _archive(tmp_path / "c", means)  # seeds are compared, other bookkeeping is not
    cfg_file = arch / "ddpg,env_id=Hopper-v5" / "config.json"
    cfg_file.write_text(json.dumps({**json.loads(cfg_file.read_text()), "seeds": [5, 6]}))
    with pytest.raises(SystemExit, match=r"another setup .*seeds=\[5, 6\], not \[0, 1, 2, 3, 4\]"):
        mod.pick(parse_spec(SPEC_5A), arch)


def test_a_ddpg_mean_at_or_below_zero_stops_the_pick(tmp_path: Path) -> None:
    means = _means((1.0, 1.0), (1.0, 1.0))
    means[("ddpg", "Hopper-v5")] = -100.0
    with pytest.raises(SystemExit, match="DDPG's mean is <= 0 on Hopper-v5 -100.0"):
        _module().pick(parse_spec(SPEC_5A), _archive(tmp_path, means))


def test_the_spec_writer_refuses_what_toml_cannot_hold_plainly() -> None:
    mod = _module()
    assert mod._toml_value([0.125, 1e-06, "a\\b", True]) == '[0.125, 1e-06, "a\\\\b", true]'
    with pytest.raises(ValueError, match="control characters"):
        mod._toml_value("a\nb")
    with pytest.raises(TypeError, match="no TOML form"):
        mod._toml_value({"a": 1})
    with pytest.raises(ValueError, match="bare TOML key"):
        mod._key("a.b")


def test_a_run_of_the_same_setup_is_adopted_and_one_of_another_is_refused(tmp_path: Path,
                                                                          capsys) -> None:
    mod = _module("adopt_quality_run")
    spec = tmp_path / "5a.toml"
    text = (SPEC_5A.read_text()
            .replace('archive = "docs/results/table2/stage5a_ddpg"', f'archive = "{tmp_path / "arch"}"')
            .replace('out = "runs/table2/stage5a_ddpg"', f'out = "{tmp_path / "runs"}"'))
    assert str(tmp_path / "arch") in text and str(tmp_path / "runs") in text
    spec.write_text(text)
    src = CAMPAIGN.parents[1] / "docs/results/quality_ddpg/halfcheetah-ddpg"
    # DDPG's run is not DDPG+PER's point: refused, nothing left behind
    assert mod.main(["--spec", str(spec), "--point", "ddpg-per,env_id=HalfCheetah-v5"]) == 2
    assert "differs in" in capsys.readouterr().err
    assert not (tmp_path / "arch" / "ddpg-per,env_id=HalfCheetah-v5").exists()
    assert mod.main(["--spec", str(spec)]) == 0
    dest = tmp_path / "arch" / "ddpg,env_id=HalfCheetah-v5"
    with pytest.raises(SystemExit):  # archived already: not overwritten
        mod.main(["--spec", str(spec)])
    assert "exists: the point is archived already" in capsys.readouterr().err
    from kspin.deep.sweep import spec_point_status

    parsed = parse_spec(spec)
    point = next(p for p in parsed.points if p.name == "ddpg,env_id=HalfCheetah-v5")
    assert spec_point_status(parsed, point)[0] == "archived"
    old, new = (json.loads((d / "eval.json").read_text()) for d in (src, dest))
    assert [new["seeds"][s]["returns"] for s in old["seeds"]] == \
        [old["seeds"][s]["returns"] for s in old["seeds"]]
    assert json.loads((dest / "provenance.json").read_text())["copied_from"] == \
        "docs/results/quality_ddpg/halfcheetah-ddpg"
    # the labels come from today's rules on the stored features
    feats = old["seeds"]["1"]["gait"]["features"]
    feats[0] = {**feats[0], "upside_down_fraction": 0.9}  # an episode on its back
    relabelled, changed = mod.relabel(old, "HalfCheetah-v5")
    assert relabelled["seeds"]["1"]["gait"]["episodes"][0] == "flipping"
    assert changed == ["seed 1: running -> flipping"]


def test_every_campaign_spec_parses_and_the_ant_halves_are_stage_3s_point() -> None:
    from kspin.deep.results import comparison_key

    specs = {p.stem: parse_spec(p) for p in sorted(CAMPAIGN.glob("*.toml"))}
    assert {"stage1_hopper", "stage3_tasks", "stage3_ant_pph", "stage5a_ddpg"} <= set(specs)
    whole = next(p for p in specs["stage3_tasks"].points
                 if p.name == "pph-authors-lam2^-9,env_id=Ant-v5")
    halves = specs["stage3_ant_pph"].points
    assert sorted(s for p in halves for s in p.config.seeds) == list(whole.config.seeds)
    for p in halves:  # the same setup: table2.py pools them into the point's arm
        assert comparison_key(p.config.to_dict()) == comparison_key(whole.config.to_dict())
        assert p.dir.parent == whole.dir.parent


INFLIGHT_SPEC = tiny_spec("{out}", "{steps}", extra_base="lam = 0.125\nseed_groups = 2\n")


def _metrics_rows(point_dir: Path) -> list[dict[str, str]]:
    import csv

    with open(point_dir / "metrics.csv") as f:
        return [{k: v for k, v in r.items() if k not in ("time/elapsed_s", "charts/SPS")}
                for r in csv.DictReader(f)]


@pytest.mark.slow  # ~70 s: the campaign's carrying tool, a real kill and restore
def test_a_snapshot_carries_a_killed_point_to_a_new_machine(tmp_path: Path, capsys) -> None:
    """inflight.py: a point stopped part-way is saved, its runs/ lost (a new machine),
    restored and resumed by the sweep; it ends exactly like an uninterrupted run (one
    machine). Finished points' snapshots are dropped; a save that would go backwards, a
    tampered, edited or half-committed snapshot and one saved by other code are refused."""
    import shutil
    import signal
    import subprocess
    import sys
    import time

    from kspin.deep.results import archive_run
    from kspin.deep.sweep import FAILED, point_status

    mod = _module("inflight")
    root = CAMPAIGN.parents[1]
    env = {**os.environ, "PYTHONPATH": str(root)}
    cmd = [sys.executable, "-m", "kspin.deep.sweep", "--jobs", "1", "--quiet"]
    full = tmp_path / "full.toml"
    full.write_text(INFLIGHT_SPEC.format(out=tmp_path / "full", steps=1920))
    spec = tmp_path / "spec.toml"
    spec.write_text(INFLIGHT_SPEC.format(out=tmp_path / "runs", steps=1920))
    subprocess.run([*cmd, str(full)], check=True, env=env, timeout=300, capture_output=True)
    proc = subprocess.Popen([*cmd, str(spec)], env=stop_at_env(env, 3),
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            start_new_session=True)
    point = parse_spec(spec).points[0].dir
    wait_groups_stopped(proc, [point / f"groups/{g}" for g in (0, 1)])  # 3 updates checkpointed
    os.killpg(proc.pid, signal.SIGSTOP)  # held part-way (a save may also run while it trains)
    assert not list(point.glob("groups/*/policy.pt")), "a group finished before the stop"
    (point / FAILED).write_text('{"error": "a group was killed"}')  # not carried along
    store = tmp_path / "store"
    save = ["save", str(spec), "--store", str(store), "--tree", str(root)]
    assert mod.main(save) == 0
    assert capsys.readouterr().out.startswith("saved    ")
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    t0 = time.time()
    while point_status(point)[0] == "running":
        assert time.time() - t0 < 30
        time.sleep(0.05)
    man = next(store.rglob("*.json"))
    manifest = json.loads(man.read_text())
    assert "groups/0/checkpoint.pt" in manifest["files"] and "config.json" in manifest["files"]
    assert not any(n.endswith((".log", "sweep.lock", FAILED)) for n in manifest["files"])
    assert manifest["commit"] == mod._commit(root) and manifest["dir"] == str(point)
    keep = tmp_path / "keep"
    shutil.copytree(store, keep)
    shutil.rmtree(tmp_path / "runs")  # a new machine: runs/ is empty
    assert mod.main(["restore", str(spec), "--store", str(store)]) == 0
    assert capsys.readouterr().out.startswith(f"restored {point.name}: saved ")
    assert point_status(point)[0] == "interrupted"
    carried = json.loads((point / "provenance.json").read_text())["carried_across_machines"]
    assert [c["saved_commit"] for c in carried] == [manifest["commit"]]
    assert mod.main(["restore", str(spec), "--store", str(store)]) == 0  # it has its own now
    assert "runs/ has its own checkpoint" in capsys.readouterr().out
    # a save with less progress than the snapshot there (a point started again) is refused
    ahead = {**manifest, "metrics_last_update": {k: 10**6 for k in manifest["metrics_last_update"]}}
    man.write_text(json.dumps(ahead))
    assert mod.main(save) == 0 and capsys.readouterr().out.startswith(f"kept     {point.name}")
    assert mod.main([*save, "--force"]) == 0
    assert capsys.readouterr().out.startswith("saved    ")
    res = subprocess.run([*cmd, str(spec)], env=env, timeout=300, capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    ref = tmp_path / "full" / point.name
    for g in (0, 1):  # each group resumed from the snapshot's checkpoint, not from scratch
        segments = json.loads((point / f"groups/{g}/system.json").read_text())
        assert len(segments) == 2 and segments[1]["global_step"] > 0, segments
    assert _metrics_rows(point) == _metrics_rows(ref) and len(_metrics_rows(ref)) == 30
    assert json.loads((point / "eval.json").read_text()) == json.loads(
        (ref / "eval.json").read_text())
    archive_run(point, tmp_path / "arch")  # the archive keeps where the point came from
    assert (tmp_path / "arch" / "provenance.json").read_text() == \
        (point / "provenance.json").read_text()
    # the finished point's snapshot is stale: restore says so, save drops it
    assert mod.main(["restore", str(spec), "--store", str(store)]) == 0
    assert capsys.readouterr().out.startswith(f"stale    {point.name}: done")
    assert mod.main(save) == 0
    assert capsys.readouterr().out.startswith(f"dropped  {point.name}: done")
    assert not any(store.rglob("*.tar.xz"))
    # refused: an edited spec, other code, a tampered file, a manifest without its .tar.xz
    shutil.rmtree(tmp_path / "runs")
    restore = ["restore", str(spec), "--store", str(keep)]
    edited = tmp_path / "edited.toml"
    edited.write_text(INFLIGHT_SPEC.format(out=tmp_path / "runs", steps=1920)
                      .replace("k = 4", "k = 3"))
    assert mod.main(["restore", str(edited), "--store", str(keep)]) == 2
    assert "it differs in k" in capsys.readouterr().err
    man = next(keep.rglob("*.json"))
    first = subprocess.run(["git", "-C", str(root), "rev-list", "--max-parents=0", "HEAD"],
                           capture_output=True, text=True).stdout.split()[0]
    for commit, why in ((first, "no change to kspin/ since"),
                        ("0" * 40, "a commit of this repository to compare")):
        man.write_text(json.dumps({**manifest, "commit": commit}))
        assert mod.main(restore) == 2
        assert why in capsys.readouterr().err
    assert mod.main([*restore, "--accept-code-change"]) == 0  # taken knowingly
    assert capsys.readouterr().out.startswith("restored ")
    carried = json.loads((point / "provenance.json").read_text())["carried_across_machines"]
    assert carried[-1]["code_changed"] is None  # the unknown commit: it could not tell
    shutil.rmtree(tmp_path / "runs")
    m = {**manifest, "files": {**manifest["files"], "config.json": {
        **manifest["files"]["config.json"], "sha256": "0" * 64}}}
    man.write_text(json.dumps(m))
    assert mod.main(restore) == 2
    assert "got 'config.json', accepted: a file matching its SHA-256" in capsys.readouterr().err
    assert not (tmp_path / "runs").exists()  # refused before anything was written
    tar = next(keep.rglob("*.tar.xz"))
    tar.unlink()
    assert mod.main(restore) == 2
    assert "the .tar.xz beside its manifest" in capsys.readouterr().err
    man.unlink()
    (tar.parent / (point.name + ".tar.xz")).write_bytes(b"cut short")
    assert mod.main(["list", str(spec), "--store", str(keep)]) == 0
    assert "its manifest is missing (a save cut short); not used" in capsys.readouterr().out


def test_a_torn_checkpoint_and_an_oversized_snapshot_are_not_saved(tmp_path: Path) -> None:
    import io
    import zipfile

    mod = _module("inflight")
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as z:
        z.writestr("archive/data.pkl", b"x" * 1000)
    whole = buf.getvalue()
    mod._check_checkpoint("checkpoint.pt", whole)
    with pytest.raises(ValueError, match="not a complete checkpoint"):
        mod._check_checkpoint("checkpoint.pt", whole[: len(whole) // 2])
    torn = bytearray(whole)
    torn[100] ^= 0xFF  # inside the member's data: its CRC fails
    with pytest.raises(ValueError, match="fails its CRC check"):
        mod._check_checkpoint("checkpoint.pt", bytes(torn))
    spec = tmp_path / "spec.toml"
    spec.write_text(INFLIGHT_SPEC.format(out=tmp_path / "runs", steps=960))
    point = parse_spec(spec).points[0]
    (point.dir / "groups" / "0").mkdir(parents=True)
    (point.dir / "config.json").write_text("{}")
    (point.dir / "groups" / "0" / "checkpoint.pt").write_bytes(whole)
    (point.dir / "replay.npy").write_bytes(os.urandom(3 * 2**20))
    line = mod.save_point(point, tmp_path / "store", max_mb=0.25)
    assert line.startswith(f"too large {point.name}: 3 MB of files > 8 x --max-mb 0.25")
    line = mod.save_point(point, tmp_path / "store", max_mb=1.0)  # passes the raw size check
    assert line.startswith(f"too large {point.name}: 3.0 MB compressed > --max-mb 1")
    assert not (tmp_path / "store").exists()
    assert mod.main(["save", str(spec), "--max-mb", "0"]) == 2


def _nice_of_sweeps(spec: Path) -> list[int]:
    """Nice values of the live ``kspin.deep.sweep`` processes of ``spec`` (``/proc``)."""
    found = []
    for pid in pids():
        args = argv(pid) or []
        # python -m kspin.deep.sweep ... (not `nice`'s own argv before it execs python)
        if args[1:3] == ["-m", "kspin.deep.sweep"] and str(spec) in args \
                and (nice := niceness(pid)) is not None:
            found.append(nice)
    return found


@pytest.mark.slow  # ~2 min here: a clone, six start.sh runs, two of them campaigns
@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="reads /proc")
def test_start_sh_backfills_the_queue_at_low_priority_beside_first(tmp_path: Path) -> None:
    """BACKFILL=1: the queue's sweep runs at once, at nice 19, beside FIRST's (start.sh); a
    queue with a point left to run that is not PPO (not carried by inflight.py), or one of
    FIRST's points, is refused."""
    import shutil
    import signal
    import subprocess
    import sys
    import time

    root = Path(__file__).resolve().parents[1]
    repo, tree, specs = tmp_path / "repo", tmp_path / "tree", tmp_path / "specs"
    subprocess.run(["git", "clone", "-q", str(root), str(repo)], check=True, timeout=120)
    shutil.copy2(root / "benchmarks/campaign/start.sh", repo / "benchmarks/campaign")  # as edited
    specs.mkdir()
    first, queue, ddpg = specs / "first.toml", specs / "queue.toml", specs / "ddpg.toml"
    first.write_text(tiny_spec("runs/first", 1920))
    queue.write_text(tiny_spec("runs/queue", 640))
    ddpg.write_text('out = "runs/ddpg"\nseeds = [0]\n[base]\nalgo = "ddpg"\n'
                    'env = "Pendulum-v1"\ntotal_steps = 1000\nlearning_starts = 100\n')
    env = {**os.environ, "PYTHON": sys.executable, "CAMPAIGN_TREE": str(tree),
           "FIRST": str(first), "BACKFILL": "1",
           "STACK_CHECK": "0"}  # the stack check is tested on its own (stack.py)
    start = [str(repo / "benchmarks/campaign/start.sh")]

    def run(*args: Path, **extra: str) -> subprocess.CompletedProcess[str]:
        return subprocess.run([*start, *map(str, args)], env={**env, **extra}, text=True,
                              capture_output=True, timeout=300)

    bad = run(queue, ddpg)
    assert bad.returncode == 2 and "must hold PPO points only" in bad.stderr
    assert "base (ddpg) in " + str(ddpg) in bad.stderr
    assert run(queue, BACKFILL="2").returncode == 2
    assert "needs FIRST" in run(queue, FIRST="").stderr
    same = run(queue, first)  # FIRST's point in the queue too: it would run at nice 19
    assert same.returncode == 2 and "in both FIRST and the queue" in same.stderr
    assert "base in " + str(first) in same.stderr

    def campaign(*args: Path) -> list[tuple[list[int], list[int]]]:
        """Start the campaign and wait for it: (first's nice values, queue's) while both
        sweeps were alive."""
        ok = run(*args)
        assert ok.returncode == 0, ok.stderr
        pid = int((repo / "runs/table2/sweep.pid").read_text())

        both = []
        t0 = time.time()
        try:
            while alive(pid):
                assert time.time() - t0 < 240, "the campaign did not finish"
                f, q = _nice_of_sweeps(first), _nice_of_sweeps(queue)
                if f and q:
                    both.append((f, q))
                time.sleep(0.05)
        finally:
            if alive(pid):
                os.killpg(pid, signal.SIGKILL)
        return both

    base = os.nice(0)  # the test's own niceness: FIRST's; the queue's is 19 (the highest)
    both = campaign(queue)
    assert both, "the queue's sweep never ran beside FIRST's"
    assert all(set(f) == {base} and set(q) == {19} for f, q in both), both[:3]
    for name in ("first", "queue"):
        assert (tree / f"runs/{name}/base/eval.json").exists(), name
    # a finished DDPG point in the queue is no reason to refuse: it does not run again
    (repo / "runs/ddpg/base").mkdir(parents=True)
    (repo / "runs/ddpg/base/eval.json").write_text("{}")
    campaign(queue, ddpg)


def test_the_stack_check_names_each_package_off_the_pinned_stack(tmp_path: Path,
                                                                  capsys) -> None:
    """stack.py (start.sh's first check): a version off the pin or a missing package is an
    error naming it and the install command; a local build tag (+cpu) is the same version."""
    stack = _module("stack")
    pins = tmp_path / "constraints.txt"
    pins.write_text("# the stack\ntorch==2.13.0\n\nMuJoCo==4.1.0  # physics\nnumpy==2.4.6\n")
    assert stack.read_constraints(pins) == {"torch": "2.13.0", "mujoco": "4.1.0",
                                            "numpy": "2.4.6"}
    have = {"torch": "2.13.0+cpu", "mujoco": "4.2.0"}

    def installed(name: str) -> str:
        if name not in have:
            raise stack.metadata.PackageNotFoundError(name)
        return have[name]

    assert stack.mismatches(stack.read_constraints(pins), installed) == [
        "mujoco: installed 4.2.0, pinned 4.1.0", "numpy: not installed, pinned 2.4.6"]
    have.update(mujoco="4.1.0", numpy="2.4.6")
    assert stack.mismatches(stack.read_constraints(pins), installed) == []
    pins.write_text("torch>=2.4\n")
    with pytest.raises(ValueError, match="line 1 .* accepted: 'name==version'"):
        stack.read_constraints(pins)
    pins.write_text("kspin-no-such-package==1.0\n")
    assert stack.main(["--constraints", str(pins)]) == 2
    err = capsys.readouterr().err
    assert "kspin-no-such-package: not installed" in err and "pip install -c" in err


def test_the_pinned_stack_is_the_one_stage_5b_ran_under() -> None:
    """constraints.txt pins what the archived stage 5b points' system.json recorded."""
    stack = _module("stack")
    pins = stack.read_constraints(stack.CONSTRAINTS)
    assert set(pins) == {"torch", "numpy", "gymnasium", "mujoco"}
    root = Path(__file__).resolve().parents[1] / "docs/results/table2/stage5b_ddpg"
    systems = sorted(root.glob("*/system.json"))
    assert len(systems) >= 5
    for path in systems:
        for entry in json.loads(path.read_text()):
            assert {k: entry[k].split("+")[0] for k in pins} == pins, path
