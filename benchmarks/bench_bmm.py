"""The batched-matmul rates one PPO update's layers see: ``[S, B, H] x [S, H, H]`` forward
(``x @ W``), input gradient (``dY @ W^T``) and weight gradient (``X^T @ dY``), in float32
and bfloat16, on ``--threads`` threads (medians of ``--repeats`` timings of ``--calls``
calls each). Run it with the project's background runs paused:

    .venv/bin/python benchmarks/bench_bmm.py --threads 1 2
"""

from __future__ import annotations

import argparse
import statistics
import time

import torch


def rate(f, flops: float, calls: int, repeats: int) -> float:  # noqa: ANN001
    for _ in range(10):
        f()
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(calls):
            f()
        times.append((time.perf_counter() - t0) / calls)
    return flops / statistics.median(times) / 1e9


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--seeds", type=int, default=20, help="S")
    p.add_argument("--batch", type=int, default=32, help="B (PPO paper preset: 32)")
    p.add_argument("--hidden", type=int, default=256, help="H")
    p.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    p.add_argument("--calls", type=int, default=100)
    p.add_argument("--repeats", type=int, default=5)
    a = p.parse_args()
    for name, val in (("--seeds", a.seeds), ("--batch", a.batch), ("--hidden", a.hidden),
                      ("--calls", a.calls), ("--repeats", a.repeats), *(("--threads", t)
                                                                        for t in a.threads)):
        if val < 1:
            raise SystemExit(f"{name}: got {val}, accepted: an int >= 1")
    s, b, h = a.seeds, a.batch, a.hidden
    flops = 2.0 * s * b * h * h
    g = torch.Generator().manual_seed(0)
    print(f"# [{s}, {b}, {h}] x [{s}, {h}, {h}], GFLOP/s, median of {a.repeats} x {a.calls} calls")
    for threads in a.threads:
        torch.set_num_threads(threads)
        for dt in (torch.float32, torch.bfloat16):
            x = torch.randn(s, b, h, generator=g).to(dt)
            w = torch.randn(s, h, h, generator=g).to(dt)
            dy = torch.randn(s, b, h, generator=g).to(dt)
            bias = torch.randn(s, 1, h, generator=g).to(dt)
            fwd = rate(lambda: torch.baddbmm(bias, x, w), flops, a.calls, a.repeats)  # noqa: B023
            dx = rate(lambda: torch.bmm(dy, w.transpose(1, 2)), flops, a.calls, a.repeats)  # noqa: B023
            dw = rate(lambda: torch.bmm(x.transpose(1, 2), dy), flops, a.calls, a.repeats)  # noqa: B023
            print(f"threads {threads} {str(dt).removeprefix('torch.'):9s} x@W {fwd:6.1f}  "
                  f"dY@W^T {dx:6.1f}  X^T@dY {dw:6.1f}", flush=True)


if __name__ == "__main__":
    main()
