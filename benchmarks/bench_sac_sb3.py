"""Is kspin's SAC the SAC people run? kspin against Stable-Baselines3's ``SAC``, measured.

On HalfCheetah-v5 with SB3's default settings (kspin's ``--preset sb3``), the same seeds,
steps and test episodes on both sides:

    python benchmarks/bench_sac_sb3.py run --impl kspin --seeds 0 1 2 --out runs/sac_sb3    # one process
    python benchmarks/bench_sac_sb3.py run --impl kspin --seeds 3 4 5 6 --out runs/sac_sb3  # another
    python benchmarks/bench_sac_sb3.py run --impl sb3 --seed S --out runs/sac_sb3  # one process per seed, S = 0..6
    python benchmarks/bench_sac_sb3.py report --root runs/sac_sb3 --out docs/results/sac_sb3.json

kspin's side is one batched run directory per seed list (``runs/sac_sb3/kspin/seeds_0_1_2``)
that checkpoints every 10 iterations and resumes (``run`` again continues it; ``python -m
kspin.deep.sweep`` is not needed); an SB3 seed's run is redone from its start if it was cut
off. Both sides are evaluated by the same code (:func:`kspin.deep.evaluate.evaluate`):
``--eval-episodes`` deterministic test episodes per seed from the same reset seeds (episode
``j`` of seed ``s`` from ``derive_seed(s, 4, j)``), SB3's ``predict(deterministic=True)``
(tanh of the mean, scaled to the bounds) against kspin's ``bias + scale * tanh(mu)``; and
both sides' test episodes 0-9 get gait labels by the same rules
(:func:`kspin.deep.gaits.label_seed`; kspin's through ``label_run``), so that a seed that
learnt another gait shows as one. The report gives each side's mean ± std over seeds, gait
counts and SB3 - kspin's mean difference with a bootstrap CI (``kspin.deep.stats.compare``)
and the exact permutation test's p (a bootstrap over 3 seeds undercovers): "same within
noise" where that CI holds 0, "different" where it does not and p < 0.05, else "not
settled" (``harness.peer_comparison``).

The settings are SB3's on both sides (``sb3_kwargs``): Adam 3e-4 everywhere, buffer 1e6,
100 warm-up steps, batch 256, tau 0.005, gamma 0.99, one gradient step per env step, the
entropy coefficient learnt from 1.0 towards ``-act_dim``, 2 x 256 relu networks, log std
clipped to [-20, 2]. What differs is not a setting: SB3 draws its noise from torch's global
generator and its warm-up actions from the action space's, kspin from per-seed numpy
generators, so the same seed is not the same run on both sides, only the same experiment.
"""

from __future__ import annotations

import argparse
import json
import shutil
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch
from harness import machine, peer_comparison

from kspin.deep import train
from kspin.deep.algos import SACConfig
from kspin.deep.checkpoint import CHECKPOINT, atomic_write_json
from kspin.deep.envs import STREAM_EVAL, derive_seed
from kspin.deep.evaluate import evaluate
from kspin.deep.gaits import label_run, label_seed

ENV = "HalfCheetah-v5"
SEEDS = (0, 1, 2)
STEPS = 100_000
EVAL_EPISODES = 20
GAIT_EPISODES = 10  # test episodes 0-9 of each seed, labelled as kspin.deep.gaits.label_run does


def kspin_config(seeds: tuple[int, ...], steps: int, out: Path,
                 eval_episodes: int = EVAL_EPISODES) -> SACConfig:
    return SACConfig.preset("sb3", env_id=ENV, seeds=seeds, total_steps=steps,
                            eval_episodes=eval_episodes, gait_episodes=GAIT_EPISODES,
                            out=str(out), quiet=True, checkpoint_every=10,
                            torch_threads=1).validate()


def sb3_kwargs(cfg: SACConfig) -> dict[str, Any]:
    """SB3 ``SAC`` arguments for kspin's ``cfg`` (module docstring)."""
    return dict(
        learning_rate=cfg.learning_rate, buffer_size=cfg.buffer_size,
        learning_starts=cfg.learning_starts, batch_size=cfg.batch_size, tau=cfg.tau,
        gamma=cfg.gamma, train_freq=cfg.train_freq, gradient_steps=cfg.gradient_steps,
        ent_coef="auto" if cfg.ent_coef_init == 1.0 else f"auto_{cfg.ent_coef_init}",
        target_update_interval=cfg.target_network_frequency, target_entropy="auto",
        device="cpu",
        policy_kwargs=dict(net_arch=list(cfg.hidden_sizes), activation_fn=torch.nn.ReLU,
                           optimizer_kwargs={"eps": cfg.adam_eps}),
    )


