"""Is kspin's PPO (and PPO+H) the PPO people run? kspin against Stable-Baselines3, measured.

On Hopper-v5 with CleanRL's PPO settings, the same seeds, steps and test episodes on both
sides: SB3's ``PPO`` against kspin's PPO, and ``kspin.sb3.PPOH`` against kspin's PPO+H in the
campaign's arm (the authors' variant: lam 2^-9, min-max rewards, H discount 0.8, K = 16):

    python benchmarks/bench_sb3_equivalence.py run --impl kspin --arm ppo --out runs/sb3_equivalence
    python benchmarks/bench_sb3_equivalence.py run --impl sb3 --arm ppo --seed 0 --out runs/sb3_equivalence
    ...                                                   (sb3: one process per seed)
    python benchmarks/bench_sb3_equivalence.py report --root runs/sb3_equivalence \
        --out docs/results/sb3_equivalence.json

Both sides are evaluated by the same code (:func:`kspin.deep.evaluate.evaluate`): 100
deterministic test episodes per seed from the same reset seeds (episode ``j`` of seed ``s``
from ``derive_seed(s, 4, j)``), the policy's Gaussian mean clipped to the action bounds,
SB3's observations normalised with its ``VecNormalize`` statistics frozen at the end.

The settings are matched where the two libraries can express the same thing (``SB3_PPO``
below) and listed where they cannot (docs/results.md, "kspin against Stable-Baselines3"):
SB3's value loss is the MSE where CleanRL's is half of it (so SB3's ``vf_coef`` is 0.25 for
CleanRL's 0.5), SB3 clips the value prediction and takes that loss alone where CleanRL
takes the larger of the clipped and unclipped ones, and SB3's learning rate for a rollout's
update has already decayed by that rollout's steps.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch
from harness import machine, peer_comparison

from kspin.deep import PPOConfig, train
from kspin.deep.checkpoint import atomic_write_json
from kspin.deep.evaluate import evaluate

ENV = "Hopper-v5"
SEEDS = (0, 1, 2, 3, 4)
STEPS = 300_000
EVAL_EPISODES = 100
ARMS: dict[str, dict[str, Any]] = {
    "ppo": {"lam": 0.0},
    "pph": {"lam": 2.0**-9, "h_reward_norm": "minmax", "h_gamma": 0.8, "k": 16},
}
"""The two arms: plain PPO, and the campaign's PPO+H (the authors' variant at lam 2^-9)."""


def kspin_config(arm: str, seeds: tuple[int, ...], steps: int, out: Path,
                 eval_episodes: int = EVAL_EPISODES) -> PPOConfig:
    return PPOConfig.preset("cleanrl", env_id=ENV, seeds=seeds, total_steps=steps,
                            eval_episodes=eval_episodes, out=str(out), quiet=True,
                            checkpoint_every=20, **ARMS[arm]).validate()


def sb3_kwargs(cfg: PPOConfig) -> dict[str, Any]:
    """SB3 arguments for kspin's ``cfg`` (CleanRL's settings; module docstring)."""
    return dict(
        learning_rate=lambda progress: cfg.learning_rate * progress,  # linear decay to 0
        n_steps=cfg.n_steps, batch_size=cfg.minibatch_size, n_epochs=cfg.update_epochs,
        gamma=cfg.gamma, gae_lambda=cfg.gae_lambda, clip_range=cfg.clip_coef,
        clip_range_vf=cfg.clip_coef if cfg.clip_vloss else None, ent_coef=cfg.ent_coef,
        vf_coef=cfg.vf_coef / 2,  # SB3: vf_coef * MSE; CleanRL: vf_coef * 0.5 * MSE
        max_grad_norm=cfg.max_grad_norm, normalize_advantage=cfg.norm_adv, device="cpu",
        policy_kwargs=dict(net_arch=dict(pi=list(cfg.hidden_sizes), vf=list(cfg.hidden_sizes)),
                           activation_fn=torch.nn.Tanh, log_std_init=0.0, ortho_init=True,
                           optimizer_kwargs={"eps": cfg.adam_eps}),
    )


def run_sb3(arm: str, seed: int, steps: int, out: Path, eval_episodes: int = EVAL_EPISODES
            ) -> None:
    """Train SB3's PPO (or PPOH) on one seed, evaluate it, write ``out/eval.json``."""
    from stable_baselines3 import PPO
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import VecNormalize

    from kspin.sb3 import PPOH

    torch.set_num_threads(1)
    cfg = kspin_config(arm, (seed,), steps, out, eval_episodes)
    run_steps = cfg.run_steps  # kspin's whole updates: SB3 gets the same number
    env = VecNormalize(make_vec_env(ENV, n_envs=1, seed=seed), norm_obs=True, norm_reward=True,
                       clip_obs=cfg.clip_obs, clip_reward=cfg.clip_reward, gamma=cfg.gamma)
    kwargs = sb3_kwargs(cfg)
    if cfg.lam > 0:
        model = PPOH("MlpPolicy", env, seed=seed, lam=cfg.lam, k=cfg.k, h_gamma=cfg.h_gamma,
                     h_reward_norm=cfg.h_reward_norm, d2_capacity=cfg.d2_capacity,
                     keep_fraction=cfg.keep_fraction, **kwargs)
    else:
        model = PPO("MlpPolicy", env, seed=seed, **kwargs)
    t0 = time.perf_counter()
    model.learn(total_timesteps=run_steps)
    wall = time.perf_counter() - t0
    env.training = False

    @torch.no_grad()
    def act(raw: np.ndarray) -> np.ndarray:  # [1, B, obs_dim] -> [1, B, act_dim]
        obs = env.normalize_obs(raw[0]).astype(np.float32)
        return model.policy.get_distribution(torch.as_tensor(obs)).mode().numpy()[None]

    result = evaluate(act, cfg, eval_episodes, description="SB3 deterministic (Gaussian mean)")
    result["train_wall_s"] = wall
    result["steps_per_seed"] = int(model.num_timesteps)
    out.mkdir(parents=True, exist_ok=True)
    atomic_write_json(out / "config.json", {"impl": "sb3", "arm": arm, "seed": seed,
                                            "kspin_config": cfg.to_dict(),
                                            "sb3_kwargs": {k: repr(v) for k, v in kwargs.items()}})
    atomic_write_json(out / "eval.json", result)


