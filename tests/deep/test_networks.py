import torch

from kspin.deep.networks import StackedActorCritic, clip_grad_norm_per_seed


def test_per_seed_init_independent_of_batch() -> None:
    alone = StackedActorCritic(1, 5, 2, (8, 8), "tanh", [11])
    batch = StackedActorCritic(3, 5, 2, (8, 8), "tanh", [7, 11, 13])
    for (name, p1), (_, p3) in zip(alone.named_parameters(), batch.named_parameters(),
                                   strict=True):
        torch.testing.assert_close(p1[0], p3[1], rtol=0, atol=0, msg=name)
    assert not torch.equal(batch.critic.layers[0].weight[0], batch.critic.layers[0].weight[1])


def test_stacked_forward_equals_per_seed_linear() -> None:
    m = StackedActorCritic(2, 5, 2, (8,), "tanh", [1, 2])
    x = torch.randn(2, 4, 5)
    out = m.actor_mean(x)
    for s in range(2):
        w0, b0 = m.actor_mean.layers[0].weight[s], m.actor_mean.layers[0].bias[s]
        w1, b1 = m.actor_mean.layers[1].weight[s], m.actor_mean.layers[1].bias[s]
        ref = torch.tanh(x[s] @ w0 + b0) @ w1 + b1
        torch.testing.assert_close(out[s], ref)


def test_log_prob_matches_torch_normal() -> None:
    mean = torch.randn(2, 3, 4)
    logstd = torch.randn(2, 1, 4)
    a = torch.randn(2, 3, 4)
    ref = torch.distributions.Normal(mean, logstd.exp()).log_prob(a).sum(-1)
    torch.testing.assert_close(StackedActorCritic.log_prob(mean, logstd, a), ref)
    ent = torch.distributions.Normal(mean, logstd.exp()).entropy().sum(-1)[:, 0]
    torch.testing.assert_close(StackedActorCritic.entropy(logstd), ent)


def test_clip_grad_norm_per_seed_matches_torch_on_each_slice() -> None:
    g = torch.Generator().manual_seed(0)
    p1 = torch.nn.Parameter(torch.zeros(3, 4, 5))
    p2 = torch.nn.Parameter(torch.zeros(3, 1, 5))
    p1.grad = torch.randn(3, 4, 5, generator=g) * torch.tensor([0.01, 1.0, 10.0])[:, None, None]
    p2.grad = torch.randn(3, 1, 5, generator=g)
    refs = []
    for s in range(3):
        q1 = torch.nn.Parameter(torch.zeros(4, 5))
        q2 = torch.nn.Parameter(torch.zeros(1, 5))
        q1.grad, q2.grad = p1.grad[s].clone(), p2.grad[s].clone()
        n = torch.nn.utils.clip_grad_norm_([q1, q2], 0.5)
        refs.append((n, q1.grad, q2.grad))
    norms = clip_grad_norm_per_seed([p1, p2], 0.5)
    for s, (n, g1, g2) in enumerate(refs):
        torch.testing.assert_close(norms[s], n)
        torch.testing.assert_close(p1.grad[s], g1)
        torch.testing.assert_close(p2.grad[s], g2)


def test_clip_grad_norm_per_seed_takes_any_rank_and_skips_missing_gradients() -> None:
    g = torch.Generator().manual_seed(1)
    shapes = [(3,), (3, 4), (3, 2, 5)]  # a per-seed scalar, a vector, a matrix per seed
    ps = [torch.nn.Parameter(torch.zeros(s)) for s in shapes]
    scale = torch.tensor([0.01, 1.0, 10.0])  # seed 0 below the bound, seeds 1-2 above
    for p in ps:
        p.grad = torch.randn(p.shape, generator=g) * scale.view(-1, *([1] * (p.dim() - 1)))
    no_grad = torch.nn.Parameter(torch.zeros(3, 7))  # .grad is None: skipped, stays None
    grads = [p.grad.clone() for p in ps]
    norms = clip_grad_norm_per_seed([ps[0], no_grad, ps[1], ps[2]], 0.5)
    assert no_grad.grad is None
    for s in range(3):
        qs = [torch.nn.Parameter(torch.zeros(gr[s].shape)) for gr in grads]
        for q, gr in zip(qs, grads, strict=True):
            q.grad = gr[s].clone()
        n = torch.nn.utils.clip_grad_norm_(qs, 0.5)
        torch.testing.assert_close(norms[s], n)
        for p, q in zip(ps, qs, strict=True):
            torch.testing.assert_close(p.grad[s], q.grad)
    assert torch.equal(ps[1].grad[0], grads[1][0])  # below the bound: not scaled at all
