import numpy as np
import torch

from kspin.deep.gae import compute_gae


def test_gae_hand_computed() -> None:
    # one env, 3 steps, episode ends after step 1; gamma=0.5, lambda=0.5
    r = torch.tensor([1.0, 2.0, 3.0])
    v = torch.tensor([0.5, 1.0, 2.0])
    ends = torch.tensor([0.0, 1.0, 0.0])
    last_v = torch.tensor(4.0)
    adv, ret = compute_gae(r, v, ends, last_v, gamma=0.5, gae_lambda=0.5)
    # t=2: delta = 3 + 0.5*4 - 2 = 3;               A2 = 3
    # t=1: delta = 2 + 0 - 1 = 1 (episode ended);    A1 = 1
    # t=0: delta = 1 + 0.5*1.0 - 0.5 = 1;            A0 = 1 + 0.25*1 = 1.25
    np.testing.assert_allclose(adv.numpy(), [1.25, 1.0, 3.0])
    np.testing.assert_allclose(ret.numpy(), [1.75, 2.0, 5.0])


def test_gae_lambda_one_is_discounted_return_minus_value() -> None:
    g = 0.9
    r = torch.tensor([[1.0], [0.0], [2.0]])
    v = torch.tensor([[0.3], [0.1], [0.2]])
    ends = torch.zeros(3, 1)
    last_v = torch.tensor([5.0])
    adv, _ = compute_gae(r, v, ends, last_v, gamma=g, gae_lambda=1.0)
    g0 = 1 + g * 0 + g**2 * 2 + g**3 * 5
    assert abs(float(adv[0, 0]) - (g0 - 0.3)) < 1e-5
