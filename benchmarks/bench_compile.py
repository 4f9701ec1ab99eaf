"""Does ``torch.compile`` (Inductor, CPU) speed up kspin's updates? Eager against compiled.

Two workloads, each timed eager and compiled in one process, interleaved, on the same data:

- ``ppo``: one epoch of the paper preset's PPO minibatch loop (``S`` seeds, 3 x 256 tanh,
  2048 samples per seed, minibatches of 32, clipped value loss, per-seed gradient clipping,
  fused Adam), with ``ppo_update``'s own loss (:func:`kspin.deep.ppo_update.ppo_loss`) and
  epoch layout (one gather per epoch, then slices). Compiled: the minibatch loss (forward
  and, through AOTAutograd, backward) and the per-seed gradient clipping.
- ``ddpg``: ``--ddpg-steps`` DDPG gradient steps of Table 7 (3 x 256 ReLU actor and critic,
  batch 64, targets, Polyak averaging, fused Adam) on HalfCheetah's sizes. Compiled: the
  critic's TD loss (target included) and the actor's loss.

The optimiser steps stay eager in both (they are already one fused kernel per optimiser).
Compilation time is reported apart; the timed repetitions start after a warm-up pass of each.
Run it with the project's background runs paused::

    .venv/bin/python benchmarks/bench_compile.py \
        --seeds 20 8 --out docs/results/compile.json
"""

from __future__ import annotations

import argparse
import platform
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import torch

from kspin.deep.checkpoint import atomic_write_json
from kspin.deep.networks import (
    StackedActorCritic,
    StackedDeterministicActor,
    StackedQCritic,
    clip_grad_norm_per_seed,
    soft_update,
)
from kspin.deep.ppo_update import RolloutBatch, permute_batch, ppo_loss

OBS_PPO, ACT_PPO = 11, 3  # Hopper-v5
OBS_DDPG, ACT_DDPG = 17, 6  # HalfCheetah-v5


def _ppo_workload(n_seeds: int) -> Callable[[bool], Callable[[], None]]:
    n, mb = 2048, 32
    g = torch.Generator().manual_seed(0)
    batch = RolloutBatch(torch.randn(n_seeds, n, OBS_PPO, generator=g),
                         torch.randn(n_seeds, n, ACT_PPO, generator=g),
                         -3 * torch.rand(n_seeds, n, generator=g),
                         *(torch.randn(n_seeds, n, generator=g) for _ in range(3)))
    rng = np.random.default_rng(0)
    perm = torch.as_tensor(np.stack([rng.permutation(n) for _ in range(n_seeds)]))

    def loss(model: StackedActorCritic, mb_batch: RolloutBatch) -> torch.Tensor:
        # the paper preset's loss: clip 0.2, clipped value loss, no entropy bonus, vf 0.5
        return ppo_loss(model, mb_batch, 0.2, True, 0.0, 0.5, True)[0].sum()

    def make(compiled: bool) -> Callable[[], None]:
        model = StackedActorCritic(n_seeds, OBS_PPO, ACT_PPO, (256, 256, 256), "tanh",
                                   list(range(n_seeds)))
        opt = torch.optim.Adam(model.parameters(), lr=3e-4, eps=1e-5, fused=True)
        params = list(model.parameters())
        loss_fn = torch.compile(loss, dynamic=False) if compiled else loss
        clip = torch.compile(clip_grad_norm_per_seed, dynamic=False) if compiled \
            else clip_grad_norm_per_seed

        def epoch() -> None:  # ppo_update's epoch: one gather, then consecutive slices
            ep = permute_batch(batch, perm)
            for start in range(0, n, mb):
                mb_batch = ep.minibatch(slice(start, start + mb))
                opt.zero_grad(set_to_none=True)
                loss_fn(model, mb_batch).backward()
                clip(params, 0.5)
                opt.step()
        return epoch
    return make


