"""benchmarks/campaign/: pick_stage5b.py, the rule that picks stage 5b's DDPG+H reading, and
adopt_quality_run.py, which takes a finished run of the same setup as a campaign point."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import pytest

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