def run_sb3(seed: int, steps: int, out: Path, eval_episodes: int = EVAL_EPISODES) -> None:
    """Train SB3's SAC on one seed, evaluate it, write ``out/eval.json``."""
    import gymnasium as gym
    from stable_baselines3 import SAC

    torch.set_num_threads(1)
    cfg = kspin_config((seed,), steps, out, eval_episodes)
    if cfg.lam or cfg.q_learning_rate is not None or cfg.log_std_squash != "clip" \
            or cfg.policy_frequency != 1:
        raise SystemExit("kspin_config: not SB3's SAC settings")
    env = gym.make(ENV)
    kwargs = sb3_kwargs(cfg)
    model = SAC("MlpPolicy", env, seed=seed, **kwargs)
    t0 = time.perf_counter()
    model.learn(total_timesteps=cfg.run_steps)
    wall = time.perf_counter() - t0

    def act(raw: np.ndarray) -> np.ndarray:  # [1, B, obs_dim] -> [1, B, act_dim]
        return model.predict(raw[0].astype(np.float32), deterministic=True)[0][None]

    result = evaluate(act, cfg, eval_episodes, description="SB3 deterministic (tanh of the mean)")
    result["seeds"][str(seed)]["gait"] = label_seed(
        ENV, lambda obs: model.predict(obs.astype(np.float32), deterministic=True)[0],
        [derive_seed(seed, STREAM_EVAL, j) for j in range(GAIT_EPISODES)],
        cfg.env_kwargs, cfg.resolved_max_episode_steps())
    result["train_wall_s"] = wall
    result["steps_per_seed"] = int(model.num_timesteps)
    out.mkdir(parents=True, exist_ok=True)
    atomic_write_json(out / "config.json", {"impl": "sb3", "seed": seed,
                                            "kspin_config": cfg.to_dict(),
                                            "sb3_kwargs": {k: repr(v) for k, v in kwargs.items()}})
    atomic_write_json(out / "eval.json", result)


def cut_off_before_a_checkpoint(out: Path) -> bool:
    """Whether ``out`` holds a kspin run that was stopped before its first checkpoint
    (config.json, no checkpoint.pt, no eval.json): nothing there to resume from."""
    return ((out / "config.json").is_file() and not (out / CHECKPOINT).is_file()
            and not (out / "eval.json").is_file())


def run_kspin(seeds: tuple[int, ...], steps: int, out: Path,
              eval_episodes: int = EVAL_EPISODES) -> None:
    """kspin's SAC on all seeds as one batched run (resumed from its last checkpoint if it
    was cut off; started again if it was cut off before the first one)."""
    if cut_off_before_a_checkpoint(out):
        print(f"{out}: stopped before its first checkpoint; starting it again", flush=True)
        shutil.rmtree(out)
    if (out / "config.json").is_file() and not (out / "eval.json").is_file():
        train(resume=out)
    elif not (out / "eval.json").is_file():
        train(kspin_config(seeds, steps, out, eval_episodes))
    ev = json.loads((out / "eval.json").read_text())
    if any(len(ev["seeds"][str(s)].get("gait", {}).get("episodes", ())) != GAIT_EPISODES
           for s in seeds):  # a run made with another gait_episodes (seeds 0-6: the default 3)
        label_run(out, episodes=GAIT_EPISODES)


def kspin_dir(root: Path, seeds: tuple[int, ...]) -> Path:
    """Where kspin's run on ``seeds`` lives: ``root/kspin/seeds_0_1_2`` (one batched run per
    seed list; the report reads every one of them)."""
    return root / "kspin" / ("seeds_" + "_".join(str(int(s)) for s in seeds))


def report(root: Path, out: Path) -> dict[str, Any]:
    kdirs = sorted((root / "kspin").glob("seeds_*"))
    peers = peer_comparison(kdirs, root / "sb3")
    steps = {json.loads((d / "config.json").read_text())["total_steps"] for d in kdirs}
    if len(steps) != 1:
        raise SystemExit(f"{root / 'kspin'}: kspin's runs trained {sorted(steps)} steps per seed")
    peers["kspin"]["steps_per_seed"] = steps.pop()
    peers["kspin"]["runs"] = [str(d.relative_to(root)) for d in kdirs]
    result = {"env_id": ENV, "machine": machine(), **peers}
    atomic_write_json(out, result)
    return result


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("run")
    r.add_argument("--impl", choices=["kspin", "sb3"], required=True)
    r.add_argument("--seed", type=int, default=None, help="sb3: the one seed of this process")
    r.add_argument("--seeds", type=int, nargs="+", default=list(SEEDS), help="kspin: all seeds")
    r.add_argument("--steps", type=int, default=STEPS)
    r.add_argument("--out", type=Path, default=Path("runs/sac_sb3"))
    r.add_argument("--eval-episodes", type=int, default=EVAL_EPISODES)
    q = sub.add_parser("report")
    q.add_argument("--root", type=Path, default=Path("runs/sac_sb3"))
    q.add_argument("--out", type=Path, default=Path("docs/results/sac_sb3.json"))
    a = p.parse_args(argv)
    if a.cmd == "report":
        res = report(a.root, a.out)
        print(json.dumps({"verdict": res["verdict"], "mean_diff": res["sb3_minus_kspin"]["mean_diff"],
                          "ci": res["sb3_minus_kspin"]["mean_diff_ci"]}, indent=1))
        return 0
    if a.impl == "sb3":
        if a.seed is None:
            p.error("--seed: got none, accepted: the seed of this SB3 process")
        d = a.out / "sb3" / f"seed_{a.seed}"
        if (d / "eval.json").is_file():
            print(f"{d} is finished")
            return 0
        run_sb3(a.seed, a.steps, d, a.eval_episodes)
    else:
        run_kspin(tuple(a.seeds), a.steps, kspin_dir(a.out, tuple(a.seeds)), a.eval_episodes)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
