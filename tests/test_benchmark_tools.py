"""The profiling tool that docs/benchmarks.md's tables come from runs an off-policy algorithm
(a tiny run: what is checked is that it works and accounts for the time, not the numbers)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize("algo, preset, env", [("sac", "sb3", "Pendulum-v1")])
def test_profile_iteration_off_policy(tmp_path: Path, algo: str, preset: str, env: str) -> None:
    """An off-policy run (SAC here; DDPG shares the off-policy base's replay) is profiled
    after being put back to its state before the timed iterations (its replay files
    reloaded), and the categories sum to the profiled time."""
    out = tmp_path / "profile.json"
    res = subprocess.run(
        [sys.executable, str(ROOT / "benchmarks" / "profile_iteration.py"), "--algo", algo,
         "--preset", preset, "--env", env, "--seeds", "2", "--iteration-steps", "20",
         "--set", "hidden_sizes=[16, 16]", "batch_size=8", "--out", str(out)],
        capture_output=True, text=True, timeout=300, cwd=tmp_path,
        env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert res.returncode == 0, res.stderr[-3000:]
    prof = json.loads(out.read_text())
    assert prof["algo"] == algo and prof["iteration_steps"] == 20
    cats = prof["categories_s_per_iteration_profiled"]
    assert cats["matmuls"] > 0
    assert sum(cats.values()) == pytest.approx(prof["profiled_s_per_iteration"], rel=0.02)


def test_bench_code_ab_child_programs_compile() -> None:
    """Each case of benchmarks/bench_code_ab.py is a program its child process runs: every
    one compiles."""
    sys.path.insert(0, str(ROOT / "benchmarks"))
    try:
        import bench_code_ab
    finally:
        sys.path.pop(0)
    for case, cfg in bench_code_ab.CASES.items():
        code = bench_code_ab.CHILD.format(cfg=cfg, warmup=1, iterations=1)
        compile(code, f"<{case}>", "exec")


def test_bench_sac_sb3_starts_a_run_cut_off_before_its_first_checkpoint_again(
        tmp_path: Path) -> None:
    """kspin's side of benchmarks/bench_sac_sb3.py resumes from a checkpoint; a run stopped
    before its first one has nothing to resume from and is recognised as such."""
    sys.path.insert(0, str(ROOT / "benchmarks"))
    try:
        import bench_sac_sb3
    finally:
        sys.path.pop(0)
    run = tmp_path / "kspin"
    run.mkdir()
    assert not bench_sac_sb3.cut_off_before_a_checkpoint(run)  # empty: a new run
    (run / "config.json").write_text("{}")
    (run / "metrics.csv").write_text("update\n1\n")
    assert bench_sac_sb3.cut_off_before_a_checkpoint(run)
    (run / "checkpoint.pt").write_bytes(b"")
    assert not bench_sac_sb3.cut_off_before_a_checkpoint(run)  # resumable
    (run / "checkpoint.pt").unlink()
    (run / "eval.json").write_text("{}")
    assert not bench_sac_sb3.cut_off_before_a_checkpoint(run)  # finished


def _harness():  # noqa: ANN202 - the benchmarks' shared module, imported from its folder
    sys.path.insert(0, str(ROOT / "benchmarks"))
    try:
        import harness
    finally:
        sys.path.pop(0)
    return harness


def _eval(path: Path, per_seed: dict[int, list[float]], **extra: object) -> None:
    path.mkdir(parents=True, exist_ok=True)
    (path / "eval.json").write_text(json.dumps(
        {"seeds": {str(s): {"returns": r} for s, r in per_seed.items()}, **extra}))


def test_peer_comparison_known_answer_and_refusal(tmp_path: Path) -> None:
    """The SB3-peer report of the equivalence benchmarks: each side's per-seed means, SB3 -
    kspin's mean difference, the verdict from its CI, other seeds refused."""
    h = _harness()
    _eval(tmp_path / "kspin", {0: [1.0, 3.0], 1: [4.0, 4.0], 2: [6.0, 8.0]})
    for s, r in {0: [2.0], 1: [5.0], 2: [7.0]}.items():
        _eval(tmp_path / "sb3" / f"seed_{s}", {s: r}, train_wall_s=1.5, steps_per_seed=100)
    res = h.peer_comparison(tmp_path / "kspin", tmp_path / "sb3")
    assert res["kspin"]["per_seed"] == [2.0, 4.0, 7.0]
    assert res["sb3"]["per_seed"] == [2.0, 5.0, 7.0]
    assert res["sb3"]["steps_per_seed"] == 100 and res["sb3"]["train_wall_s_per_seed"] == [1.5] * 3
    assert res["sb3_minus_kspin"]["mean_diff"] == pytest.approx(1.0 / 3.0)
    assert res["verdict"] == "same within noise"
    # far apart on 3 seeds a side: the bootstrap CI excludes 0, but the exact permutation
    # test cannot go below 2/20 = 0.1 (two-sided): not settled; on 5 a side, 2/252: different
    for s in range(3):
        _eval(tmp_path / "far" / f"seed_{s}", {s: [1000.0 + s]}, train_wall_s=1.0,
              steps_per_seed=100)
    far = h.peer_comparison(tmp_path / "kspin", tmp_path / "far")
    assert far["permutation_test"]["p_two_sided"] == pytest.approx(0.1)
    assert far["verdict"] == "not settled"
    _eval(tmp_path / "k5", {s: [float(s)] for s in range(5)})
    for s in range(5):
        _eval(tmp_path / "far5" / f"seed_{s}", {s: [1000.0 + s]}, train_wall_s=1.0,
              steps_per_seed=100)
    far5 = h.peer_comparison(tmp_path / "k5", tmp_path / "far5")
    assert far5["permutation_test"]["p_two_sided"] == pytest.approx(2 / 252)
    assert far5["verdict"] == "different"
    (tmp_path / "sb3" / "seed_2" / "eval.json").unlink()  # SB3 on seeds 0, 1 only
    with pytest.raises(SystemExit, match="arm-x: SB3 seeds"):
        h.peer_comparison(tmp_path / "kspin", tmp_path / "sb3", label="arm-x")


def test_peer_comparison_merges_kspin_runs_and_reports_gaits(tmp_path: Path) -> None:
    """kspin's side may be several runs on disjoint seeds (merged in seed order, 10 after 9);
    each side's gait labels are counted; a seed in two kspin runs or an unfinished kspin run
    is refused naming it."""
    h = _harness()

    def gait(label: str) -> dict:
        return {"gait": {"label": label}}

    for d, seeds in {"a": (9, 0), "b": (10,)}.items():
        (tmp_path / d).mkdir()
        (tmp_path / d / "eval.json").write_text(json.dumps({"seeds": {
            str(s): {"returns": [float(s)], **gait("running" if s else "flipping")}
            for s in seeds}}))
    for s in (0, 9, 10):
        (tmp_path / "sb3" / f"seed_{s}").mkdir(parents=True)
        (tmp_path / "sb3" / f"seed_{s}" / "eval.json").write_text(json.dumps({
            "seeds": {str(s): {"returns": [100.0 + s], **({} if s == 9 else gait("running"))}},
            "train_wall_s": 1.0, "steps_per_seed": 10}))
    res = h.peer_comparison([tmp_path / "b", tmp_path / "a"], tmp_path / "sb3")
    assert res["kspin"]["seeds"] == [0, 9, 10] == res["sb3"]["seeds"]
    assert res["kspin"]["per_seed"] == [0.0, 9.0, 10.0]
    assert res["sb3"]["per_seed"] == [100.0, 109.0, 110.0]
    assert res["kspin"]["gaits"] == {"per_seed": ["flipping", "running", "running"],
                                     "counts": {"flipping": 1, "running": 2}, "unlabelled": 0}
    assert res["sb3"]["gaits"] == {"per_seed": ["running", None, "running"],
                                   "counts": {"running": 2}, "unlabelled": 1}
    with pytest.raises(SystemExit, match="seed 9 is in two kspin runs"):
        h.peer_comparison([tmp_path / "a", tmp_path / "a"], tmp_path / "sb3")
    (tmp_path / "c").mkdir()
    with pytest.raises(SystemExit, match="has no eval.json"):
        h.peer_comparison([tmp_path / "a", tmp_path / "c"], tmp_path / "sb3")


@pytest.mark.parametrize("flags, named", [
    (dict(repeats=0), "--repeats"), (dict(kspin_threads=-1), "--kspin-threads"),
    (dict(seed_counts=[0, 8]), "--seed-counts"), (dict(kspin_groups=9), "--kspin-groups")])
def test_throughput_flags_refused_naming_them(flags: dict, named: str) -> None:
    import argparse

    h = _harness()
    a = argparse.Namespace(**{"repeats": 1, "kspin_threads": 2, "seed_counts": [8],
                              "kspin_groups": 1, **flags})
    with pytest.raises(SystemExit, match=named):
        h.check_kspin_args(a)
    h.check_kspin_args(argparse.Namespace(repeats=1, kspin_threads=0, seed_counts=[8],
                                          kspin_groups=2))  # accepted
