"""Table 2 / 8 and Figs. 4, 6, 7 from run directories: kspin.deep.results and paper_figs/
(its arm names, paper_figs/arms.py, too).

Three tiny runs (Pendulum-v1: PPO, PPO+H, DDPG+H; a few hundred steps) are trained once by
``python -m kspin.deep.train`` and read back by the readers and the four scripts.
"""

from __future__ import annotations

import dataclasses
import importlib.util
import json
import math
import os
import re
import shutil
import sys
from pathlib import Path
from types import ModuleType

import numpy as np
import pytest
from scipy.stats import norm

from kspin.deep.cli import main as train_main
from kspin.deep.results import (
    RunRecord,
    algo_of,
    curve_band,
    curves,
    find_runs,
    group_arms,
    lam_of,
    load_run,
    pooled_curves,
)

ROOT = Path(__file__).resolve().parents[1]
FIGS = ROOT / "paper_figs"
TINY = ["--env", "Pendulum-v1", "--hidden-sizes", "8", "--k", "4", "--eval-episodes", "2",
        "--max-episode-steps", "32", "--quiet"]
PPO = ["--algo", "ppo", "--seeds", "0", "1", "2", "--total-steps", "192", "--n-steps", "64",
       "--minibatch-size", "32", "--update-epochs", "1"]
DDPG = ["--algo", "ddpg", "--seeds", "0", "1", "--total-steps", "200",
        "--steps-per-iteration", "100", "--learning-starts", "50", "--batch-size", "8",
        "--lam", "0.125"]


def _script(name: str) -> ModuleType:
    """Import ``paper_figs/<name>.py`` (paper_figs is not a package)."""
    spec = importlib.util.spec_from_file_location(f"paper_figs_{name}", FIGS / f"{name}.py")
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod  # dataclasses look their module up
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("runs")
    dirs = {"ppo": root / "pendulum-ppo", "pph": root / "pendulum-pph",
            "ddpg_h": root / "pendulum-ddpg-h"}
    args = {"ppo": PPO + ["--lam", "0"], "pph": PPO + ["--lam", "0.125"], "ddpg_h": DDPG}
    for key, out in dirs.items():  # kspin-train's main, in this process
        assert train_main([*TINY, *args[key], "--out", str(out)]) == 0
    dirs["root"] = root
    return dirs


def _seed_means(run_dir: Path) -> np.ndarray:
    ev = json.loads((run_dir / "eval.json").read_text())
    cfg = json.loads((run_dir / "config.json").read_text())
    return np.array([np.mean(ev["seeds"][str(s)]["returns"]) for s in cfg["seeds"]])


def _strict_json(path: Path) -> dict:
    def bad(c: str) -> None:
        raise AssertionError(f"non-strict JSON constant {c} in {path}")
    return json.loads(path.read_text(), parse_constant=bad)


# ---------------------------------------------------------------------------------------
# kspin.deep.results


def test_load_run_and_find_runs(runs: dict[str, Path], tmp_path: Path) -> None:
    rec = load_run(runs["ppo"])
    assert isinstance(rec, RunRecord) and rec.finished and rec.seeds == [0, 1, 2]
    assert rec.config["lam"] == 0.0 and rec.eval is not None and "seeds" in rec.eval
    assert rec.metrics["global_step"].tolist() == [64.0, 128.0, 192.0]
    assert rec.last_step == 192

    one = find_runs([runs["ppo"]])
    assert [r.path for r in one] == [runs["ppo"].resolve()]
    below = find_runs([runs["root"]])
    assert [r.path for r in below] == sorted(runs[k].resolve() for k in ("ppo", "pph", "ddpg_h"))
    # a sweep: one absolute point, one relative, one pending (no run directory yet)
    sweep = tmp_path / "sweep"
    sweep.mkdir()
    index = {"spec": {}, "points": [
        {"name": "a", "dir": str(runs["ppo"]), "config": {}, "status": "done", "error": None,
         "summary": None},
        {"name": "b", "dir": os.path.relpath(runs["pph"], sweep), "config": {},
         "status": "done", "error": None, "summary": None},
        {"name": "c", "dir": "not-started", "config": {}, "status": "pending", "error": None,
         "summary": None},
        # as kspin/deep/sweep.py writes it: the point's name, relative to the sweep directory
        {"name": "lam=0", "dir": "lam=0", "config": {}, "status": "done",
         "error": None, "summary": None}]}
    (sweep / "index.json").write_text(json.dumps(index))
    shutil.copytree(runs["ddpg_h"], sweep / "lam=0")
    got = find_runs([sweep])
    assert [r.path for r in got] == sorted([runs["ppo"].resolve(), runs["pph"].resolve(),
                                            (sweep / "lam=0").resolve()])
    # a folder holding the sweep, and the same run twice: read once
    assert [r.path for r in find_runs([tmp_path, runs["ppo"]])] == [r.path for r in got]


def test_reader_errors(runs: dict[str, Path], tmp_path: Path) -> None:
    with pytest.raises(ValueError, match=r"^run_dir: got .*accepted: a kspin.deep run "
                                         r"directory \(config.json\)"):
        load_run(tmp_path)
    (tmp_path / "config.json").write_text("{not json")
    with pytest.raises(ValueError, match=r"^run_dir: got .*JSONDecodeError"):
        load_run(tmp_path)
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(ValueError, match=r"^paths: got .*no run directory"):
        find_runs([empty])
    with pytest.raises(ValueError, match=r"^paths: got .*not a directory"):
        find_runs([tmp_path / "missing"])
    with pytest.raises(ValueError, match=r"^paths: got .*accepted: a list of"):
        find_runs(str(runs["ppo"]))  # type: ignore[arg-type]
    with pytest.raises(ValueError, match=r"^column: got 'charts/nope', accepted: .*"
                                         r"charts/episodic_return"):
        curves(load_run(runs["ppo"]), "charts/nope")


def test_curves_and_band(runs: dict[str, Path]) -> None:
    rec = load_run(runs["pph"])
    steps, values = curves(rec, "charts/episodic_return")
    assert steps.tolist() == [64.0, 128.0, 192.0] and values.shape == (3, 3)
    assert values[1].tolist() == rec.metrics["charts/episodic_return/seed_1"].tolist()
    mean, std, n = curve_band(values)
    ok = n >= 2
    np.testing.assert_allclose(mean, np.nanmean(values, axis=0))
    np.testing.assert_allclose(std[ok], np.nanstd(values, axis=0, ddof=1)[ok])
    band = curve_band(np.array([[1.0, np.nan], [3.0, np.nan]]))
    assert band[1][0] == pytest.approx(math.sqrt(2)) and math.isnan(band[0][1])
    other = load_run(runs["ppo"])  # the same run's seeds as 3, 4, 5: another run of the arm
    moved = dataclasses.replace(other, config={**other.config, "seeds": [3, 4, 5]}, metrics={
        re.sub(r"/seed_(\d+)$", lambda m: f"/seed_{int(m.group(1)) + 3}", k): v
        for k, v in other.metrics.items()})
    st, vals, seeds = pooled_curves([moved, rec], "charts/hvalue")
    assert vals.shape == (6, 3) and seeds == [3, 4, 5, 0, 1, 2]
    with pytest.raises(ValueError, match=r"^records: got seeds \[0, 1, 2\] in more than one "
                       r"run, accepted: runs of one arm on disjoint seeds"):
        pooled_curves([other, rec], "charts/hvalue")  # a copy and its original, say


