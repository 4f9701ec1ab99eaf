"""Would a hand-written backward of the stacked MLP make PPO's update faster than autograd?

One forward and backward of the paper preset's actor (``S`` seeds, 11 -> 3 x 256 tanh -> 3,
a minibatch of 32), one thread, three ways, interleaved in one process:

- ``autograd``: :class:`kspin.deep.networks.StackedMLP` and ``loss.backward()``, as the
  update runs it (gradients set to None before each step, so each step allocates them);
- ``function``: the same arithmetic as one ``torch.autograd.Function`` whose backward is
  written out (``bmm`` for the weights and inputs, ``tanh_backward``, ``sum`` for the biases):
  one graph node instead of seven;
- ``no_autograd``: the same chain without autograd at all, into preallocated gradient
  buffers (``out=``), the cheapest Python can do with these kernels.

It prints the milliseconds per forward and backward, and whether each variant's gradients
equal autograd's bit for bit. Run it with the project's background runs paused::

    .venv/bin/python benchmarks/bench_mlp_backward.py \\
        --repeats 4 > docs/results/mlp_backward.txt
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable

import torch

from kspin.deep.networks import StackedMLP


class _TanhMLP(torch.autograd.Function):
    """``y = b_n + tanh(... tanh(b_1 + x W_1) ...) W_n`` with its backward written out."""

    @staticmethod
    def forward(ctx, x: torch.Tensor, *wb: torch.Tensor) -> torch.Tensor:  # type: ignore[override]
        n = len(wb) // 2
        ws, bs = wb[:n], wb[n:]
        hs = [x]
        for i in range(n - 1):
            hs.append(torch.tanh(torch.baddbmm(bs[i], hs[-1], ws[i])))
        ctx.save_for_backward(*hs, *ws)
        ctx.n = n
        return torch.baddbmm(bs[-1], hs[-1], ws[-1])

    @staticmethod
    def backward(ctx, dy: torch.Tensor) -> tuple[torch.Tensor | None, ...]:  # type: ignore[override]
        n = ctx.n
        hs, ws = ctx.saved_tensors[:n], ctx.saved_tensors[n:]
        dws: list[torch.Tensor | None] = [None] * n
        dbs: list[torch.Tensor | None] = [None] * n
        d = dy
        for i in range(n - 1, -1, -1):
            dws[i] = torch.bmm(hs[i].transpose(1, 2), d)
            dbs[i] = d.sum(1, keepdim=True)
            if i > 0:
                d = torch.ops.aten.tanh_backward(torch.bmm(d, ws[i].transpose(1, 2)), hs[i])
        return (None, *dws, *dbs)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=10, help="seeds in the stack (>= 1)")
    ap.add_argument("--steps", type=int, default=640, help="steps per timing (>= 1)")
    ap.add_argument("--repeats", type=int, default=3, help="interleaved repetitions (>= 1)")
    args = ap.parse_args()
    for name in ("seeds", "steps", "repeats"):
        if getattr(args, name) < 1:
            ap.error(f"--{name} must be >= 1, got {getattr(args, name)}")
    torch.set_num_threads(1)
    n_seeds, batch = args.seeds, 32
    net = StackedMLP(n_seeds, 11, (256, 256, 256), 3, "tanh", out_gain=0.01)
    g = torch.Generator().manual_seed(0)
    for s in range(n_seeds):
        net.init_seed(s, g)
    x = torch.randn(n_seeds, batch, 11, generator=g)
    dy = torch.randn(n_seeds, batch, 3, generator=g)
    ws = [layer.weight for layer in net.layers]
    bs = [layer.bias for layer in net.layers]
    params = list(net.parameters())
    buf_w = [torch.empty_like(w) for w in ws]
    buf_b = [torch.empty_like(b) for b in bs]

    def autograd_step() -> list[torch.Tensor]:
        for p in params:
            p.grad = None
        (net(x) * dy).sum().backward()
        return [p.grad for p in params]  # type: ignore[misc]

    def function_step() -> list[torch.Tensor]:
        for p in params:
            p.grad = None
        (_TanhMLP.apply(x, *ws, *bs) * dy).sum().backward()
        return [p.grad for p in params]  # type: ignore[misc]

    @torch.no_grad()
    def no_autograd_step() -> list[torch.Tensor]:
        hs = [x]
        for i in range(len(ws) - 1):
            hs.append(torch.tanh(torch.baddbmm(bs[i], hs[-1], ws[i])))
        d = dy
        for i in range(len(ws) - 1, -1, -1):
            torch.bmm(hs[i].transpose(1, 2), d, out=buf_w[i])
            torch.sum(d, 1, keepdim=True, out=buf_b[i])
            if i > 0:
                d = torch.ops.aten.tanh_backward(torch.bmm(d, ws[i].transpose(1, 2)), hs[i])
        return [t for pair in zip(buf_w, buf_b, strict=True) for t in pair]

    variants: dict[str, Callable[[], list[torch.Tensor]]] = {
        "autograd": autograd_step, "function": function_step, "no_autograd": no_autograd_step}
    ref = [t.clone() for t in autograd_step()]  # parameters() order: w1, b1, w2, b2, ...
    for name, fn in variants.items():
        same = all(torch.equal(a, b) for a, b in zip(ref, fn(), strict=True))
        print(f"{name}: gradients equal to autograd's bit for bit: {same}")
    print(f"{n_seeds} seeds, minibatch {batch}, one thread; ms per forward and backward:")
    for rep in range(args.repeats):
        row = []
        for name, fn in variants.items():
            t = time.perf_counter()
            for _ in range(args.steps):
                fn()
            row.append(f"{name} {(time.perf_counter() - t) / args.steps * 1e3:.3f}")
        print(f"repetition {rep}: " + ", ".join(row), flush=True)


if __name__ == "__main__":
    main()
