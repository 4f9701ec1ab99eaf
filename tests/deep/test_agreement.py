"""kspin.deep.agreement: cross-seed policy agreement of finished runs."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest

from kspin.deep import train
from kspin.deep.agreement import (
    main,
    measure,
    probe_episode_observations,
    recompute,
    seed_actions,
    write,
)
from kspin.deep.results import archive_run
from kspin.deep.stats import policy_disagreement, uniform_disagreement

from .deep_helpers import tiny_config


@pytest.fixture(scope="module")
def two_arms(tmp_path_factory):
    root = tmp_path_factory.mktemp("agreement")
    runs = {}
    for name, lam in (("ppo", 0.0), ("pph", 0.125)):
        out = root / name
        train(tiny_config(seeds=(0, 1, 2), lam=lam, out=str(out)))
        runs[name] = out
    return runs


def test_probe_episode_is_eval_episode_0(two_arms) -> None:
    """The recorded states are those of the seed's test episode 0: as many as eval.json's
    length of that episode."""
    ev = json.loads((two_arms["ppo"] / "eval.json").read_text())
    x = probe_episode_observations(two_arms["ppo"], 1)
    assert x.shape == (ev["seeds"]["1"]["lengths"][0], 11)


def test_measure_and_recompute_from_the_saved_arrays(two_arms, tmp_path) -> None:
    report, arrays = measure(two_arms, "ppo", per_episode=5, n_resamples=200, rng=3)
    n_states = report["probe"]["n_states"]
    assert n_states == len(arrays["states"]) <= 2 * 3 * 5
    assert sorted(set(arrays["origin_arm"].tolist())) == [0, 1]  # states from both arms
    acts = seed_actions(two_arms["pph"], arrays["states"])
    np.testing.assert_array_equal(acts.astype(np.float32), arrays["actions/pph"])
    dis = policy_disagreement(acts, arrays["low"], arrays["high"])
    assert report["arms"]["pph"]["disagreement"] == pytest.approx(dis)
    cmp_ = report["against_baseline"]["pph"]
    assert cmp_["ratio"] == pytest.approx(dis / report["arms"]["ppo"]["disagreement"])
    # the scale beside it: random actions on Hopper's 3 action dimensions
    assert report["scale"]["independent_uniform"] == uniform_disagreement(3, rng=3)
    assert 0.37 < report["scale"]["independent_uniform"] < 0.39
    write(report, arrays, tmp_path)
    again = recompute(tmp_path / "agreement.npz", "ppo", n_resamples=200, rng=3)
    assert again["pph"]["ratio"] == pytest.approx(cmp_["ratio"], rel=1e-6)  # float32 actions
    # the same again: deterministic
    report2, _ = measure(two_arms, "ppo", per_episode=5, n_resamples=200, rng=3)
    assert report2 == report


def test_an_arms_interval_does_not_depend_on_the_arms_before_it(two_arms, tmp_path) -> None:
    """Each comparison with the baseline is drawn from the report's seed alone: with another
    arm compared first (a copy of PPO+H here), PPO+H's interval is the one a comparison of
    its actions with the baseline's gives from that seed by itself."""
    from kspin.deep.stats import compare_agreement

    other = shutil.copytree(two_arms["pph"], tmp_path / "other")
    report, arrays = measure({"ppo": two_arms["ppo"], "other": other, "pph": two_arms["pph"]},
                             "ppo", per_episode=4, n_resamples=200, rng=5)
    states = arrays["states"]
    alone = compare_agreement(seed_actions(two_arms["ppo"], states),
                              seed_actions(two_arms["pph"], states), arrays["low"],
                              arrays["high"], n_resamples=200, rng=5).to_dict()
    got = report["against_baseline"]["pph"]["ratio_ci"]
    assert (got["low"], got["high"], got["method"]) == (
        pytest.approx(alone["ratio_ci"]["low"]), pytest.approx(alone["ratio_ci"]["high"]),
        alone["ratio_ci"]["method"])


def test_an_archive_with_policies_measures_like_the_run(two_arms, tmp_path) -> None:
    arch = {n: archive_run(d, tmp_path / n, policies=True) for n, d in two_arms.items()}
    a, _ = measure(two_arms, "ppo", per_episode=4, n_resamples=100, rng=0)
    b, _ = measure(arch, "ppo", per_episode=4, n_resamples=100, rng=0)
    assert a["against_baseline"] == b["against_baseline"]


def test_the_cli_writes_both_files_and_refuses_bad_arms(two_arms, tmp_path, capsys) -> None:
    assert main([f"ppo={two_arms['ppo']}", f"pph={two_arms['pph']}", "--baseline", "ppo",
                 "--out", str(tmp_path), "--per-episode", "3", "--n-resamples", "100"]) == 0
    assert {p.name for p in tmp_path.iterdir()} >= {"agreement.json", "agreement.npz"}
    with pytest.raises(SystemExit):
        main([f"ppo={two_arms['ppo']}", "--baseline", "dqn", "--out", str(tmp_path)])
    assert "baseline: got 'dqn', accepted: one of the arms ['ppo']" in capsys.readouterr().err


def test_an_unfinished_run_is_refused_naming_it(two_arms, tmp_path) -> None:
    broken = tmp_path / "unfinished"
    shutil.copytree(two_arms["pph"], broken)
    (broken / "policy.pt").unlink()
    with pytest.raises(ValueError, match="has no policy.pt"):
        measure({"ppo": two_arms["ppo"], "x": broken}, "ppo", per_episode=2, rng=0)