def test_group_arms_names_arms_by_the_given_label(runs: dict[str, Path]) -> None:
    """Pooled by setup, named by ``label``, ordered by ``sort_key`` (else by name); setups
    of one name are told apart by the keys in which they differ."""
    records = find_runs([runs["root"]])
    assert lam_of(records[0].config) >= 0.0 and lam_of({}) == 0.0
    with pytest.raises(ValueError, match=r"^config\['lam'\]: got 'x'"):
        lam_of({"lam": "x"})
    by_algo = group_arms(records, lambda c: algo_of(c).upper())
    names = [name for _, name in by_algo]  # by name: no sort_key
    assert names[0] == "DDPG" and len(names) == 3
    assert names[1].startswith("PPO [d2_capacity=1000, ") and "lam=0.125" in names[1]
    assert names[2].startswith("PPO [d2_capacity=<absent>, ") and "lam=<absent>" in names[2]
    # the paper's names and order (paper_figs/arms.py)
    arms = _script("arms").paper_arms(records)
    assert list(arms) == [("Pendulum-v1", "PPO"), ("Pendulum-v1", "PPO+H (K=4, lam=2^-3)"),
                          ("Pendulum-v1", "DDPG+H (K=4, lam=2^-3)")]


# ---------------------------------------------------------------------------------------
# paper_figs


def test_arm_label_variants() -> None:
    arms = _script("arms")
    arm_label, format_lam = arms.arm_label, arms.format_lam
    ppo = {"algo": "ppo", "lam": 0.0, "k": 16, "gamma": 0.99, "h_gamma": 0.99,
           "h_reward_norm": "none", "d2_capacity": 1000}
    assert arm_label(ppo) == "PPO"
    assert arm_label({**ppo, "h_reward_norm": "minmax", "h_gamma": 0.8}) == "PPO"  # lam 0
    assert arm_label({**ppo, "lam": 0.125}) == "PPO+H (K=16, lam=2^-3)"
    assert arm_label({**ppo, "lam": 2 ** -6, "h_reward_norm": "minmax", "h_gamma": 0.8}) == \
        "PPO+H authors' variant (K=16, lam=2^-6, minmax, h_gamma 0.8)"
    assert arm_label({**ppo, "lam": 0.1, "k": 8, "h_reward_norm": "zscore",
                      "d2_capacity": 800}) == "PPO+H (K=8, lam=0.1, zscore, D2 800)"
    assert arm_label({**ppo, "lam": 0.125, "h_gamma": 0.9}) == \
        "PPO+H (K=16, lam=2^-3, h_gamma 0.9)"
    ddpg = {**ppo, "algo": "ddpg", "gamma": 0.995, "h_gamma": 0.995,
            "prioritized_replay": False}
    assert arm_label(ddpg) == "DDPG"
    assert arm_label({**ddpg, "prioritized_replay": True}) == "DDPG+PER"
    assert arm_label({**ddpg, "lam": 0.125}) == "DDPG+H (K=16, lam=2^-3)"
    assert arm_label({**ddpg, "lam": 0.125, "prioritized_replay": True}) == \
        "DDPG+PER+H (K=16, lam=2^-3)"
    assert arm_label({"gae_lambda": 0.95, "lam": 0.0}) == "PPO"  # config.json without algo
    assert [format_lam(x) for x in (0.125, 1.0, 2.0, 0.1, 0.0)] == \
        ["2^-3", "2^0", "2^1", "0.1", "0"]
    with pytest.raises(ValueError, match=r"^config: got .*accepted: a kspin.deep config"):
        arm_label({"lam": 0.0})
    assert arms.is_baseline(ppo) and arms.is_baseline(ddpg)
    assert not arms.is_baseline({**ddpg, "prioritized_replay": True})
    assert not arms.is_baseline({**ppo, "lam": 0.125})


def test_paper_numbers() -> None:
    pn = _script("paper_numbers")
    for tab in (pn.TABLE2, pn.TABLE8):
        assert list(tab) == list(pn.TASKS)
        for task, cells in tab.items():
            for cell in cells.values():
                assert sum(cell["counts"]) == 20 and len(cell["counts"]) == \
                    len(pn.POLICIES[task])
    red = pn.std_reductions("table2", 16)
    assert red["Ant"] == pytest.approx(85.6, abs=0.05)  # Sec. 5.3's upper end
    assert pn.paper_task("Walker2d-v5") == "Walker" and pn.paper_task("Pendulum-v1") is None
    assert pn.paper_entry("Hopper", 16)["std"] == 184.2
    assert pn.paper_entry("Hopper", 16, d2_capacity=800)["std"] == 246.1  # Table 8
    assert pn.paper_entry("Hopper", 4) is None


def test_table2(runs: dict[str, Path], tmp_path: Path) -> None:
    table2 = _script("table2")
    # an unfinished run: a copy without eval.json
    unf = tmp_path / "unfinished-ppo"
    unf.mkdir()
    for f in ("config.json", "metrics.csv"):
        shutil.copy(runs["ppo"] / f, unf / f)
    out = tmp_path / "t2"
    rc = table2.main([str(runs["root"]), str(unf), "--out", str(out), "--n-resamples", "999"])
    assert rc == 0
    res = _strict_json(out.with_suffix(".json"))
    md = out.with_suffix(".md").read_text()
    rows = {r["arm"]: r for r in res["rows"]}
    assert list(rows) == ["PPO", "PPO+H (K=4, lam=2^-3)", "DDPG+H (K=4, lam=2^-3)"]
    keys = {"env", "arm", "config", "n_seeds", "per_seed_means", "mean", "std", "gait_counts",
            "std_ratio_vs_ppo", "std_ratio_ci", "mean_diff", "mean_diff_ci",
            "std_reduction_pct", "std_reduction_ci", "paper"}
    a, b = _seed_means(runs["ppo"]), _seed_means(runs["pph"])
    for r in rows.values():
        assert keys <= set(r) and r["env"] == "Pendulum-v1" and r["paper"] is None
        assert r["gait_counts"] is None and r["config"]["env_id"] == "Pendulum-v1"
    base, pph = rows["PPO"], rows["PPO+H (K=4, lam=2^-3)"]
    assert base["n_seeds"] == 3 and base["per_seed_means"] == pytest.approx(a.tolist())
    assert base["std"] == pytest.approx(np.std(a, ddof=1))
    assert base["std_ratio_vs_ppo"] is None and base["std_ratio_ci"] is None
    assert base["mean_diff"] is None and base["std_reduction_pct"] is None
    ratio = np.std(b, ddof=1) / np.std(a, ddof=1)
    assert pph["std_ratio_vs_ppo"] == pytest.approx(ratio)
    assert pph["std_reduction_pct"] == pytest.approx(100 * (1 - ratio))
    assert pph["mean_diff"] == pytest.approx(b.mean() - a.mean())
    assert set(pph["std_ratio_ci"]) == {"low", "high", "method"} and pph["baseline"] == "PPO"
    ddpg = rows["DDPG+H (K=4, lam=2^-3)"]
    assert ddpg["baseline"] is None and ddpg["std_ratio_vs_ppo"] is None  # no DDPG run
    assert [u["path"] for u in res["unfinished"]] == [str(unf.resolve())]
    assert "## Unfinished runs" in md and "not classified" in md and "Table 8" in md
    for r in rows.values():  # 8-unit networks: neither preset's
        assert r["preset"]["name"] == "custom" and "hidden_sizes" in r["preset"]["differs"]
    assert "| PPO+H (K=4, lam=2^-3) | custom (vs paper: " in md and "| 192 | 3 |" in md


def test_table2_preset_of() -> None:
    """A row's preset is read from its config: task, steps, H-term and PER aside."""
    from kspin.deep.algos import DDPGConfig, PPOConfig

    preset_of = _script("table2").preset_of

    def cfg(cls: type, name: str, **kw: object) -> dict:
        return json.loads(cls.preset(name, **kw).to_json())

    pph = cfg(PPOConfig, "cleanrl", env_id="Ant-v5", total_steps=4096, seeds=(3, 4), lam=0.125,
              h_reward_norm="minmax", h_gamma=0.8, eval_episodes=7, seed_groups=2)
    assert preset_of(pph) == {"name": "cleanrl", "differs": [], "closest": "cleanrl"}
    old = {k: v for k, v in pph.items() if k != "precision"}  # a run from before the field
    assert preset_of(old)["name"] == "cleanrl"
    assert preset_of(cfg(PPOConfig, "paper"))["name"] == "paper"
    per = cfg(DDPGConfig, "paper", prioritized_replay=True, steps_per_iteration=100)
    assert preset_of({**per, "algo": "ddpg-per"})["name"] == "paper"
    assert preset_of(cfg(DDPGConfig, "cleanrl", lam=0.125))["name"] == "cleanrl"
    odd = cfg(PPOConfig, "cleanrl", learning_rate=1e-3, n_steps=1024)
    assert preset_of(odd) == {"name": "custom", "differs": ["learning_rate", "n_steps"],
                              "closest": "cleanrl"}
    assert preset_of(cfg(DDPGConfig, "paper", tau=0.01))["differs"] == ["tau"]


