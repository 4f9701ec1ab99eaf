"""Gait labels (kspin.deep.gaits) and the renderer (kspin.deep.render).

Every label of every task on a synthetic trace built for it (and ``other`` on traces that
fit no rule); real short rollouts of all six tasks; the two CLIs on a tiny trained run.
"""

from __future__ import annotations

import dataclasses
import json
import math
import shutil
import subprocess
import sys
from functools import cache
from pathlib import Path

import numpy as np
import pytest

from kspin.deep.gaits import (
    LABELS,
    OTHER,
    RULES,
    Trace,
    classify,
    label_run,
    label_seed,
    labels_of,
    majority,
    record_trace,
    task_of,
)

TASKS = ("Swimmer-v5", "Hopper-v5", "Walker2d-v5", "HalfCheetah-v5", "Ant-v5", "Humanoid-v5")
PLANAR = ("Hopper", "Walker2d", "HalfCheetah")


@cache
def _template(env_id: str) -> Trace:
    """A one-step real trace: the task's dt, state sizes, geom and body names, health."""
    return record_trace(env_id, lambda obs: np.zeros(64)[:_act_dim(env_id)], 0, max_steps=1)


@cache
def _act_dim(env_id: str) -> int:
    from kspin.deep.envs import make_env

    env = make_env(env_id)
    n = int(env.action_space.shape[0])
    env.close()
    return n


def periodic(steps: int, period: int, on: int, phase: int = 0) -> np.ndarray:
    """``[steps + 1]`` bool: on for ``on`` of every ``period`` steps, shifted by ``phase``."""
    return ((np.arange(steps + 1) + phase) % period) < on


def synth(env_id: str, steps: int = 1000, v: float = 0.0, pitch: float | np.ndarray = 0.0,
          z: float | np.ndarray | None = None, up_z: float | np.ndarray = 1.0,
          contact: dict[str, np.ndarray] | None = None, terminated: bool = False) -> Trace:
    """A trace of ``steps`` steps moving at ``v`` m/s along x with the given torso pitch
    (planar tasks, rad) or up-axis z component (Ant, Humanoid), height ``z`` and floor
    contacts per geom or body name (``[steps + 1]`` bools)."""
    tpl = _template(env_id)
    task = task_of(env_id)
    n = steps + 1
    qpos = np.zeros((n, tpl.qpos.shape[1]))
    qpos[:, 0] = v * tpl.dt * np.arange(n)
    torso_pos = np.zeros((n, 3))
    torso_pos[:, 0] = qpos[:, 0]
    if task in PLANAR:
        qpos[:, 1] = {"HalfCheetah": 0.0}.get(task, 1.25) if z is None else z
        qpos[:, 2] = pitch
        p = np.broadcast_to(np.asarray(pitch, dtype=float), (n,))
        up = np.stack([np.sin(p), np.zeros(n), np.cos(p)], axis=1)
        torso_pos[:, 2] = qpos[:, 1] + (0.7 if task == "HalfCheetah" else 0.0)
    else:
        if task != "Swimmer":
            qpos[:, 2] = {"Ant": 0.55, "Humanoid": 1.3}[task] if z is None else z
            qpos[:, 3] = 1.0
        u = np.broadcast_to(np.asarray(up_z, dtype=float), (n,))
        up = np.stack([np.sqrt(1 - u**2), np.zeros(n), u], axis=1)
        torso_pos[:, 2] = qpos[:, 2]
    c = np.zeros((n, len(tpl.contact_geoms)), dtype=bool)
    for name, on in (contact or {}).items():
        cols = [i for i, (g, b) in enumerate(zip(tpl.contact_geoms, tpl.contact_bodies,
                                                  strict=True)) if name in (g, b)]
        assert cols, name
        c[:, cols] |= np.asarray(on, dtype=bool)[:, None]
    term = np.zeros(steps, dtype=bool)
    trunc = np.zeros(steps, dtype=bool)
    (term if terminated else trunc)[-1] = True
    return dataclasses.replace(
        tpl, qpos=qpos, qvel=np.zeros((n, tpl.qvel.shape[1])), torso_pos=torso_pos,
        torso_up=up, contact=c, action=np.zeros((steps, tpl.action.shape[1])),
        reward=np.ones(steps), terminated=term, truncated=trunc, max_steps=max(1000, steps))


