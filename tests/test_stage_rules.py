"""The rules that pick a later stage's H-term arm, on archives of made-up runs (config.json
and eval.json as a finished point has them): benchmarks/paper_preset/pick_p2.py (P2's PPO+H
arm from P1) and benchmarks/sac/pick_s2.py (S2's SAC+H arm from S1)."""

from __future__ import annotations

import importlib.util
import json
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SEEDS = list(range(20))
BASE = {"algo": "ppo", "env_id": "Hopper-v5", "total_steps": 1_000_000, "eval_episodes": 100,
        "k": 16, "h_gamma": 0.8, "h_reward_norm": "minmax", "hidden_sizes": [256, 256, 256]}


def _script(folder: str, name: str):
    spec = importlib.util.spec_from_file_location(
        name, ROOT / "benchmarks" / folder / f"{name}.py")
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod
    spec.loader.exec_module(mod)
    return mod


def _pick_p2():
    return _script("paper_preset", "pick_p2")


def _point(root: Path, name: str, lam: float, mean: float, spread: float,
           finished: bool = True, base: dict | None = None, seeds: list[int] = SEEDS) -> None:
    d = root / name
    d.mkdir(parents=True)
    cfg = {**(base or BASE), "lam": lam, "seeds": seeds}
    if lam == 0:
        cfg.update(h_gamma=None, h_reward_norm="none")
    (d / "config.json").write_text(json.dumps(cfg))
    if finished:  # seed means mean +- spread, alternating: std = spread * sqrt(n / (n - 1))
        means = [mean + (spread if s % 2 else -spread) for s in seeds]
        (d / "eval.json").write_text(json.dumps(
            {"seeds": {str(s): {"mean": m, "returns": [m]} for s, m in zip(seeds, means, strict=True)}}))


def _p1(root: Path, lam9: tuple[float, float], lam3: tuple[float, float]) -> Path:
    _point(root, "ppo", 0.0, 1000.0, 800.0)
    _point(root, "pph-authors-lam2^-9", 2.0 ** -9, *lam9)
    _point(root, "pph-authors-lam2^-3", 2.0 ** -3, *lam3)
    return root