def _ddpg_workload(n_seeds: int, steps: int) -> Callable[[bool], Callable[[], None]]:
    batch, gamma, tau = 64, 0.995, 1e-3
    g = torch.Generator().manual_seed(0)
    data = [(torch.randn(n_seeds, batch, OBS_DDPG, generator=g),
             torch.rand(n_seeds, batch, ACT_DDPG, generator=g) * 2 - 1,
             torch.randn(n_seeds, batch, generator=g),
             torch.randn(n_seeds, batch, OBS_DDPG, generator=g),
             (torch.rand(n_seeds, batch, generator=g) < 0.01).float()) for _ in range(8)]
    low, high = -torch.ones(ACT_DDPG), torch.ones(ACT_DDPG)

    def make(compiled: bool) -> Callable[[], None]:
        seeds = list(range(n_seeds))
        actor = StackedDeterministicActor(n_seeds, OBS_DDPG, ACT_DDPG, (256,) * 3, "relu",
                                          low, high, seeds)
        critic = StackedQCritic(n_seeds, OBS_DDPG, ACT_DDPG, (256,) * 3, "relu", seeds)
        actor_t = StackedDeterministicActor(n_seeds, OBS_DDPG, ACT_DDPG, (256,) * 3, "relu",
                                            low, high, seeds)
        critic_t = StackedQCritic(n_seeds, OBS_DDPG, ACT_DDPG, (256,) * 3, "relu", seeds)
        actor_t.load_state_dict(actor.state_dict())
        critic_t.load_state_dict(critic.state_dict())
        a_opt = torch.optim.Adam(actor.parameters(), lr=5e-4, fused=True)
        c_opt = torch.optim.Adam(critic.parameters(), lr=5e-4, fused=True)
        c_params = list(critic.parameters())

        def critic_loss(obs, act, rew, nobs, term):  # type: ignore[no-untyped-def]
            with torch.no_grad():
                y = rew + gamma * (1.0 - term) * critic_t(nobs, actor_t(nobs))
            return (critic(obs, act) - y).pow(2).mean(1).sum()

        def actor_loss(obs):  # type: ignore[no-untyped-def]
            return -critic(obs, actor(obs)).mean(1).sum()

        c_fn = torch.compile(critic_loss, dynamic=False) if compiled else critic_loss
        a_fn = torch.compile(actor_loss, dynamic=False) if compiled else actor_loss

        def run() -> None:
            for i in range(steps):
                obs, act, rew, nobs, term = data[i % len(data)]
                c_opt.zero_grad(set_to_none=True)
                c_fn(obs, act, rew, nobs, term).backward()
                c_opt.step()
                for p in c_params:
                    p.requires_grad_(False)
                a_opt.zero_grad(set_to_none=True)
                a_fn(obs).backward()
                for p in c_params:
                    p.requires_grad_(True)
                a_opt.step()
                soft_update(actor_t, actor, tau)
                soft_update(critic_t, critic, tau)
        return run
    return make


def _measure(make: Callable[[bool], Callable[[], None]], repeats: int) -> dict[str, object]:
    fns, compile_s = {}, {}
    for compiled in (False, True):
        fn = make(compiled)
        t = time.perf_counter()
        fn()  # warm-up (compiles in the compiled case)
        compile_s[compiled] = time.perf_counter() - t
        fns[compiled] = fn
    times: dict[bool, list[float]] = {False: [], True: []}
    for _ in range(repeats):
        for compiled in (False, True):
            t = time.perf_counter()
            fns[compiled]()
            times[compiled].append(time.perf_counter() - t)
    ratios = [e / c for e, c in zip(times[False], times[True], strict=True)]
    return {"eager_s": times[False], "compiled_s": times[True],
            "eager_over_compiled": ratios, "first_pass_s": {"eager": compile_s[False],
                                                            "compiled": compile_s[True]}}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=[20, 8])
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--ddpg-steps", type=int, default=200)
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    out: dict[str, object] = {
        "time_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "torch": torch.__version__, "machine": platform.processor() or platform.machine(),
        "threads": args.threads, "results": {}}
    for s in args.seeds:
        for name, make in (("ppo", _ppo_workload(s)), ("ddpg", _ddpg_workload(s, args.ddpg_steps))):
            r = _measure(make, args.repeats)
            out["results"][f"{name}_{s}seeds"] = r  # type: ignore[index]
            print(f"{name:4s} {s:2d} seeds: eager/compiled "
                  + ", ".join(f"{x:.2f}" for x in r["eager_over_compiled"])  # type: ignore[union-attr]
                  + f"  (first compiled pass {r['first_pass_s']['compiled']:.1f} s)",  # type: ignore[index]
                  flush=True)
    if args.out is not None:
        atomic_write_json(args.out, out)


if __name__ == "__main__":
    main()