def ramp(steps: int, end: float, start: float = 0.0) -> np.ndarray:
    return np.linspace(start, end, steps + 1)


T = 1000
HOP = periodic(T, 40, 20)  # foot down half the time: flight phases
WALK = {"foot_left": periodic(T, 50, 25), "foot": periodic(T, 50, 25, phase=25)}
RUN_H = {"left_foot": periodic(T, 40, 15), "right_foot": periodic(T, 40, 15, phase=20)}
ANT_FEET = ("left_ankle_geom", "right_ankle_geom", "third_ankle_geom", "fourth_ankle_geom")

CASES = {
    # Hopper (dt 0.008 s: 1000 steps = 8 s)
    "hopper-hopping": ("Hopper-v5", "hopping", dict(v=2.0, contact={"foot": HOP})),
    "hopper-diving": ("Hopper-v5", "diving",
                      dict(steps=300, v=1.5, pitch=ramp(300, 0.25), terminated=True)),
    "hopper-balancing": ("Hopper-v5", "balancing", dict(v=0.05, contact={"foot": ~HOP | HOP})),
    "hopper-skating": ("Hopper-v5", OTHER, dict(v=2.0, contact={"foot": ~HOP | HOP})),
    "hopper-falls-back": ("Hopper-v5", OTHER,
                          dict(steps=300, v=0.5, pitch=ramp(300, -0.25), terminated=True)),
    # Walker2d (dt 0.008 s)
    "walker-walking": ("Walker2d-v5", "walking", dict(v=1.5, contact=WALK)),
    "walker-diving-fall": ("Walker2d-v5", "diving",
                           dict(steps=400, v=1.5, pitch=ramp(400, 1.1), terminated=True)),
    "walker-diving-lean": ("Walker2d-v5", "diving", dict(v=1.5, pitch=0.8, contact=WALK)),
    "walker-balancing-stands": ("Walker2d-v5", "balancing",
                                dict(v=0.0, contact={"foot": ~HOP | HOP})),
    "walker-balancing-one-leg": ("Walker2d-v5", "balancing",
                                 dict(v=1.5, contact={"foot": periodic(T, 50, 25)})),
    "walker-slow": ("Walker2d-v5", OTHER, dict(v=0.4, contact=WALK)),
    # HalfCheetah (dt 0.05 s: 1000 steps = 50 s)
    "cheetah-running": ("HalfCheetah-v5", "running", dict(v=5.0)),
    "cheetah-flipping": ("HalfCheetah-v5", "flipping", dict(v=3.0, pitch=math.pi)),
    "cheetah-somersaults": ("HalfCheetah-v5", "flipping",
                            dict(v=2.0, pitch=ramp(T, 6 * math.pi - 0.3, 0.3))),
    "cheetah-diving": ("HalfCheetah-v5", "diving", dict(v=3.0, pitch=0.8)),
    "cheetah-standing-nose-down": ("HalfCheetah-v5", "diving", dict(v=0.0, pitch=0.4)),
    "cheetah-diving-head": ("HalfCheetah-v5", "diving",
                            dict(v=2.0, pitch=0.2, contact={"head": periodic(T, 10, 5)})),
    "cheetah-balancing": ("HalfCheetah-v5", "balancing", dict(v=0.1)),
    "cheetah-rearing": ("HalfCheetah-v5", "balancing", dict(v=2.0, pitch=-1.0)),
    "cheetah-slow": ("HalfCheetah-v5", OTHER, dict(v=0.7)),
    # Ant (dt 0.05 s)
    "ant-running": ("Ant-v5", "running", dict(v=3.0, contact={g: ~HOP | HOP for g in ANT_FEET})),
    "ant-jumping": ("Ant-v5", "jumping", dict(v=2.0, contact={g: HOP for g in ANT_FEET})),
    "ant-jumps-out": ("Ant-v5", "jumping",
                      dict(steps=50, v=1.0, z=ramp(50, 1.05, 0.55), terminated=True,
                           contact={g: np.ones(51, bool) for g in ANT_FEET})),
    "ant-flipping": ("Ant-v5", "flipping", dict(v=0.5, up_z=-0.9, z=0.3,
                                                contact={"torso_geom": ~HOP | HOP})),
    "ant-standing": ("Ant-v5", OTHER, dict(v=0.1, contact={g: ~HOP | HOP for g in ANT_FEET})),
    # Humanoid (dt 0.015 s: 1000 steps = 15 s)
    "humanoid-two-legs": ("Humanoid-v5", "two-legs", dict(v=3.0, contact=RUN_H)),
    "humanoid-one-leg": ("Humanoid-v5", "one-leg",
                         dict(v=3.0, contact={"right_foot": periodic(T, 40, 15)})),
    "humanoid-one-leg-drags": ("Humanoid-v5", "one-leg",
                               dict(v=2.0, contact={"right_foot": periodic(T, 40, 15),
                                                    "left_foot": ~HOP | HOP})),
    "humanoid-backward": ("Humanoid-v5", "backward", dict(v=-1.0, contact=RUN_H)),
    "humanoid-stands": ("Humanoid-v5", OTHER,
                        dict(v=0.0, contact={"left_foot": ~HOP | HOP, "right_foot": ~HOP | HOP})),
    "humanoid-falls": ("Humanoid-v5", OTHER,
                       dict(steps=200, v=3.0, z=ramp(200, 0.9, 1.3), terminated=True,
                            contact={k: on[:201] for k, on in RUN_H.items()})),
    # Swimmer (dt 0.04 s: 1000 steps = 40 s)
    "swimmer-moving": ("Swimmer-v5", "moving", dict(v=0.15)),
    "swimmer-balancing": ("Swimmer-v5", "balancing", dict(v=0.02)),
    "swimmer-backward": ("Swimmer-v5", OTHER, dict(v=-0.2)),
    "swimmer-slow": ("Swimmer-v5", OTHER, dict(v=0.06)),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_synthetic_trace_gets_its_label(case):
    env_id, want, kwargs = CASES[case]
    g = classify(env_id, synth(env_id, **kwargs))
    assert g.label == want, (g.rule, g.features)
    assert (g.margin >= 0) == (want != OTHER), (g.margin, g.rule)
    assert all(math.isfinite(v) for v in g.features.values())
    assert g.label in labels_of(env_id)


def test_every_label_of_every_task_is_covered():
    covered = {(task_of(e), lab) for e, lab, _ in CASES.values()}
    for task, labels in LABELS.items():
        for lab in (*labels, OTHER):
            assert (task, lab) in covered, (task, lab)
        assert {r.label for r in RULES[task]} == set(labels)


def test_margin_is_the_relative_distance_to_the_threshold():
    g = classify("Swimmer-v5", synth("Swimmer-v5", v=0.15))
    assert g.label == "moving"
    assert g.margin == pytest.approx((0.15 - 0.075) / 0.075)
    assert g.features["forward_velocity_m_s"] == pytest.approx(0.15)
    g = classify("Swimmer-v5", synth("Swimmer-v5", v=0.06))  # between the two thresholds
    assert g.label == OTHER
    assert g.margin == pytest.approx(-min((0.075 - 0.06) / 0.075, (0.06 - 0.05) / 0.05))


def test_env_ids_by_base_name_and_errors():
    assert task_of("Hopper-v4") == task_of("Hopper-v5") == "Hopper"
    assert task_of("Humanoid-v5") == "Humanoid"
    with pytest.raises(ValueError, match=r"^env_id: got 'CartPole-v1', accepted: one of "
                                         r"Ant-v\*, .*\(tasks with gait rules\)$"):
        classify("CartPole-v1", synth("Hopper-v5", v=1.0))
    with pytest.raises(ValueError, match="env_id: got 'HumanoidStandup-v5'"):
        labels_of("HumanoidStandup-v5")
    with pytest.raises(ValueError, match="trace: got 'Hopper-v5'"):
        classify("Walker2d-v5", synth("Hopper-v5", v=1.0))
    with pytest.raises(ValueError, match="env_id: got 'CartPole-v1'"):
        label_seed("CartPole-v1", lambda o: np.zeros(1), [0])


def test_majority_and_ties():
    assert majority(["hopping", "diving", "hopping"]) == "hopping"
    assert majority(["hopping", "diving"]) == OTHER
    assert majority([]) == OTHER


@pytest.mark.parametrize("env_id", TASKS)
def test_real_short_rollout_classifies(env_id):
    rng = np.random.default_rng(0)
    n = _act_dim(env_id)
    trace = record_trace(env_id, lambda obs: rng.uniform(-1, 1, n), 123, max_steps=100)
    assert 1 <= trace.steps <= 100
    assert trace.qpos.shape[0] == trace.steps + 1 == trace.contact.shape[0]
    assert trace.terminated[-1] or trace.truncated[-1]
    assert trace.contact.shape[1] == len(trace.contact_geoms) == len(trace.contact_bodies)
    g = classify(env_id, trace)
    assert g.label in labels_of(env_id)
    assert all(math.isfinite(v) for v in g.features.values())
    back = Trace.from_dict(json.loads(json.dumps(trace.to_dict(), allow_nan=False)))
    assert classify(env_id, back) == g
    np.testing.assert_array_equal(back.contact, trace.contact)


def test_contacts_are_recorded():
    # a zero-action Hopper drops ~5 cm onto its foot and stays; a Humanoid lands
    hop = record_trace("Hopper-v5", lambda o: np.zeros(3), 0, max_steps=40)
    assert not hop.touching("foot")[0] and hop.touching("foot")[15:].all()  # drops, lands
    assert not hop.touching("torso")[1:].any()
    hum = record_trace("Humanoid-v5", lambda o: np.zeros(17), 0, max_steps=30)
    assert (hum.touching("left_foot") | hum.touching("right_foot")).any()
    with pytest.raises(ValueError, match="names: got"):
        hop.touching("wing")


# ---------------------------------------------------------------------------- CLIs


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("gaits") / "run"
    from kspin.deep.cli import main  # kspin-train, in this process

    assert main(["--env", "Hopper-v5", "--algo", "ppo", "--seeds", "0", "--total-steps", "128",
                 "--n-steps", "64", "--minibatch-size", "32", "--update-epochs", "1",
                 "--hidden-sizes", "8", "--k", "4", "--eval-episodes", "1", "--quiet",
                 "--out", str(out)]) == 0
    return out


def _gaits_cli(capsys, *argv: str) -> subprocess.CompletedProcess:
    """``kspin-gaits ARGV`` in this process (its console script runs as a process in
    tests/deep/test_entrypoints.py): exit status, stdout, stderr."""
    from kspin.deep.gaits import main

    capsys.readouterr()
    try:
        code = main(list(argv))
    except SystemExit as exc:
        code = exc.code if isinstance(exc.code, int) else 2
    out = capsys.readouterr()
    return subprocess.CompletedProcess(argv, code, out.out, out.err)


def _module(*args: str, timeout: int = 120) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", *args], capture_output=True, text=True,
                          timeout=timeout)