def test_the_eligible_arm_with_the_smaller_std_is_picked_and_p2_spec_parses(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    mod = _pick_p2()
    p1 = _p1(tmp_path / "p1", lam9=(960.0, 300.0), lam3=(1100.0, 500.0))
    spec = tmp_path / "p2.toml"
    assert mod.main([str(p1), "--write-spec", str(spec)]) == 0
    out = capsys.readouterr().out
    assert "decision: pph-authors-lam2^-9" in out and "96.0% of PPO's mean" in out
    from kspin.deep.sweep_spec import parse_spec

    points = {p.name: p for p in parse_spec(spec).points}
    assert set(points) == {"ppo", "pph-authors-lam2^-9"}
    h = points["pph-authors-lam2^-9"].config
    assert h.env_id == "HalfCheetah-v5" and h.seeds == tuple(SEEDS)
    assert (h.lam, h.h_reward_norm, h.h_gamma, h.k) == (2.0 ** -9, "minmax", 0.8, 16)
    assert points["ppo"].config.lam == 0.0 and h.total_steps == 1_000_000


def test_below_95_percent_no_arm_and_no_spec(tmp_path: Path,
                                            capsys: pytest.CaptureFixture[str]) -> None:
    mod = _pick_p2()
    p1 = _p1(tmp_path / "p1", lam9=(949.0, 100.0), lam3=(900.0, 100.0))
    spec = tmp_path / "p2.toml"
    assert mod.main([str(p1), "--write-spec", str(spec)]) == 0
    assert "P2 is not run" in capsys.readouterr().out and not spec.exists()


def test_a_tie_goes_to_table_6s_lam(tmp_path: Path) -> None:
    mod = _pick_p2()
    # lam = 2^-9's std is the smaller by 0.02, equal once rounded to 0.1
    d = mod.decide(*mod.read_p1([_p1(tmp_path / "p1", lam9=(1000.0, 300.0),
                                     lam3=(1000.0, 300.02))]))
    assert d.picked == "pph-authors-lam2^-3" and "a tie" in d.reason


def test_an_unfinished_point_is_refused_naming_it(tmp_path: Path,
                                                  capsys: pytest.CaptureFixture[str]) -> None:
    mod = _pick_p2()
    root = tmp_path / "p1"
    _point(root, "ppo", 0.0, 1000.0, 800.0)
    _point(root, "pph-authors-lam2^-3", 0.125, 1000.0, 100.0, finished=False)
    assert mod.main([str(root)]) == 2
    assert "pph-authors-lam2^-3" in capsys.readouterr().err


def test_the_committed_p1_spec_is_read_and_an_unarchived_point_refused(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """Without directories the rule reads P1's own spec and archive (all three points
    archived: the committed decision, no arm eligible); points not yet archived are named (a
    copy of the spec whose archive is empty)."""
    mod = _pick_p2()
    archive, names = mod.spec_archive(mod.P1_SPEC)
    assert sorted(names) == sorted(["ppo", "pph-authors-lam2^-3", "pph-authors-lam2^-9"])
    assert mod.main([]) == 0
    assert "decision: none" in capsys.readouterr().out
    text = mod.P1_SPEC.read_text().replace('archive = "docs/results/paper_preset/p1_hopper"',
                                           f'archive = "{tmp_path / "a"}"')
    (tmp_path / "p1.toml").write_text(text.replace('out = "runs/paper_preset/p1_hopper"',
                                                   f'out = "{tmp_path / "o"}"'))
    (tmp_path / "a").mkdir()  # an empty archive: every point missing
    assert mod.main(["--spec", str(tmp_path / "p1.toml")]) == 2
    err = capsys.readouterr().err
    assert all(n in err for n in ("'ppo'", "pph-authors-lam2^-9", "pph-authors-lam2^-3"))


# --- S2's SAC+H arm from S1 -------------------------------------------------------------

S1_SEEDS = list(range(10))


def _pick_s2():
    return _script("sac", "pick_s2")


def _s1(root: Path, means: dict[str, tuple[float, float]], finished: bool = True) -> Path:
    """S1's four points as the committed spec resolves them (config.json as a run writes
    it), each seed's mean test return made up: ``means[name] = (mean, spread)``."""
    from kspin.deep.sweep_spec import parse_spec

    for pt in parse_spec(_pick_s2().S1_SPEC).points:
        cfg = pt.config.resolved(str(root / pt.name)).to_dict()
        _point(root, pt.name, cfg["lam"], *means[pt.name], finished=finished or pt.name == "sac",
               base=cfg, seeds=S1_SEEDS)
    return root


S1_MEANS = {"sac": (3000.0, 1500.0), "sach-authors-lam2^-9": (2900.0, 1400.0),
            "sach-authors-lam2^-6": (3100.0, 900.0), "sach-authors-lam2^-3": (1000.0, 100.0)}


def test_s2_gets_the_eligible_arm_with_the_smallest_std_and_s1s_settings_on_hopper(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """lam = 2^-3's spread is the smallest but its mean is 33% of SAC's: not eligible; of
    the eligible two, lam = 2^-6 has the smaller std. S2's spec parses, and its SAC is S1's
    SAC with Hopper-v5 for HalfCheetah-v5 (every other resolved field the same)."""
    from kspin.deep.sweep_spec import parse_spec

    mod = _pick_s2()
    s1 = _s1(tmp_path / "s1", S1_MEANS)
    spec = tmp_path / "s2.toml"
    assert mod.main([str(s1), "--write-spec", str(spec)]) == 0
    out = capsys.readouterr().out
    assert "decision: sach-authors-lam2^-6" in out and "33.3% of SAC's mean): not eligible" in out
    assert "eligible: sach-authors-lam2^-6, sach-authors-lam2^-9" in out
    points = {p.name: p for p in parse_spec(spec).points}
    assert set(points) == {"sac", "sach-authors-lam2^-6"}
    s1_points = {p.name: p for p in parse_spec(mod.S1_SPEC).points}
    for name, pt in points.items():
        here = pt.config.resolved("x").to_dict()
        there = s1_points[name].config.resolved("x").to_dict()
        assert here.pop("env_id") == "Hopper-v5" and there.pop("env_id") == "HalfCheetah-v5"
        assert here == there, name  # lam, h_reward_norm, h_gamma, k and the rest unchanged


def test_s2_tie_goes_to_the_smaller_lam_and_no_eligible_arm_sends_the_highest_mean(
        tmp_path: Path) -> None:
    mod = _pick_s2()
    tie = {**S1_MEANS, "sach-authors-lam2^-9": (3000.0, 900.02)}  # equal once rounded
    d = mod.decide(*mod.read_s1([_s1(tmp_path / "tie", tie)]))
    assert d.picked == "sach-authors-lam2^-9" and "a tie" in d.reason
    low = {"sac": (3000.0, 1500.0), "sach-authors-lam2^-9": (2800.0, 100.0),
           "sach-authors-lam2^-6": (2849.0, 1400.0), "sach-authors-lam2^-3": (1000.0, 50.0)}
    d = mod.decide(*mod.read_s1([_s1(tmp_path / "low", low)]))
    assert d.eligible == [] and d.picked == "sach-authors-lam2^-6"
    assert "no lam of the grid kept SAC's return" in d.reason and "goes on to S2" in d.reason


def test_s2_refuses_an_unfinished_s1_and_an_unarchived_spec(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """An S1 point without eval.json is named; a copy of S1's spec whose archive is empty
    names every point; a spec whose arms set a preset of their own is refused."""
    mod = _pick_s2()
    s1 = _s1(tmp_path / "s1", S1_MEANS, finished=False)
    assert mod.main([str(s1)]) == 2
    assert "sach-authors-lam2^-3" in capsys.readouterr().err
    text = mod.S1_SPEC.read_text().replace('archive = "docs/results/sac/s1_halfcheetah"',
                                           f'archive = "{tmp_path / "a"}"')
    text = text.replace('out = "runs/sac/s1_halfcheetah"', f'out = "{tmp_path / "o"}"')
    (tmp_path / "s1.toml").write_text(text)
    (tmp_path / "a").mkdir()
    assert mod.main(["--spec", str(tmp_path / "s1.toml")]) == 2
    err = capsys.readouterr().err
    assert all(n in err for n in ("'sac'", "sach-authors-lam2^-9", "sach-authors-lam2^-3"))
    (tmp_path / "s1b.toml").write_text(text.replace('name = "sac"\n',
                                                    'name = "sac"\npreset = "sb3"\n'))
    with pytest.raises(ValueError, match="^spec: got .* preset"):
        mod.s1_preset(tmp_path / "s1b.toml")
