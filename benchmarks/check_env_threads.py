"""Does stepping MuJoCo envs on two Python threads use two cores? (GIL check.)

Steps two Hopper-v5 envs ``--steps`` times each, first one after the other, then on two
threads at once, for raw ``mujoco.mj_step`` (frame skip 4) and for Gymnasium's
``env.step``, and prints the speed-up of the threaded run. A speed-up near 2 means the
work runs outside the GIL; near 1 means the threads take turns.

    .venv/bin/python benchmarks/check_env_threads.py --steps 20000
"""

from __future__ import annotations

import argparse
import threading
import time

import gymnasium as gym
import mujoco
import numpy as np


def work(n: int, raw: bool) -> None:
    env = gym.make("Hopper-v5").unwrapped
    env.reset(seed=0)
    for _ in range(n):
        if raw:
            mujoco.mj_step(env.model, env.data, nstep=4)
        else:
            _, _, terminated, _, _ = env.step(np.zeros(3))
            if terminated:
                env.reset()


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--steps", type=int, default=20_000, help="steps per env (>= 1)")
    a = p.parse_args()
    if a.steps < 1:
        raise SystemExit("--steps: accepted: an int >= 1")
    for raw in (True, False):
        t = time.perf_counter()
        work(a.steps, raw)
        work(a.steps, raw)
        seq = time.perf_counter() - t
        threads = [threading.Thread(target=work, args=(a.steps, raw)) for _ in range(2)]
        t = time.perf_counter()
        for th in threads:
            th.start()
        for th in threads:
            th.join()
        par = time.perf_counter() - t
        name = "mujoco.mj_step" if raw else "env.step"
        print(f"{name}: one after the other {seq:.2f} s, two threads {par:.2f} s, "
              f"speed-up {seq / par:.2f}")


if __name__ == "__main__":
    main()