def test_table2_paper_numbers_gaits_and_duplicates(runs: dict[str, Path],
                                                   tmp_path: Path) -> None:
    table2 = _script("table2")
    # the PPO+H run relabelled as Hopper-v5 with K = 16 and gait labels on every seed
    fake = tmp_path / "hopper-pph"
    shutil.copytree(runs["pph"], fake)
    cfg = json.loads((fake / "config.json").read_text())
    (fake / "config.json").write_text(json.dumps({**cfg, "env_id": "Hopper-v5", "k": 16}))
    ev = json.loads((fake / "eval.json").read_text())
    for s, lab in zip(("0", "1", "2"), ("hopping", "diving", "hopping"), strict=True):
        ev["seeds"][s]["gait"] = {"label": lab}
    (fake / "eval.json").write_text(json.dumps(ev))
    out = tmp_path / "t2"
    assert table2.main([str(fake), "--out", str(out), "--n-resamples", "99"]) == 0
    (row,) = _strict_json(out.with_suffix(".json"))["rows"]
    assert row["gait_counts"] == {"hopping": 2, "diving": 1}
    assert row["paper"]["table"] == "table2" and row["paper"]["std"] == 184.2
    assert row["paper"]["same_h_setting"] is True  # lam 2^-3, raw rewards, D2 1000
    # the same seeds of one arm in two run directories
    dup = tmp_path / "dup"
    shutil.copytree(runs["pph"], dup)
    with pytest.raises(ValueError, match=r"^paths: got seed 0 in both"):
        table2.build_table(find_runs([runs["pph"], dup]), n_resamples=99)


def test_table2_ddpg_baseline(runs: dict[str, Path], tmp_path: Path) -> None:
    """DDPG arms (DDPG+H, DDPG+PER) compare with plain DDPG (lam 0, no PER)."""
    table2 = _script("table2")
    cfg = json.loads((runs["ddpg_h"] / "config.json").read_text())
    for name, change in (("ddpg", {"lam": 0.0}),
                         ("ddpg-per", {"lam": 0.0, "prioritized_replay": True})):
        shutil.copytree(runs["ddpg_h"], tmp_path / name)
        (tmp_path / name / "config.json").write_text(json.dumps({**cfg, **change}))
    res = table2.build_table(find_runs([runs["ddpg_h"], tmp_path]), n_resamples=99)
    rows = {r["arm"]: r for r in res["rows"]}
    assert list(rows) == ["DDPG", "DDPG+PER", "DDPG+H (K=4, lam=2^-3)"]
    assert rows["DDPG"]["baseline"] is None and rows["DDPG"]["std_ratio_vs_ppo"] is None
    assert rows["DDPG+PER"]["baseline"] == rows["DDPG+H (K=4, lam=2^-3)"]["baseline"] == "DDPG"
    assert rows["DDPG+H (K=4, lam=2^-3)"]["std_ratio_vs_ppo"] == pytest.approx(1.0)  # same runs
    assert rows["DDPG+PER"]["mean_diff"] == pytest.approx(0.0)


def test_table2_flags_an_arm_with_fewer_seeds_than_its_baseline(tmp_path: Path) -> None:
    """Half of a split point finished: the row says it has fewer seeds than its baseline."""
    table2 = _script("table2")
    h = ([-1.0] * 20, [-2.0] * 20)
    _fake_run(tmp_path / "ppo", PPO_CFG, [3000.0 + 10 * s for s in range(20)], ["hopping"] * 20, *h)
    _fake_run(tmp_path / "pph", PPH_CFG, [3000.0 + 5 * s for s in range(10)], ["hopping"] * 10,
              h[0][:10], h[1][:10])
    res = table2.build_table(find_runs([tmp_path]), n_resamples=99)
    rows = {r["arm"]: r for r in res["rows"]}
    pph = rows["PPO+H authors' variant (K=16, lam=2^-9, minmax, h_gamma 0.8)"]
    assert (pph["n_seeds"], pph["baseline_n_seeds"]) == (10, 20)
    assert rows["PPO"]["baseline_n_seeds"] is None
    md = table2.render_markdown(res, "cmd")
    assert "| 10 of the baseline's 20 |" in md and "| 20 |" in md
    # both halves in: no flag
    _fake_run(tmp_path / "pph2", PPH_CFG, [3000.0] * 10, ["hopping"] * 10, h[0][:10], h[1][:10],
              first_seed=10)
    res = table2.build_table(find_runs([tmp_path]), n_resamples=99)
    assert [r["n_seeds"] for r in res["rows"]] == [20, 20]
    assert "| 10 of the baseline's 20 |" not in table2.render_markdown(res, "c")


def test_figures(runs: dict[str, Path], tmp_path: Path) -> None:
    for name in ("fig4_returns", "fig6_hvalues", "fig7_k_ablation"):
        out = tmp_path / f"{name}.png"
        assert _script(name).main([str(runs["root"]), "--out", str(out)]) == 0
        data = out.read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 10_000, name
    assert _script("fig4_returns").main([str(runs["ppo"]), "--smooth", "2", "--column",
                                         "charts/hvalue", "--out",
                                         str(tmp_path / "h.png")]) == 0


def test_figure_and_table_errors(runs: dict[str, Path], tmp_path: Path,
                                 capsys: pytest.CaptureFixture[str]) -> None:
    empty = tmp_path / "empty"
    empty.mkdir()
    for name in ("table2", "fig4_returns", "fig6_hvalues", "fig7_k_ablation"):
        assert _script(name).main([str(empty), "--out", str(tmp_path / name)]) == 2
        assert "error: paths: got" in capsys.readouterr().err
        with pytest.raises(SystemExit) as ex:  # no paths at all
            _script(name).main([])
        assert ex.value.code == 2
    # Fig. 7 needs a PPO+H run
    assert _script("fig7_k_ablation").main([str(runs["ddpg_h"]), "--out",
                                            str(tmp_path / "f7.png")]) == 2
    assert "accepted: at least one PPO+H run" in capsys.readouterr().err
    assert _script("fig4_returns").main([str(runs["ppo"]), "--column", "charts/nope",
                                         "--out", str(tmp_path / "f4.png")]) == 2
    assert "error: column: got 'charts/nope'" in capsys.readouterr().err
    assert not (tmp_path / "f4.png").exists() and not (tmp_path / "f7.png").exists()