def test_gaits_cli_writes_labels_into_eval_json(tiny_run, tmp_path, capsys):
    run = tmp_path / "run"
    shutil.copytree(tiny_run, run)
    before = json.loads((run / "eval.json").read_text())
    r = _gaits_cli(capsys, str(run), "--episodes", "2")
    assert r.returncode == 0, r.stderr
    ev = json.loads((run / "eval.json").read_text())
    gait = ev["seeds"]["0"]["gait"]
    assert gait["label"] in labels_of("Hopper-v5")
    assert len(gait["episodes"]) == len(gait["features"]) == 2
    assert gait["reset_seeds"][0] == before["seeds"]["0"]["reset_seeds"][0]
    # the recorded episode is the run's test episode 0
    assert gait["returns"][0] == pytest.approx(before["seeds"]["0"]["returns"][0], rel=1e-5)
    assert ev["seeds"]["0"]["returns"] == before["seeds"]["0"]["returns"]
    assert "hopping" in r.stdout and gait["label"] in r.stdout


def test_gaits_cli_bad_input(tiny_run, tmp_path, capsys):
    unfinished = tmp_path / "unfinished"
    unfinished.mkdir()
    shutil.copy(tiny_run / "config.json", unfinished / "config.json")
    r = _gaits_cli(capsys, str(unfinished))
    assert r.returncode == 2
    assert r.stderr.startswith("error: run_dir:") and "policy.pt" in r.stderr
    with pytest.raises(ValueError, match="run_dir: .* has no config.json"):
        label_run(tmp_path)
    # a run of a task without gait rules
    other = tmp_path / "pendulum"
    shutil.copytree(tiny_run, other)
    cfg = json.loads((other / "config.json").read_text())
    cfg["env_id"] = "Pendulum-v1"
    (other / "config.json").write_text(json.dumps(cfg))
    with pytest.raises(ValueError, match="env_id: got 'Pendulum-v1', accepted: one of"):
        label_run(other)
    with pytest.raises(ValueError, match="seeds: got 7"):
        label_run(tiny_run, seeds=[7])


