import math

import pytest
import torch
from hypothesis import given
from hypothesis import strategies as st

from kspin.deep.hterm import discounted_tail_sums, h_value, hterm_objective, hterm_objective_naive


@pytest.mark.parametrize("k", [1, 2, 5, 16])
@pytest.mark.parametrize("gamma", [1.0, 0.99, 0.8])
def test_hterm_equals_naive_sum_and_gradient(k: int, gamma: float) -> None:
    g = torch.Generator().manual_seed(k)
    logp1 = torch.randn(3, 7, k, generator=g, dtype=torch.float64, requires_grad=True)
    logp2 = logp1.detach().clone().requires_grad_(True)
    rew = torch.randn(3, 7, k, generator=g, dtype=torch.float64)
    fast = hterm_objective(logp1, rew, gamma)
    slow = hterm_objective_naive(logp2, rew, gamma)
    assert fast.shape == (3,)
    torch.testing.assert_close(fast, slow, rtol=1e-12, atol=1e-12)
    fast.sum().backward()
    slow.sum().backward()
    torch.testing.assert_close(logp1.grad, logp2.grad, rtol=1e-12, atol=1e-12)
    # d/d logp_j = (1/W) sum_{k>=j} gamma^k r_k  (eq. (17) with the sums reordered)
    torch.testing.assert_close(logp1.grad, discounted_tail_sums(rew, gamma) / 7)


def test_hterm_literal_value() -> None:
    logp = torch.tensor([[1.0, 2.0, 3.0]])
    rew = torch.tensor([[1.0, 10.0, 100.0]])
    g = 0.5
    expected = 1.0 * 1 + g * 10 * (1 + 2) + g**2 * 100 * (1 + 2 + 3)
    assert math.isclose(float(hterm_objective(logp, rew, g)), expected, rel_tol=1e-6)


def test_hterm_rewards_are_constants() -> None:
    logp = torch.randn(4, 3, requires_grad=True)
    rew = torch.randn(4, 3, requires_grad=True)
    hterm_objective(logp, rew, 0.9).backward()
    assert rew.grad is None


def test_hterm_rejects_1d() -> None:
    with pytest.raises(ValueError, match="logp"):
        hterm_objective(torch.zeros(3), torch.zeros(3), 0.9)


def test_h_value() -> None:
    rew = torch.tensor([[1.0, 1.0], [3.0, 0.0]])
    assert math.isclose(float(h_value(rew, 0.5)), -((1 + 0.5) + 3) / 2)


@given(k=st.integers(1, 24), w=st.integers(1, 5), gamma=st.floats(0.05, 1.0),
       seed=st.integers(0, 2**16))
def test_hterm_property_matches_naive(k: int, w: int, gamma: float, seed: int) -> None:
    g = torch.Generator().manual_seed(seed)
    logp = torch.randn(2, w, k, generator=g, dtype=torch.float64)
    rew = torch.rand(2, w, k, generator=g, dtype=torch.float64) * 10 - 2
    torch.testing.assert_close(hterm_objective(logp, rew, gamma),
                               hterm_objective_naive(logp, rew, gamma), rtol=1e-10, atol=1e-9)