def run_kspin(arm: str, seeds: tuple[int, ...], steps: int, out: Path,
              eval_episodes: int = EVAL_EPISODES) -> None:
    """kspin's PPO / PPO+H on all seeds as one batched run; its wall time beside eval.json."""
    cfg = kspin_config(arm, seeds, steps, out, eval_episodes)
    t0 = time.perf_counter()
    train(cfg)
    (out / "train_wall_s.json").write_text(json.dumps(
        {"train_and_eval_wall_s": time.perf_counter() - t0}))


def report(root: Path, out: Path) -> dict[str, Any]:
    rows: dict[str, Any] = {}
    for arm in ARMS:
        kdir = root / "kspin" / arm
        peers = peer_comparison(kdir, root / "sb3" / arm, label=arm)
        k_wall = json.loads((kdir / "train_wall_s.json").read_text())["train_and_eval_wall_s"]
        kcfg = json.loads((kdir / "config.json").read_text())
        peers["kspin"].update(
            steps_per_seed=kcfg["total_steps"] // kcfg["n_steps"] * kcfg["n_steps"],
            wall_s_all_seeds_one_process=k_wall)
        rows[arm] = {"settings": {k: kcfg[k] for k in ("lam", "h_reward_norm", "h_gamma", "k")},
                     **peers}
    result = {"env_id": ENV, "machine": machine(),
              "schedule": "two processes at a time on the two cores: the two kspin arms "
                          "(5 seeds each, one process, 1 torch thread), then the ten SB3 runs "
                          "(one seed each, 1 torch thread); nothing else running",
              "arms": rows}
    atomic_write_json(out, result)
    return result


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("run")
    r.add_argument("--impl", choices=["kspin", "sb3"], required=True)
    r.add_argument("--arm", choices=sorted(ARMS), required=True)
    r.add_argument("--seed", type=int, default=None, help="sb3: the one seed of this process")
    r.add_argument("--seeds", type=int, nargs="+", default=list(SEEDS), help="kspin: all seeds")
    r.add_argument("--steps", type=int, default=STEPS)
    r.add_argument("--out", type=Path, default=Path("runs/sb3_equivalence"))
    r.add_argument("--eval-episodes", type=int, default=EVAL_EPISODES)
    q = sub.add_parser("report")
    q.add_argument("--root", type=Path, default=Path("runs/sb3_equivalence"))
    q.add_argument("--out", type=Path, default=Path("docs/results/sb3_equivalence.json"))
    a = p.parse_args(argv)
    if a.cmd == "report":
        print(json.dumps({k: {"verdict": v["verdict"],
                              "mean_diff": v["sb3_minus_kspin"]["mean_diff"],
                              "ci": v["sb3_minus_kspin"]["mean_diff_ci"]}
                          for k, v in report(a.root, a.out)["arms"].items()}, indent=1))
        return 0
    if a.impl == "sb3":
        if a.seed is None:
            p.error("--seed: got none, accepted: the seed of this SB3 process")
        d = a.out / "sb3" / a.arm / f"seed_{a.seed}"
        if (d / "eval.json").is_file():
            print(f"{d} is finished")
            return 0
        run_sb3(a.arm, a.seed, a.steps, d, a.eval_episodes)
    else:
        run_kspin(a.arm, tuple(a.seeds), a.steps, a.out / "kspin" / a.arm, a.eval_episodes)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