def test_all_quick_runs_a_tiny_sweep_and_writes_every_table_and_figure(tmp_path: Path) -> None:
    import importlib.util

    spec = importlib.util.spec_from_file_location("paper_figs_all", ROOT / "paper_figs/all.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    assert mod.main(["--quick", "--out", str(tmp_path)]) == 0
    rows = json.loads((tmp_path / "results" / "table2.json").read_text())["rows"]
    assert {r["arm"] for r in rows} == {"PPO", "PPO+H (K=4, lam=2^-3)", "PPO+H (K=8, lam=2^-3)"}
    assert all(r["n_seeds"] == 2 and len(r["per_seed_means"]) == 2 for r in rows)
    for name in ("fig4_returns.png", "fig6_hvalues.png", "fig7_k_ablation.png"):
        png = (tmp_path / "figures" / name).read_bytes()
        assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 10_000, name
    assert mod.main([]) == 2  # no inputs: a clear error


# ---------------------------------------------------------------------------------------
# paper_figs/empirical_claims.py: verdicts on synthetic run directories of known numbers

PPO_CFG = {"algo": "ppo", "env_id": "Hopper-v5", "lam": 0.0, "k": 16, "h_gamma": 0.99,
           "h_reward_norm": "none", "gamma": 0.99, "total_steps": 1000,
           "hidden_sizes": [64, 64], "activation": "tanh"}
PPH_CFG = {**PPO_CFG, "lam": 2.0 ** -9, "h_reward_norm": "minmax", "h_gamma": 0.8}


def _fake_run(path: Path, config: dict, seed_means: list[float], gaits: list[str],
              h_first: list[float], h_last: list[float], first_seed: int = 0) -> Path:
    """A finished run directory of seeds ``first_seed``, ``first_seed + 1``, ...: config.json,
    eval.json (one test episode per seed, its gait label) and a metrics.csv whose
    charts/hvalue goes from ``h_first`` to ``h_last``."""
    path.mkdir(parents=True)
    seeds = list(range(first_seed, first_seed + len(seed_means)))
    (path / "config.json").write_text(json.dumps({**config, "seeds": seeds}))
    (path / "eval.json").write_text(json.dumps({"seeds": {
        str(s): {"returns": [m], "mean": m, "gait": {"label": g}}
        for s, m, g in zip(seeds, seed_means, gaits, strict=True)}}))
    cols = ["update", "global_step"] + [f"charts/hvalue/seed_{s}" for s in seeds]
    lines = [",".join(cols)]
    for t in range(20):  # the first and last 2 rows (10% each) are h_first and h_last
        vals = [h_first[i] if t < 10 else h_last[i] for i in range(len(seeds))]
        lines.append(",".join(str(v) for v in [t, 50 * (t + 1), *vals]))
    (path / "metrics.csv").write_text("\n".join(lines) + "\n")
    return path


def _rows_by_id(paths: list[Path]) -> dict[str, dict]:
    ec = _script("empirical_claims")
    return {r["id"]: r for r in ec.empirical_rows(find_runs(paths), n_resamples=999)}


def test_empirical_claims_verdicts_follow_the_intervals(tmp_path: Path) -> None:
    rng = np.random.default_rng(0)
    ppo = (3000 + 500 * rng.standard_normal(20)).tolist()
    tight = (3000 + 50 * rng.standard_normal(20)).tolist()  # ratio ~0.1, CI below 1
    wide = (3000 + 2500 * rng.standard_normal(20)).tolist()  # ratio ~5, CI above 1
    hop, dive = ["hopping"] * 20, ["hopping"] * 10 + ["diving"] * 10
    falls = ([-1.0] * 20, [-5.0] * 20)
    _fake_run(tmp_path / "a" / "ppo", PPO_CFG, ppo, dive, *falls)
    b = _fake_run(tmp_path / "a" / "pph", PPH_CFG, tight, hop, *falls)
    rows = _rows_by_id([tmp_path / "a"])
    r = rows["table2_std_hopper"]
    assert r["status"] == "computed"
    assert r["verdict"].startswith("holds (ratio 0."), r["verdict"]
    assert "; family-wise (Bonferroni over the 1 task, 95.00% CI " in r["verdict"]
    assert r["verdict"].endswith("): a reduction (PPO+H here: PPO+H authors' variant (K=16, "
                                 "lam=2^-9, minmax, h_gamma 0.8), not the paper's H setting)")
    assert r["numbers"]["ppo_h"]["std_ratio_ci"]["high"] < 1
    g = rows["table2_gaits_hopper"]  # 20/20 against 10/20: Fisher p = 0.0002
    assert g["verdict"].startswith("holds (20/20 hopping against PPO's 10/20, p = 0.000")
    assert g["verdict"].endswith("every PPO+H seed is stationary")
    assert rows["fig6_hvalue"]["verdict"] == "holds (in every seed of every H-term arm)"
    for task in ("halfcheetah", "ant", "humanoid", "swimmer", "walker"):
        assert rows[f"table2_std_{task}"]["status"] == (
            f"not computed: no finished {task_env(task)} run of PPO yet")
    assert rows["fig4_ddpg_hopper"]["status"] == \
        "not computed: no finished Hopper-v5 run of DDPG yet"
    # raw-reward H only (PPO): its hopping and diving seeds end at the same H, -5
    assert rows["sec53_stationary_low_h"]["verdict"] == (
        "not shown (lower in 0, higher in 0, no difference shown in 1 of 1 arm(s))")

    shutil.rmtree(b)
    _fake_run(b, PPH_CFG, wide, dive, [-1.0] * 20, [-0.5] * 20)  # spread grows, H rises
    rows = _rows_by_id([tmp_path / "a"])
    assert rows["table2_std_hopper"]["verdict"].startswith("does not hold: the spread grows")
    assert rows["table2_gaits_hopper"]["verdict"] == \
        "does not hold: 10/20 hopping against PPO's 10/20"
    assert rows["fig6_hvalue"]["verdict"].startswith(
        "does not hold: it rises in most seeds of Hopper-v5 PPO+H authors' variant")

    shutil.rmtree(b)  # the same spread as PPO: CI contains 1 and the paper's ratio 0.20 is
    _fake_run(b, PPH_CFG, ppo, hop[:10] + ["diving"] * 6 + ["hopping"] * 4,  # below it
              [-1.0] * 20, [-5.0] * 10 + [-0.5] * 10)  # H falls in 10 seeds, rises in 10
    rows = _rows_by_id([tmp_path / "a"])
    r = rows["table2_std_hopper"]
    assert r["verdict"].startswith("does not hold: no reduction shown"), r["verdict"]
    assert r["numbers"]["paper_std_ratio"] == pytest.approx(184.2 / 905.3, rel=1e-3)
    assert rows["table2_gaits_hopper"]["verdict"].startswith("not shown: 14/20 hopping "
                                                             "against PPO's 10/20, p = ")
    assert rows["fig6_hvalue"]["verdict"] == ("not shown: as many seeds rise as fall in "
                                              "Hopper-v5 PPO+H authors' variant (K=16, "
                                              "lam=2^-9, minmax, h_gamma 0.8) (min-max rewards)")


def _six_tasks(root: Path, ppo_share: dict[str, float], swimmer_scale: float) -> None:
    """PPO and PPO+H on the six tasks, 20 seeds each at normal quantiles: PPO's mean at
    ``ppo_share`` (default 0.9) of the paper's PPO mean; PPO+H with the same seeds' spread
    (std ratio 1) except on Swimmer (std ratio ``swimmer_scale``)."""
    pn = _script("paper_numbers")
    q = norm.ppf((np.arange(20) + 0.5) / 20)
    for task in pn.TASKS:
        mean = ppo_share.get(task, 0.9) * pn.TABLE2[task]["PPO"]["mean"]
        sd = 0.3 * mean
        cfg = {**PPO_CFG, "env_id": pn.GYM_IDS[task]}
        gait = [pn.POLICIES[task][0]] * 20
        h = ([-1.0] * 20, [-2.0] * 20)
        _fake_run(root / task / "ppo", cfg, (mean + sd * q).tolist(), gait, *h)
        scale = swimmer_scale if task == "Swimmer" else 1.0
        _fake_run(root / task / "pph", {**PPH_CFG, "env_id": pn.GYM_IDS[task]},
                  (mean + scale * sd * q).tolist(), gait, *h)


def test_std_ratio_family_wise_and_the_regime_rule(tmp_path: Path) -> None:
    # Swimmer's std ratio 0.62: its 95% CI excludes 1, its Bonferroni CI (99.17%) does not;
    # Ant's PPO at 30% of the paper's PPO mean: under half, not the paper's regime
    _six_tasks(tmp_path / "f", {"Ant": 0.3}, 0.62)
    table2 = _script("table2")
    tasks = sorted((tmp_path / "f").iterdir())
    res = table2.build_table(find_runs(tasks), n_resamples=999)
    fam = res["std_ratio_family"]
    assert fam["n_tests"] == 6 and fam["method"] == "Bonferroni"
    assert fam["per_test_confidence"] == pytest.approx(1 - 0.05 / 6)
    assert fam["chance_one_by_chance"] == pytest.approx(1 - 0.95 ** 6)
    sides = {t["task"]: (t["per_task"], t["familywise"]) for t in fam["tasks"]}
    assert sides == {t: ("below", "contains") if t == "Swimmer" else ("contains", "contains")
                     for t in ("HalfCheetah", "Ant", "Humanoid", "Hopper", "Swimmer", "Walker")}
    assert (fam["n_below"], fam["n_below_familywise"]) == (1, 0)
    sw = next(t for t in fam["tasks"] if t["task"] == "Swimmer")
    assert sw["std_ratio"] == pytest.approx(0.62)
    assert sw["std_ratio_ci"]["high"] < 1 < sw["std_ratio_ci_familywise"]["high"]
    assert next(t for t in fam["tasks"] if t["task"] == "Ant")["ppo_share_of_paper"] == \
        pytest.approx(0.3)
    pph_rows = [r for r in res["rows"] if not r["is_baseline"]]
    assert all(r["std_ratio_ci_familywise"] is not None for r in pph_rows)
    assert all(r["std_ratio_ci_familywise"] is None for r in res["rows"] if r["is_baseline"])
    md = table2.render_markdown(res, "cmd")
    assert "## Family-wise: PPO+H authors' variant" in md
    assert "| Swimmer-v5 | 20 / 20 | 0.62 |" in md and "| below 1: smaller spread |" in md
    assert "excludes 1 on 1 of 6 (below: Swimmer; above: none)" in md
    assert "26% (1 - 0.95^6)" in md and "it excludes 1 on 0 of 6" in md
    # the percentile intervals of the same resamples beside BCa's, per task and family-wise
    for t in fam["tasks"]:
        for key in ("std_ratio_ci_percentile", "std_ratio_ci_familywise_percentile"):
            assert t[key]["method"] == "percentile"
            assert t[key]["low"] < t["std_ratio"] < t[key]["high"]
        wide, narrow = t["std_ratio_ci_familywise_percentile"], t["std_ratio_ci_percentile"]
        assert wide["low"] <= narrow["low"] and narrow["high"] <= wide["high"]
    assert "Sensitivity: the percentile intervals of the same resamples exclude 1 on" in md

    rows = _rows_by_id(tasks)
    v = rows["table2_std_swimmer"]["verdict"]
    assert v.startswith("holds only per task (ratio 0.62, 95% CI 0."), v  # the paper's 0.52 in it
    assert "; family-wise (Bonferroni over the 6 tasks, 99.17% CI 0." in v
    assert v.endswith("): no reduction shown (PPO+H here: PPO+H authors' variant (K=16, "
                      "lam=2^-9, minmax, h_gamma 0.8), not the paper's H setting)")
    assert rows["table2_std_walker"]["verdict"].startswith("does not hold: no reduction shown")
    for cid in ("table2_std_ant", "table2_gaits_ant"):
        v = rows[cid]["verdict"]
        assert v.startswith("not tested in the paper's regime: PPO here reaches 30% of the "
                            "paper's PPO return (1249.2 against 4164.0; the rule: under "
                            "50%); "), v
        assert rows[cid]["numbers"]["ppo_share_of_paper"] == pytest.approx(0.3)
    assert "per task the ratio 1.00 (95% CI " in rows["table2_std_ant"]["verdict"]
    assert rows["table2_gaits_ant"]["verdict"].endswith(
        "on these runs: does not hold: 20/20 running against PPO's 20/20; every PPO+H seed "
        "is stationary")
    for task in ("halfcheetah", "humanoid", "hopper", "swimmer", "walker"):  # at 90%
        assert "regime" not in rows[f"table2_std_{task}"]["verdict"]
        assert "regime" not in rows[f"table2_gaits_{task}"]["verdict"]


def task_env(task: str) -> str:
    return {"halfcheetah": "HalfCheetah-v5", "ant": "Ant-v5", "humanoid": "Humanoid-v5",
            "swimmer": "Swimmer-v5", "walker": "Walker2d-v5"}[task]


def test_empirical_claims_edge_cases_do_not_crash(tmp_path: Path) -> None:
    # one PPO seed: the ratio and its interval are undefined -> "not shown", not a crash
    _fake_run(tmp_path / "e" / "ppo", PPO_CFG, [3000.0], ["hopping"], [-1.0], [-2.0])
    _fake_run(tmp_path / "e" / "pph", {k: v for k, v in PPH_CFG.items()},
              [3000.0, 3100.0], ["hopping", "diving"], [-1.0, -1.0], [-2.0, -2.0])
    rows = _rows_by_id([tmp_path / "e"])
    assert rows["table2_std_hopper"]["verdict"].startswith(
        "not shown: the std ratio or its interval is undefined")
    # a seed without a gait label: the gait row says so
    _fake_run(tmp_path / "u" / "ppo", PPO_CFG, [1.0, 2.0, 3.0], ["hopping", None, "diving"],
              [0.0] * 3, [0.0] * 3)
    _fake_run(tmp_path / "u" / "pph", PPH_CFG, [1.0, 2.0, 3.0], ["hopping"] * 3,
              [0.0] * 3, [0.0] * 3)
    assert _rows_by_id([tmp_path / "u"])["table2_gaits_hopper"]["status"].startswith(
        "not computed: seeds of PPO on Hopper-v5 without a gait label")


DDPG_CFG = {"algo": "ddpg", "env_id": "Hopper-v5", "lam": 0.0, "k": 16, "gamma": 0.995,
            "h_gamma": 0.995, "h_reward_norm": "none", "prioritized_replay": False,
            "total_steps": 1000, "hidden_sizes": [256, 256, 256], "activation": "relu"}


def test_empirical_claims_ddpg_family_as_real_runs_record_it(tmp_path: Path) -> None:
    rng = np.random.default_rng(1)
    gait = ["hopping"] * 10
    h = ([-1.0] * 10, [-2.0] * 10)
    # --algo ddpg-per is recorded as algo "ddpg" with prioritized_replay true
    _fake_run(tmp_path / "d" / "ddpg", DDPG_CFG, (2000 + 600 * rng.standard_normal(10))
              .tolist(), gait, *h)
    _fake_run(tmp_path / "d" / "per", {**DDPG_CFG, "prioritized_replay": True},
              (2100 + 600 * rng.standard_normal(10)).tolist(), gait, *h)
    _fake_run(tmp_path / "d" / "h-paper", {**DDPG_CFG, "lam": 0.125},
              (500 + 600 * rng.standard_normal(10)).tolist(), gait, *h)  # far lower
    _fake_run(tmp_path / "d" / "h-authors", {**DDPG_CFG, "lam": 0.125, "h_gamma": 0.8,
                                             "h_reward_norm": "minmax"},
              (4000 + 30 * rng.standard_normal(10)).tolist(), gait, *h)  # higher, tighter
    _fake_run(tmp_path / "d" / "per-h", {**DDPG_CFG, "lam": 0.125,
                                         "prioritized_replay": True}, (9000 + 30 * rng.standard_normal(10)).tolist(), gait, *h)  # not DDPG+H
    r = _rows_by_id([tmp_path / "d"])["fig4_ddpg_hopper"]
    assert r["status"] == "computed", r["status"]
    assert r["verdict"].startswith("holds only when DDPG+H is DDPG+H authors' variant"), \
        r["verdict"]
    assert "DDPG+H (K=16, lam=2^-3): does not hold (lower return than DDPG, lower return " \
        "than DDPG+PER" in r["verdict"]
    assert len(r["numbers"]["ddpg_h"]) == 2  # the PER+H run is neither DDPG+H nor DDPG+PER


def test_empirical_claims_stationary_h(tmp_path: Path) -> None:
    gaits = ["hopping"] * 10 + ["diving"] * 10
    h_last = [-6.0 + 0.01 * s for s in range(10)] + [-3.0 + 0.01 * s for s in range(10)]
    _fake_run(tmp_path / "r" / "ppo", PPO_CFG, [3000.0 + s for s in range(20)], gaits,
              [-1.0] * 20, h_last)
    rows = _rows_by_id([tmp_path / "r"])
    r = rows["sec53_stationary_low_h"]
    assert r["verdict"] == ("holds (lower in 1, higher in 0, no difference shown in 0 of 1 "
                            "arm(s))")
    (key, got), = r["numbers"].items()
    assert got["diff"] == pytest.approx(-3.0) and got["diff_ci"]["high"] < 0
    assert rows["fig6_hvalue"]["status"].startswith("not computed")  # no H-term arm
    shutil.rmtree(tmp_path / "r" / "ppo")  # the stationary seeds end higher: refuted
    _fake_run(tmp_path / "r" / "ppo", PPO_CFG, [3000.0 + s for s in range(20)], gaits,
              [-1.0] * 20, h_last[10:] + h_last[:10])
    assert _rows_by_id([tmp_path / "r"])["sec53_stationary_low_h"]["verdict"] == (
        "does not hold (lower in 0, higher in 1, no difference shown in 0 of 1 arm(s))")

    # the audit's command line with --results: tests/test_claims.py (one audit run for both)


def _other_network(runs: dict[str, Path], dest: Path) -> Path:
    """Copies of the PPO and PPO+H runs with another network (another setup, as another
    preset would give)."""
    for name in ("ppo", "pph"):
        shutil.copytree(runs[name], dest / name)
        cfg = json.loads((dest / name / "config.json").read_text())
        (dest / name / "config.json").write_text(json.dumps({**cfg, "hidden_sizes": [5, 7]}))
    return dest


def test_table2_section_compares_its_arms_among_themselves(runs: dict[str, Path],
                                                          tmp_path: Path) -> None:
    """``--section TITLE PATHS``: another stage's runs (here the same PPO and PPO+H runs with
    another network, as a preset change would give) get their own tables, their arms
    compared with that section's baseline only; the main table is as without it."""
    table2 = _script("table2")
    other = _other_network(runs, tmp_path / "other")
    # the section's PPO differs from the main one: its seed 0 scores 50 more
    ev = json.loads((other / "ppo" / "eval.json").read_text())
    ev["seeds"]["0"]["returns"] = [r + 50.0 for r in ev["seeds"]["0"]["returns"]]
    (other / "ppo" / "eval.json").write_text(json.dumps(ev))
    plain, with_sec = tmp_path / "plain", tmp_path / "sec"
    assert table2.main([str(runs["ppo"]), str(runs["pph"]), "--out", str(plain),
                        "--n-resamples", "99"]) == 0
    assert table2.main([str(runs["ppo"]), str(runs["pph"]), "--section", "Small networks",
                        str(other), "--out", str(with_sec), "--n-resamples", "99"]) == 0
    a, b = _strict_json(plain.with_suffix(".json")), _strict_json(with_sec.with_suffix(".json"))
    assert a["rows"] == b["rows"]
    (sec,) = b["sections"]
    assert sec["title"] == "Small networks" and len(sec["paths"]) == 1
    rows = {r["arm"]: r for r in sec["rows"]}
    assert list(rows) == ["PPO", "PPO+H (K=4, lam=2^-3)"]
    pph = rows["PPO+H (K=4, lam=2^-3)"]
    assert pph["baseline"] == "PPO"
    assert pph["mean_diff"] == pytest.approx(pph["mean"] - rows["PPO"]["mean"])
    assert rows["PPO"]["mean"] != a["rows"][0]["mean"]  # its own, shifted PPO
    md = with_sec.with_suffix(".md").read_text()
    assert "## Small networks" in md and md.index("## Small networks") < md.index(
        "## Unfinished runs")
    assert "--section 'Small networks'" in b["command"]
    with pytest.raises(SystemExit):
        table2.main([str(runs["ppo"]), "--section", "only a title", "--out", str(plain)])


def test_table2_section_shows_the_cross_seed_agreement(runs: dict[str, Path],
                                                       tmp_path: Path) -> None:
    """A section directory with an ``agreement.json`` (``kspin.deep.agreement --out``) gets
    the seeds' disagreement and PPO+H's agreement ratio beside the std ratio, the numbers
    of that file; a table without one keeps its columns; a broken file is refused."""
    from kspin.deep import agreement

    table2 = _script("table2")
    stage = tmp_path / "stage"
    for name in ("ppo", "pph"):
        shutil.copytree(runs[name], stage / name)
    report, arrays = agreement.measure({"ppo": stage / "ppo", "pph": stage / "pph"}, "ppo",
                                       per_episode=4, n_resamples=99, rng=0)
    agreement.write(report, arrays, stage)
    out = tmp_path / "t2"
    assert table2.main([str(runs["ppo"]), str(runs["pph"]), "--section", "Stage", str(stage),
                        "--out", str(out), "--n-resamples", "99"]) == 0
    res = _strict_json(out.with_suffix(".json"))
    (sec,) = res["sections"]
    rows = {r["arm"]: r for r in sec["rows"]}
    ppo, pph = rows["PPO"], rows["PPO+H (K=4, lam=2^-3)"]
    cmp_ = report["against_baseline"]["pph"]
    assert ppo["disagreement"] == pytest.approx(report["arms"]["ppo"]["disagreement"])
    assert pph["disagreement"] == pytest.approx(report["arms"]["pph"]["disagreement"])
    assert pph["agreement_ratio_vs_baseline"] == pytest.approx(cmp_["ratio"])
    assert pph["agreement_ratio_ci"] == cmp_["ratio_ci"]
    assert pph["agreement_probe_states"] == report["probe"]["n_states"]
    assert ppo["agreement_ratio_vs_baseline"] is None
    assert pph["agreement_uniform"] == report["scale"]["independent_uniform"]
    md = out.with_suffix(".md").read_text()
    main_md, sec_md = md.split("## Stage", 1)
    assert "agreement ratio" not in main_md and "agreement ratio [95% CI]" in sec_md
    line = next(x for x in sec_md.splitlines() if x.startswith("| PPO+H"))
    assert f"| {pph['disagreement']:.3f} | {cmp_['ratio']:.2f} [" in line
    assert "| (baseline) |" in next(x for x in sec_md.splitlines() if x.startswith("| PPO |"))
    assert "agreement" not in json.dumps(res["rows"])  # the main rows: no agreement keys
    assert "`" + str(stage / "agreement.json") in sec_md  # the section names its source
    u = report["scale"]["independent_uniform"]
    assert f"uniformly at random would disagree by {u:.3f}." in sec_md
    # header, separator and rows of the section's table have the same number of cells
    lines = sec_md.split("### ", 1)[1].splitlines()
    first = next(i for i, x in enumerate(lines) if x.startswith("|"))
    table = [x for x in lines[first:] if x.startswith("|")][:4]  # header, separator, 2 arms
    assert len(table) == 4 and len({x.count("|") for x in table}) == 1, table
    # run_dirs relative to the agreement's own directory, read from elsewhere: still matched
    rel = json.loads((stage / "agreement.json").read_text())
    for name in ("ppo", "pph"):
        rel["arms"][name]["run_dir"] = name
    (stage / "agreement.json").write_text(json.dumps(rel))
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    cwd = Path.cwd()
    os.chdir(elsewhere)
    try:
        sec2 = table2.section("Stage", [stage], 99)
    finally:
        os.chdir(cwd)
    assert {r["arm"]: r["agreement_ratio_vs_baseline"] for r in sec2["rows"]} == {
        "PPO": None, "PPO+H (K=4, lam=2^-3)": pytest.approx(cmp_["ratio"])}
    bad_seeds = {**rel, "arms": {**rel["arms"], "pph": {**rel["arms"]["pph"], "seeds": [7]}}}
    (stage / "agreement.json").write_text(json.dumps(bad_seeds))
    with pytest.raises(ValueError, match="seeds"):
        table2.section("Stage", [stage], 99)
    elsewhere_runs = {**rel, "arms": {n: {**a, "run_dir": f"gone/{n}-x"}
                                      for n, a in rel["arms"].items()}}
    (stage / "agreement.json").write_text(json.dumps(elsewhere_runs))
    with pytest.raises(ValueError, match="run_dir are runs of this table"):
        table2.section("Stage", [stage], 99)
    (stage / "agreement.json").write_text('{"baseline": "ppo"}')
    assert table2.main([str(runs["ppo"]), "--section", "Stage", str(stage), "--out",
                        str(out), "--n-resamples", "99"]) == 2
    claims = _script("claims")  # refused before any claim is computed
    assert claims.main(["--quick", "--stage", "s", str(stage), "--out", str(tmp_path)]) == 2
    assert claims.main(["--quick", "--stage", "a b", str(runs["ppo"]), "--out",
                        str(tmp_path)]) == 2  # a bad stage name, refused as early


def test_fig4_by_preset_puts_each_preset_in_a_panel(runs: dict[str, Path],
                                                     tmp_path: Path) -> None:
    """``--by-preset``: the same arms under another preset get a panel of their own, with the
    same plain arm names (not the names two setups of one task get when pooled together)."""
    fig4 = _script("fig4_returns")
    other = _other_network(runs, tmp_path / "other")
    recs = find_runs([runs["ppo"], runs["pph"], other])
    names = {fig4.preset_name(r.config) for r in recs}
    assert len(names) == 2
    arms = fig4.collect(recs, "charts/episodic_return", by_preset=True)
    assert sorted({a.where for a in arms}) == sorted(f"{arms[0].env}, {n}" for n in names)
    assert sorted(a.label for a in arms) == ["PPO", "PPO", "PPO+H (K=4, lam=2^-3)",
                                             "PPO+H (K=4, lam=2^-3)"]
    together = fig4.collect(recs, "charts/episodic_return")
    assert len({a.where for a in together}) == 1 and any("[" in a.label for a in together)
    out = tmp_path / "f4.png"
    assert fig4.main([str(runs["ppo"]), str(runs["pph"]), str(other), "--by-preset",
                      "--out", str(out)]) == 0
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_stage_rows_are_the_stage_against_its_own_ppo(tmp_path: Path) -> None:
    """``empirical_claims.stage_rows``: another stage's std and gait rows come from its own
    table (its PPO+H against its own PPO) for its tasks only, under suffixed ids."""
    ec = _script("empirical_claims")
    rng = np.random.default_rng(1)
    h = ([1.0] * 20, [0.5] * 20)
    _fake_run(tmp_path / "ppo", PPO_CFG, (1500 + 800 * rng.standard_normal(20)).tolist(),
              ["diving"] * 12 + ["hopping"] * 8, *h)
    _fake_run(tmp_path / "pph", PPH_CFG, (1500 + 80 * rng.standard_normal(20)).tolist(),
              ["hopping"] * 20, *h)
    t2 = _script("table2")
    rows = {r["id"]: r for r in ec.stage_rows("paper_preset",
                                             t2.section("paper_preset", [tmp_path], 999))}
    assert sorted(rows) == ["table2_gaits_hopper_paper_preset", "table2_std_hopper_paper_preset"]
    std = rows["table2_std_hopper_paper_preset"]
    assert std["section"] == "Sec. 5.3, Table 2 (stage paper_preset)"
    assert std["numbers"]["ppo"]["n_seeds"] == 20 and std["verdict"].startswith("holds")
    assert rows["table2_gaits_hopper_paper_preset"]["verdict"].startswith("holds")
    with pytest.raises(ValueError, match="^name: got 'a b'"):
        ec.stage_rows("a b", t2.section("a b", [tmp_path], 99))


def test_stage_agreement_row_follows_the_ratio_interval(tmp_path: Path) -> None:
    """``table2_agreement_<task>_<stage>``: from the stage's agreement.json (the report
    kspin.deep.agreement writes; here written by hand), the verdict follows the ratio's CI:
    below 1 'agree more' (and how far from one policy), above 1 does not hold, across 1 not
    shown; no agreement.json, no row."""
    ec = _script("empirical_claims")
    rng = np.random.default_rng(2)
    h = ([1.0] * 20, [0.5] * 20)
    ppo = _fake_run(tmp_path / "ppo", PPO_CFG, (1500 + 800 * rng.standard_normal(20)).tolist(),
                    ["diving"] * 20, *h)
    pph = _fake_run(tmp_path / "pph", PPH_CFG, (1500 + 700 * rng.standard_normal(20)).tolist(),
                    ["diving"] * 20, *h)
    t2 = _script("table2")
    assert "table2_agreement_hopper_s" not in {
        r["id"] for r in ec.stage_rows("s", t2.section("s", [tmp_path], 99))}
    for (lo, hi), start in (((0.5, 0.9), "holds only when read as 'the seeds agree more'"),
                            ((1.1, 1.6), "does not hold: PPO+H's seeds agree less"),
                            ((0.8, 1.2), "not shown: the ratio's 95% CI 0.80 to 1.20")):
        scale = {} if lo == 0.5 else {"scale": {"independent_uniform": 0.382}}
        (tmp_path / "agreement.json").write_text(json.dumps({
            "env_id": "Hopper-v5", "baseline": "ppo", **scale,
            "arms": {"ppo": {"run_dir": str(ppo), "disagreement": 0.2, "seeds": list(range(20))},
                     "pph": {"run_dir": str(pph), "disagreement": 0.14,
                             "seeds": list(range(20))}},
            "against_baseline": {"pph": {"ratio": 0.7, "n_probe_states": 600,
                                         "ratio_ci": {"low": lo, "high": hi,
                                                      "method": "percentile"}}}}))
        rows = {r["id"]: r for r in ec.stage_rows("s", t2.section("s", [tmp_path], 99))}
        row = rows["table2_agreement_hopper_s"]
        assert row["verdict"].startswith(start), row["verdict"]
        assert row["section"] == "Abstract, Sec. 1, Sec. 4.1 (stage s)"
        assert "600 probe states" in row["summary"]
        assert ("PPO 0.200, PPO+H 0.140 (fractions of the action range"
                + ("; random actions: 0.382)" if scale else ")")) in row["summary"]
        assert row["numbers"]["ppo_h"]["agreement_ratio_vs_baseline"] == 0.7


SAC_CFG = {"algo": "sac", "env_id": "HalfCheetah-v5", "lam": 0.0, "k": 16, "gamma": 0.99,
           "h_gamma": None, "h_reward_norm": "none", "total_steps": 1000,
           "hidden_sizes": [256, 256]}


def test_sac_rows_pick_the_common_arm_and_follow_the_intervals(tmp_path: Path) -> None:
    """``sac_std_<task>``: the SAC+H arm both tasks have is the one judged; a clearly smaller
    spread on both tasks holds family-wise; a lower return does not hold whatever the spread;
    no SAC+H run on a task is not computed."""
    ec = _script("empirical_claims")
    table2 = _script("table2")
    rng = np.random.default_rng(3)
    h = ([1.0] * 20, [0.5] * 20)
    sach = {**SAC_CFG, "lam": 2.0 ** -9, "h_reward_norm": "minmax", "h_gamma": 0.8}
    other = {**sach, "lam": 2.0 ** -3}
    for env, tight_mean in (("HalfCheetah-v5", 6000.0), ("Hopper-v5", 3000.0)):
        d = tmp_path / env
        _fake_run(d / "sac", {**SAC_CFG, "env_id": env},
                  (tight_mean + 1000 * rng.standard_normal(20)).tolist(), ["running"] * 20, *h)
        _fake_run(d / "sach", {**sach, "env_id": env},
                  (tight_mean + 100 * rng.standard_normal(20)).tolist(), ["running"] * 20, *h)
    # a second SAC+H arm on HalfCheetah only (S1's grid): not the one judged
    _fake_run(tmp_path / "HalfCheetah-v5" / "other", {**other, "env_id": "HalfCheetah-v5"},
              (1000 + 10 * rng.standard_normal(20)).tolist(), ["running"] * 20, *h)
    res = table2.build_table(find_runs([tmp_path / "HalfCheetah-v5", tmp_path / "Hopper-v5"]),
                             n_resamples=999)
    rows = res["rows"]
    # the table's family-wise view is the same arm's against SAC over the two tasks
    fam = res["std_ratio_family"]
    assert fam["baseline_name"] == "SAC" and fam["n_tests"] == 2
    assert fam["arm"].startswith("SAC+H authors' variant (K=16, lam=2^-9")
    assert {t["env"] for t in fam["tasks"]} == {"HalfCheetah-v5", "Hopper-v5"}
    assert all(t["familywise"] == "below" and t["paper_ppo_mean"] is None for t in fam["tasks"])
    md = table2.render_markdown(res, "cmd")
    assert "std ratio against SAC over the paper's tasks" in md and "seeds (SAC+H / SAC)" in md
    assert 'read for "SAC+H reduces the spread over the two tasks"' in md
    # HalfCheetah alone has two SAC+H arms and no common one: no family-wise part at all
    alone = table2.build_table(find_runs([tmp_path / "HalfCheetah-v5"]), n_resamples=99)
    assert alone["std_ratio_family"]["n_tests"] == 0
    assert "Family-wise" not in table2.render_markdown(alone, "cmd")
    assert table2.family_line(alone["std_ratio_family"]).startswith("No family-wise view")
    got = {r["id"]: r for r in ec.sac_rows(rows, n_resamples=999)}
    assert sorted(got) == ["sac_std_halfcheetah", "sac_std_hopper"]
    for r in got.values():
        assert r["verdict"].startswith("holds ("), r["verdict"]
        assert r["numbers"]["sac_h"]["arm"].startswith("SAC+H authors' variant (K=16, lam=2^-9")
        assert r["numbers"]["n_tests"] == 4  # S1's three arms, one picked, and S2's
        assert r["numbers"]["familywise_confidence"] == pytest.approx(0.9875)
        assert r["summary"].endswith("gaits: SAC running 20, SAC+H running 20"), r["summary"]
    # the judged arm at a lower return: does not hold, its smaller spread named
    low = [dict(r) for r in rows]
    for r in low:
        if r["arm"].startswith("SAC+H") and "2^-9" in r["arm"]:
            r["per_seed_means"] = [x - 2000.0 for x in r["per_seed_means"]]
    v = {r["id"]: r["verdict"] for r in ec.sac_rows(low, n_resamples=999)}
    assert all(x.startswith("does not hold: the return drops") and "held low" in x
               for x in v.values()), v
    # HalfCheetah alone (S1 before S2), its one arm judged: still the whole family's level
    one = [r for r in rows if r["env"] == "HalfCheetah-v5" and "2^-3" not in r["arm"]]
    got = {r["id"]: r for r in ec.sac_rows(one, n_resamples=999)}
    assert got["sac_std_hopper"]["status"].startswith("not computed")
    assert got["sac_std_halfcheetah"]["numbers"]["n_tests"] == 4
    assert got["sac_std_halfcheetah"]["numbers"]["familywise_confidence"] == pytest.approx(
        0.9875)
    # no SAC+H on Hopper and two on HalfCheetah: no arm to judge
    only = [r for r in rows if not (r["env"] == "Hopper-v5" and r["arm"] != "SAC")]
    got = {r["id"]: r for r in ec.sac_rows(only, n_resamples=999)}
    assert got["sac_std_hopper"]["status"].startswith("not computed")
    assert got["sac_std_halfcheetah"]["status"] == "not computed: no single SAC+H arm on " \
        "HalfCheetah-v5 (arms: [\"SAC+H authors' variant (K=16, lam=2^-3, minmax, h_gamma " \
        "0.8)\", \"SAC+H authors' variant (K=16, lam=2^-9, minmax, h_gamma 0.8)\"])"


def test_table2_records_a_section_title_as_one_readable_shell_word() -> None:
    """The recorded command quotes a title with an apostrophe in double quotes (not as
    '...'"'"'...'), and every form reads back through the shell as the same one word."""
    import shlex

    table2 = _script("table2")
    cases = {"docs/results/x": "docs/results/x", "a b": "'a b'",
             "Table 2 in the paper's Table 6 settings (--preset paper)":
                 '"Table 2 in the paper\'s Table 6 settings (--preset paper)"',
             "it's $HOME": "'it'\"'\"'s $HOME'"}
    for word, shown in cases.items():
        assert table2.shell_word(word) == shown
        assert shlex.split(table2.shell_word(word)) == [word]


def test_an_agreement_report_with_a_non_finite_ratio_is_read() -> None:
    """A baseline whose seeds all act alike has disagreement 0, so an arm's ratio is inf or
    nan, which the report writes as null: still the report kspin.deep.agreement writes."""
    table2 = _script("table2")
    rep = {"baseline": "ppo",
           "arms": {"ppo": {"run_dir": "a", "disagreement": 0.0, "seeds": [0, 1]},
                    "pph": {"run_dir": "b", "disagreement": 0.1, "seeds": [0, 1]}},
           "against_baseline": {"pph": {"ratio": None, "n_probe_states": 10, "ratio_ci": {
               "low": None, "high": None, "method": None}}}}
    assert table2._valid_report(rep)
    assert not table2._valid_report({**rep, "against_baseline": {"pph": {
        "ratio": "high", "n_probe_states": 10, "ratio_ci": rep["against_baseline"]["pph"][
            "ratio_ci"]}}})


def test_an_arm_whose_baseline_differs_in_more_than_its_switch_is_marked(tmp_path: Path) -> None:
    """PPO+H whose only PPO has other hidden sizes: the row names the keys beyond the
    H-term in which its baseline differs (JSON) and marks its comparison (Markdown)."""
    table2 = _script("table2")
    h = ([1.0] * 20, [0.5] * 20)
    rng = np.random.default_rng(4)
    _fake_run(tmp_path / "ppo", PPO_CFG, (1500 + 800 * rng.standard_normal(20)).tolist(),
              ["diving"] * 20, *h)
    _fake_run(tmp_path / "pph", {**PPH_CFG, "hidden_sizes": [256, 256]},
              (1500 + 700 * rng.standard_normal(20)).tolist(), ["diving"] * 20, *h)
    res = table2.build_table(find_runs([tmp_path]), n_resamples=99)
    (row,) = [r for r in res["rows"] if not r["is_baseline"]]
    assert row["baseline_differs"] == ["hidden_sizes"]
    md = "\n".join(table2.render_markdown(res, "cmd").splitlines())
    assert f"{table2.UNLIKE} {row['arm']}: compared with PPO, whose setup also differs in " \
        "hidden_sizes" in md
    same = table2.build_table(find_runs([tmp_path / "ppo"]), n_resamples=99)
    assert all(r["baseline_differs"] is None for r in same["rows"])


def test_a_task_with_two_setups_of_the_arm_is_left_out_of_the_family(tmp_path: Path) -> None:
    """Two PPO+H setups of the family's arm on one task (another keep_fraction): the task is
    not counted twice in the Bonferroni family but left out, and the family line says so."""
    table2 = _script("table2")
    h = ([1.0] * 20, [0.5] * 20)
    rng = np.random.default_rng(5)
    _fake_run(tmp_path / "ppo", PPO_CFG, (1500 + 800 * rng.standard_normal(20)).tolist(),
              ["diving"] * 20, *h)
    for name, extra in (("a", {}), ("b", {"keep_fraction": 0.5})):
        _fake_run(tmp_path / name, {**PPH_CFG, **extra},
                  (1500 + 600 * rng.standard_normal(20)).tolist(), ["diving"] * 20, *h)
    fam = table2.build_table(find_runs([tmp_path]), n_resamples=99)["std_ratio_family"]
    assert fam["n_tests"] == 0 and fam["ambiguous_envs"] == ["Hopper-v5"]
    assert "Left out: Hopper-v5, where two setups of the arm ran" in table2.family_line(fam)