def test_labelling_a_run_without_eval_json_labels_nothing_before_refusing(
        tiny_run, tmp_path, monkeypatch):
    """A run stopped during its final evaluation has policy.pt but no eval.json: label_run
    refuses it at once, without recording any episode first."""
    import kspin.deep.gaits.labelling as lab

    run = Path(shutil.copytree(tiny_run, tmp_path / "run"))
    (run / "eval.json").unlink()

    def no_episodes(*args, **kwargs):
        raise AssertionError("an episode was recorded before the refusal")

    monkeypatch.setattr(lab, "label_seed", no_episodes)
    with pytest.raises(ValueError, match=r"run_dir: got .*accepted: a finished run directory "
                       r"with eval.json"):
        label_run(run)


def test_gaits_cli_prints_only_the_seeds_it_labelled(tiny_run, tmp_path, capsys):
    """``--seeds 0``: the report and its counts are the seeds labelled now, not older labels
    of other seeds that eval.json holds (made with another number of episodes)."""
    run = Path(shutil.copytree(tiny_run, tmp_path / "run"))
    ev = json.loads((run / "eval.json").read_text())
    ev["seeds"]["9"] = {**ev["seeds"]["0"], "gait": {**ev["seeds"]["0"]["gait"],
                                                     "label": "diving"}}
    (run / "eval.json").write_text(json.dumps(ev))
    r = _gaits_cli(capsys, str(run), "--episodes", "2", "--seeds", "0")
    assert r.returncode == 0, r.stderr
    assert "seed 0:" in r.stdout and "seed 9:" not in r.stdout


