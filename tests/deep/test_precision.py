"""``precision``: bf16 hidden-layer matmuls in the updates (PPO, DDPG), refused where the
hardware lacks them; the float32 parameters and the acting forwards stay float32."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

import kspin.deep.config as config_mod
from kspin.deep import DDPGConfig
from kspin.deep.config import bf16_unsupported
from kspin.deep.networks import StackedMLP, update_precision
from kspin.deep.run import Run

from .deep_helpers import tiny_config

needs_bf16 = pytest.mark.skipif(bool(bf16_unsupported("cpu")), reason="no native bf16 here")


def test_unknown_precision_is_refused() -> None:
    with pytest.raises(ValueError, match=r"precision: got 'fp16', accepted: one of "
                                         r"\['fp32', 'bf16'\]"):
        tiny_config(precision="fp16").validate()


def test_bf16_is_refused_where_the_cpu_lacks_it(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(torch.cpu, "_is_avx512_bf16_supported", lambda: False, raising=False)
    monkeypatch.setattr(torch.cpu, "_is_amx_tile_supported", lambda: False, raising=False)
    assert "neither AVX512-BF16 nor AMX" in config_mod.bf16_unsupported("cpu")
    with pytest.raises(ValueError, match=r"precision: got 'bf16', accepted: 'fp32' on this "
                                         r"machine \(this CPU has neither AVX512-BF16 nor AMX"):
        tiny_config(precision="bf16").validate()
    tiny_config(precision="fp32").validate()  # float32 needs nothing


def test_a_bf16_run_resumed_where_the_cpu_lacks_it_says_what_to_do(
        monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    import json

    from kspin.deep.run import train
    (tmp_path / "config.json").write_text(json.dumps(tiny_config(precision="bf16").to_dict()))
    monkeypatch.setattr(torch.cpu, "_is_avx512_bf16_supported", lambda: False, raising=False)
    monkeypatch.setattr(torch.cpu, "_is_amx_tile_supported", lambda: False, raising=False)
    with pytest.raises(ValueError, match=r"resume: .* trains in bfloat16 .*accepted: resuming "
                                         r"it on a machine with AVX512-BF16 or AMX"):
        train(resume=tmp_path)


def test_bf16_is_refused_for_dqn() -> None:
    from kspin.deep.algos.dqn import DQNConfig

    with pytest.raises(ValueError, match="precision: got 'bf16', accepted: 'fp32' for --algo "
                                         "dqn"):
        DQNConfig(precision="bf16", total_steps=1000).validate()


def test_update_precision_casts_the_hidden_layers_only_and_restores() -> None:
    net = StackedMLP(2, 3, (8, 8), 1, "tanh", out_gain=1.0)
    for s in range(2):
        net.init_seed(s, torch.Generator().manual_seed(s))
    x = torch.randn(2, 5, 3)
    ref = net(x)
    with update_precision("bf16", net):
        assert net.hidden_dtype == torch.bfloat16
        y = net(x)
        y.sum().backward()
    assert net.hidden_dtype is None
    assert y.dtype == torch.float32 and not torch.equal(y, ref)
    np.testing.assert_allclose(y.detach().numpy(), ref.detach().numpy(), atol=0.05)
    assert all(p.dtype == torch.float32 and p.grad.dtype == torch.float32
               for p in net.parameters())
    with pytest.raises(RuntimeError), update_precision("bf16", net):
        raise RuntimeError("an error inside the block")
    assert net.hidden_dtype is None
    with update_precision("fp32", net):
        assert torch.equal(net(x), ref)


@needs_bf16
@pytest.mark.parametrize("algo", ["ppo", "ddpg"])
def test_bf16_trains_near_fp32_and_keeps_float32_state(algo: str, tmp_path: Path) -> None:
    def make(precision: str):  # noqa: ANN202
        if algo == "ppo":
            return tiny_config(seeds=(0, 1), precision=precision)
        return DDPGConfig(env_id="Pendulum-v1", seeds=(0, 1), total_steps=300,
                          steps_per_iteration=100, learning_starts=100, batch_size=16,
                          hidden_sizes=(16, 16), k=4, eval_episodes=1, checkpoint_every=0,
                          quiet=True, precision=precision)

    runs = {}
    for prec in ("fp32", "bf16"):
        cfg = make(prec).validate()
        run = Run(cfg.resolved(str(tmp_path / prec)), tmp_path / prec)
        for _ in range(2):
            run.step()
        runs[prec] = run
    a, b = runs["fp32"].algo, runs["bf16"].algo
    mods = ("model",) if algo == "ppo" else ("actor", "critic")
    differs = False
    for name in mods:
        for (k, pa), (_, pb) in zip(getattr(a, name).state_dict().items(),
                                    getattr(b, name).state_dict().items(), strict=True):
            assert pb.dtype == torch.float32, k
            np.testing.assert_allclose(pb.numpy(), pa.numpy(), atol=0.05, err_msg=k)
            differs = differs or not torch.equal(pa, pb)
    assert differs  # bf16 did change the arithmetic
    # outside the update (acting, evaluation) every network is float32 again
    nets = [getattr(b, n) for n in mods]
    assert all(m.hidden_dtype is None for n in nets for m in n.modules()
               if isinstance(m, StackedMLP))


@needs_bf16
@pytest.mark.parametrize("algo", ["ppo", "ddpg"])
def test_bf16_runs_only_inside_the_update(algo: str, tmp_path: Path,
                                          monkeypatch: pytest.MonkeyPatch) -> None:
    """Every forward while acting (PPO's rollout, DDPG's exploration, the deterministic
    policy) is float32; the update's forwards are bfloat16."""
    seen: list[tuple[str, torch.dtype | None]] = []
    phase = ["update"]
    plain_forward = StackedMLP.forward

    def forward(self, x):  # noqa: ANN001, ANN202
        seen.append((phase[0], self.hidden_dtype))
        return plain_forward(self, x)

    monkeypatch.setattr(StackedMLP, "forward", forward)
    if algo == "ppo":
        cfg = tiny_config(seeds=(0, 1), precision="bf16").validate()
        acting = "rollout"
    else:
        cfg = DDPGConfig(env_id="Pendulum-v1", seeds=(0, 1), total_steps=200,
                         steps_per_iteration=100, learning_starts=50, batch_size=16,
                         hidden_sizes=(16, 16), k=4, eval_episodes=1, checkpoint_every=0,
                         quiet=True, precision="bf16").validate()
        acting = "_explore"
    run = Run(cfg.resolved(str(tmp_path)), tmp_path)
    plain_acting = getattr(run.algo, acting)

    def in_acting(*args, **kwargs):  # noqa: ANN002, ANN003, ANN202
        phase[0] = "acting"
        try:
            return plain_acting(*args, **kwargs)
        finally:
            phase[0] = "update"

    setattr(run.algo, acting, in_acting)
    for _ in range(2):
        run.step()
    phase[0] = "acting"
    run.algo.act(np.zeros((2, 3, run.algo.envs.obs_dim)))
    acting_dtypes = {dt for ph, dt in seen if ph == "acting"}
    update_dtypes = {dt for ph, dt in seen if ph == "update"}
    assert acting_dtypes == {None}
    assert torch.bfloat16 in update_dtypes
