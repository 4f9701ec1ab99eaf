"""Can a lockstep rollout use the second core for its env steps? (threads and subprocesses)

A rollout steps all envs once, then needs every observation before the next actions can be
computed, so any helper must be handed work and waited for at every step. This script
steps ``--envs`` Hopper-v5 envs (zero actions, autoreset) ``--steps`` times in lockstep:

- ``serial``: all envs in this process, one after the other (what kspin does);
- ``thread``: the second half on a helper thread, handed over and joined at every step;
- ``subprocess``: the second half in a worker process (``multiprocessing`` pipe, as
  Stable-Baselines3's ``SubprocVecEnv``), the first half here meanwhile.

It prints the time per lockstep step of each and the speed-up over ``serial``. A speed-up
below 1 means the hand-over costs more than the parallel env work saves.

    .venv/bin/python benchmarks/check_env_lockstep.py --envs 8 --steps 3000
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import threading
import time
from multiprocessing.connection import Connection

import gymnasium as gym
import numpy as np


def make(n: int, first_seed: int) -> list[gym.Env]:
    envs = [gym.make("Hopper-v5").unwrapped for _ in range(n)]
    for i, env in enumerate(envs):
        env.reset(seed=first_seed + i)
    return envs


def step_all(envs: list[gym.Env], act: np.ndarray) -> np.ndarray:
    out = []
    for env in envs:
        obs, _, terminated, _, _ = env.step(act)
        if terminated:
            obs, _ = env.reset()
        out.append(obs)
    return np.stack(out)


def worker(conn: Connection, n: int, first_seed: int) -> None:
    envs = make(n, first_seed)
    conn.send("ready")
    while True:
        act = conn.recv()
        if act is None:
            return
        conn.send(step_all(envs, act))


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--envs", type=int, default=8, help="envs stepped in lockstep (even, >= 2)")
    p.add_argument("--steps", type=int, default=3000, help="lockstep steps (>= 1)")
    a = p.parse_args()
    if a.envs < 2 or a.envs % 2:
        raise SystemExit("--envs: accepted: an even int >= 2")
    if a.steps < 1:
        raise SystemExit("--steps: accepted: an int >= 1")
    half = a.envs // 2
    act = np.zeros(3)
    times = {}

    envs = make(a.envs, 0)
    t = time.perf_counter()
    for _ in range(a.steps):
        step_all(envs, act)
    times["serial"] = time.perf_counter() - t

    envs = make(a.envs, 0)
    go, done = threading.Event(), threading.Event()
    stop = False

    def helper() -> None:
        while True:
            go.wait()
            go.clear()
            if stop:
                return
            step_all(envs[half:], act)
            done.set()

    th = threading.Thread(target=helper, daemon=True)
    th.start()
    t = time.perf_counter()
    for _ in range(a.steps):
        go.set()
        step_all(envs[:half], act)
        done.wait()
        done.clear()
    times["thread"] = time.perf_counter() - t
    stop = True
    go.set()
    th.join()

    ctx = mp.get_context("spawn")
    here, there = ctx.Pipe()
    proc = ctx.Process(target=worker, args=(there, half, half), daemon=True)
    proc.start()
    assert here.recv() == "ready"
    envs = make(half, 0)
    t = time.perf_counter()
    for _ in range(a.steps):
        here.send(act)
        step_all(envs, act)
        here.recv()
    times["subprocess"] = time.perf_counter() - t
    here.send(None)
    proc.join()

    for name, sec in times.items():
        print(f"{name:10s}: {sec / a.steps * 1e6:7.0f} us per lockstep step of {a.envs} envs, "
              f"speed-up over serial {times['serial'] / sec:.2f}")


if __name__ == "__main__":
    main()