def test_gif_steps_keeps_at_most_max_frames_and_the_last_state() -> None:
    from types import SimpleNamespace

    from kspin.deep.render import gif_steps

    for steps, dt, cap in ((599, 0.05, 300), (1000, 0.008, 300), (7, 0.05, 3), (1, 0.05, 2)):
        got, frame_s = gif_steps(SimpleNamespace(steps=steps, dt=dt), 20.0, cap)
        assert len(got) <= cap and got[0] == 0 and got[-1] == steps, (steps, len(got))
        assert got == sorted(set(got)) and frame_s > 0


def test_render_run_refuses_a_max_steps_below_one(tiny_run, tmp_path):
    from kspin.deep.render import render_run

    with pytest.raises(ValueError, match=r"^max_steps: got 0, accepted: None \(the run's "
                       r"time limit\) or an int >= 1"):
        render_run(tiny_run, 0, tmp_path / "g.gif", max_steps=0)


def test_render_cli_writes_gif_and_filmstrip(tiny_run, tmp_path):
    from PIL import Image

    gif, strip = tmp_path / "gait.gif", tmp_path / "strip.png"
    r = _module("kspin.deep.render", str(tiny_run), "--seed", "0", "--out", str(gif),
                "--strip", str(strip), "--frames", "3", "--width", "96", "--height", "72",
                "--max-steps", "40")
    if r.returncode == 3 and "rendering failed" in r.stderr:
        pytest.skip(f"no offscreen OpenGL here: {r.stderr.strip()}")
    assert r.returncode == 0, r.stderr
    with Image.open(gif) as im:
        assert im.n_frames > 1
        assert im.size == (96, 72)
    with Image.open(strip) as im:
        assert im.format == "PNG"
        assert im.size[0] == 3 * (96 + 2) + 2 and im.size[1] > 72
    r = _module("kspin.deep.render", str(tiny_run), "--seed", "5", "--out", str(gif))
    assert r.returncode == 2 and r.stderr.startswith("error: seed: got 5")


@pytest.mark.slow  # renders in a process of its own; the render CLI's default test is above
def test_blind_filmstrip_has_rows_a_burst_and_no_label(tiny_run, tmp_path):
    from PIL import Image

    strip = tmp_path / "blind.png"
    r = _module("kspin.deep.render", str(tiny_run), "--seed", "0", "--out",
                str(tmp_path / "g.gif"), "--strip", str(strip), "--frames", "4", "--burst",
                "2", "--columns", "2", "--blind", "--width", "64", "--height", "48",
                "--max-steps", "30", "--max-gif-frames", "2")
    if r.returncode == 3 and "rendering failed" in r.stderr:
        pytest.skip(f"no offscreen OpenGL here: {r.stderr.strip()}")
    assert r.returncode == 0, r.stderr
    assert "gait" not in r.stdout and "return" not in r.stdout
    with Image.open(strip) as im:
        assert im.size[0] == 2 * (64 + 2) + 2
        assert im.size[1] > 3 * (48 + 2)  # 2 rows of the overview + 1 row of the burst


@pytest.mark.slow  # a benchmark script that renders strips (processes of its own)
def test_gait_validation_strips_then_report(tiny_run, tmp_path):
    """benchmarks/gait_validation.py: blind strips with a key, then the confusion table of
    the eye's labels against the rules' (relabelled from the stored features)."""
    script = Path(__file__).resolve().parents[2] / "benchmarks" / "gait_validation.py"
    out = tmp_path / "val"
    r = subprocess.run([sys.executable, str(script), "strips", str(tiny_run), "--out", str(out),
                        "--prefix", "h", "--frames", "2", "--burst", "2", "--width", "48",
                        "--height", "36"], capture_output=True, text=True, timeout=120)
    if r.returncode != 0 and "rendering failed" in r.stderr:
        pytest.skip("no offscreen OpenGL here")
    assert r.returncode == 0, r.stderr
    key = json.loads((out / "key.json").read_text())
    assert list(key) == ["h0"] and key["h0"]["split"] == "tune"
    assert (out / "strips" / "h0.png").is_file()
    from kspin.deep.gaits import label_features

    rules = label_features("Hopper-v5", key["h0"]["features"]).label
    wrong = next(lab for lab in labels_of("Hopper-v5") if lab != rules)
    (out / "eye.json").write_text(json.dumps({"h0": {"label": wrong, "note": "test"}}))
    md = tmp_path / "agreement.md"
    r = subprocess.run([sys.executable, str(script), "report", "--out", str(out), "--md",
                        str(md), "--json", str(tmp_path / "a.json")], capture_output=True,
                       text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    res = json.loads((tmp_path / "a.json").read_text())
    assert res["summary"]["tune"]["n"] == 1 and res["summary"]["tune"]["agree"] == 0
    assert res["summary"]["held-out"]["n"] == 0
    t = res["summary"]["all"]["confusion"]["Hopper"]
    assert t["counts"][t["labels"].index(wrong)][t["labels"].index(rules)] == 1
    assert "| h0 | tune | Hopper |" in md.read_text()
    (out / "eye.json").write_text(json.dumps({"h0": {"label": "flying"}}))
    r = subprocess.run([sys.executable, str(script), "report", "--out", str(out)],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode != 0 and "eye.json[h0].label: got 'flying'" in r.stderr


def test_filmstrip_grid_and_burst_without_opengl():
    from kspin.deep.render import burst_steps, filmstrip

    h, w = 40, 60
    frames = [np.full((h, w, 3), i * 20, dtype=np.uint8) for i in range(5)]
    img = filmstrip(frames, [0.1 * i for i in range(5)], ["a", "b"], columns=2,
                    stamps=[f"s{i}" for i in range(5)])
    rows = 3
    assert img.size[0] == 2 * (w + 2) + 2 and img.size[1] > rows * (h + 2)
    # frame 3 (row 1, column 1) is pasted where the grid puts it (its bottom-right corner,
    # away from the stamp in the top-left)
    header = img.size[1] - rows * (h + 2) - 2
    x, y = 2 + 1 * (w + 2), header + 2 + 1 * (h + 2)
    assert img.getpixel((x + w - 1, y + h - 1)) == (60, 60, 60)
    assert img.getpixel((2 + w - 1, header + 2 + 2 * (h + 2) + h - 1)) == (80, 80, 80)
    with pytest.raises(ValueError, match="columns: got 0"):
        filmstrip(frames, [0.0] * 5, columns=0)
    with pytest.raises(ValueError, match="times: got 4"):
        filmstrip(frames, [0.0] * 4)
    env_id, _, kw = CASES["hopper-hopping"]
    trace = synth(env_id, **kw)  # 1000 steps of 0.008 s
    steps = burst_steps(trace, 5, span_s=1.0)
    assert steps == [438, 469, 500, 532, 563]  # 125 steps (1 s) around step 500
    short = synth(env_id, steps=50, v=1.0)
    assert burst_steps(short, 3) == [0, 25, 50]  # clipped to the episode


def test_gait_report_from_a_handwritten_key(tmp_path):
    """The report alone (no rendering): the rules relabel stored features."""
    import importlib.util

    path = Path(__file__).resolve().parents[2] / "benchmarks" / "gait_validation.py"
    spec = importlib.util.spec_from_file_location("gait_validation", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    key, eye = {}, {}
    for i, case in enumerate(("hopper-hopping", "hopper-diving", "cheetah-running",
                              "cheetah-flipping")):
        env_id, label, kw = CASES[case]
        feats = classify(env_id, synth(env_id, **kw)).features
        key[f"t{i}"] = {"run": "r", "env_id": env_id, "seed": i, "split": mod.SPLITS[i % 2],
                        "features": {k: float(v) for k, v in feats.items()}}
        eye[f"t{i}"] = {"label": label if i != 3 else "running", "note": ""}
    (tmp_path / "key.json").write_text(json.dumps(key))
    (tmp_path / "eye.json").write_text(json.dumps(eye))
    res = mod.report([tmp_path])
    assert res["summary"]["tune"]["agree"] == 2 and res["summary"]["tune"]["n"] == 2
    assert res["summary"]["held-out"]["agree"] == 1 and res["summary"]["held-out"]["n"] == 2
    hc = res["summary"]["all"]["confusion"]["HalfCheetah"]
    assert hc["counts"][hc["labels"].index("running")][hc["labels"].index("flipping")] == 1
    only = mod.report([tmp_path], "tune")
    assert set(only["summary"]) == {"tune"} and {r["split"] for r in only["rows"]} == {"tune"}
    assert "| t3 | held-out | HalfCheetah |" in mod.markdown(res)


def test_wilson_interval_known_answers():
    import importlib.util

    path = Path(__file__).resolve().parents[2] / "benchmarks" / "gait_validation.py"
    spec = importlib.util.spec_from_file_location("gait_validation", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    lo, hi = mod.wilson(8, 10)  # Wilson (1927): 8/10 -> 0.490 to 0.943
    assert (round(lo, 3), round(hi, 3)) == (0.490, 0.943)
    assert mod.wilson(0, 5)[0] == 0.0 and mod.wilson(5, 5)[1] == 1.0
    assert all(math.isnan(x) for x in mod.wilson(0, 0))


def test_strip_header_blind_hides_the_answer():
    from kspin.deep.render import strip_header

    env_id, _, kw = CASES["hopper-hopping"]
    trace = synth(env_id, **kw)
    g = classify("Hopper-v5", trace)
    seen = " ".join(strip_header(trace, g))
    blind = " ".join(strip_header(trace, g, blind=True))
    assert g.label in seen and "return" in seen
    assert g.label not in blind and "return" not in blind and "steps" in blind


def test_label_features_relabels_stored_features():
    from kspin.deep.gaits import label_features

    env_id, _, kw = CASES["hopper-hopping"]
    trace = synth(env_id, **kw)
    g = classify("Hopper-v5", trace)
    again = label_features("Hopper-v5", dict(g.features))
    assert again == g
    with pytest.raises(ValueError, match="feats: got"):
        label_features("Hopper-v5", {"fell": 0.0})


def test_docs_show_the_rules_of_the_code():
    from kspin.deep.gaits import rules_table

    docs = Path(__file__).resolve().parents[2] / "docs" / "gaits.md"
    assert rules_table() in docs.read_text(), "regenerate the table in docs/gaits.md"



def test_pitch_is_the_attitude_not_the_turn_count() -> None:
    """The planar tasks' pitch qpos[2] is a hinge angle that counts whole turns: a
    HalfCheetah running upright after one full somersault (qpos[2] = 2 pi + 0.05) is pitched
    0.05 rad, so it runs and does not "dive" (a trained seed was labelled diving with a
    median hinge angle of 5.66 rad before the angle was wrapped)."""
    once_turned = synth("HalfCheetah-v5", v=5.0, pitch=2 * np.pi + 0.05)
    g = classify("HalfCheetah-v5", once_turned)
    assert g.label == "running"
    assert g.features["pitch_median_rad"] == pytest.approx(0.05)
    assert g.features["net_turns"] == pytest.approx(0.0)  # no turn during the episode


def test_relabel_record_recomputes_labels_from_the_stored_features() -> None:
    import json

    from kspin.deep.gaits import relabel_record

    ev = json.loads((Path(__file__).resolve().parents[2] / "docs/results/table2/stage3_tasks"
                     / "ppo,env_id=HalfCheetah-v5/eval.json").read_text())
    rec = ev["seeds"]["0"]["gait"]
    again = relabel_record("HalfCheetah-v5", rec)  # today's rules labelled it: unchanged
    assert again == rec
    flipped = {**rec, "features": [{**f, "upside_down_fraction": 0.9} for f in rec["features"]]}
    out = relabel_record("HalfCheetah-v5", flipped)
    assert out["episodes"] == ["flipping"] * len(rec["features"]) and out["label"] == "flipping"
    assert out["counts"] == {"flipping": len(rec["features"])} and out["returns"] == rec["returns"]
