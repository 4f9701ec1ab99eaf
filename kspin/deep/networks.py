"""Actor and critic MLPs stacked on a leading seed axis (PPO's actor-critic, DDPG's
deterministic actor and Q critic, SAC's squashed-Gaussian actor and twin critics).

Every parameter has shape ``[S, ...]``: seed ``i`` owns slice ``i`` and nothing else, so a
batched forward ``x [S, B, in] -> [S, B, out]`` (``torch.baddbmm``) is ``S`` independent
networks in one call, and one loss summed over seeds gives each seed the gradient of its own
loss. Initialisation draws from a ``torch.Generator`` seeded per seed, so seed ``i`` alone
and seed ``i`` in a batch start from the same weights: PPO's actor-critic with CleanRL's
orthogonal ``layer_init`` (gain sqrt(2) for hidden layers, 0.01 for the actor's output, 1
for the critic's; zero biases; log-std 0), DDPG's networks as in the DDPG paper (fan-in
uniform, the output layer within 3e-3), SAC's with PyTorch's default (as SB3's and
CleanRL's).
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from contextlib import contextmanager

import torch
from torch import nn

LOG_2PI = math.log(2.0 * math.pi)


class StackedLinear(nn.Module):
    """``S`` independent affine maps: ``y[s] = x[s] @ W[s] + b[s]``.

    Args:
        n_seeds: ``S``.
        in_features: input size.
        out_features: output size.
    """

    def __init__(self, n_seeds: int, in_features: int, out_features: int) -> None:
        super().__init__()
        self.weight = nn.Parameter(torch.empty(n_seeds, in_features, out_features))
        self.bias = nn.Parameter(torch.zeros(n_seeds, 1, out_features))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """``x [S, B, in] -> [S, B, out]``."""
        return torch.baddbmm(self.bias, x, self.weight)

    @torch.no_grad()
    def init_seed(self, s: int, gain: float, generator: torch.Generator) -> None:
        """Orthogonal init of slice ``s`` (same as ``nn.Linear`` + ``orthogonal_``)."""
        w = torch.empty(self.weight.shape[2], self.weight.shape[1])  # [out, in] like nn.Linear
        nn.init.orthogonal_(w, gain=gain, generator=generator)
        self.weight[s].copy_(w.T)
        self.bias[s].zero_()

    @torch.no_grad()
    def init_seed_uniform(self, s: int, bound: float, generator: torch.Generator) -> None:
        """Weights and biases of slice ``s`` uniform in ``[-bound, bound]`` (DDPG paper)."""
        w = torch.rand(self.weight.shape[1:], generator=generator) * (2 * bound) - bound
        b = torch.rand(self.bias.shape[1:], generator=generator) * (2 * bound) - bound
        self.weight[s].copy_(w)
        self.bias[s].copy_(b)


class StackedMLP(nn.Module):
    """``in -> hidden... -> out`` with tanh/relu between layers, stacked over seeds."""

    def __init__(
        self,
        n_seeds: int,
        in_dim: int,
        hidden: tuple[int, ...],
        out_dim: int,
        activation: str,
        out_gain: float,
    ) -> None:
        super().__init__()
        sizes = [in_dim, *hidden, out_dim]
        self.layers = nn.ModuleList(
            StackedLinear(n_seeds, a, b) for a, b in zip(sizes[:-1], sizes[1:], strict=True)
        )
        self.act = torch.tanh if activation == "tanh" else torch.relu
        self.gains = [math.sqrt(2.0)] * len(hidden) + [out_gain]
        self.hidden_dtype: torch.dtype | None = None
        """Set by :func:`update_precision`: the hidden layers' compute dtype (None: float32)."""

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """``x [S, B, in] -> [S, B, out]`` (float32 out, whatever :attr:`hidden_dtype`)."""
        dt = self.hidden_dtype
        if dt is None:
            for layer in self.layers[:-1]:
                x = self.act(layer(x))
            return self.layers[-1](x)
        for layer in self.layers[:-1]:  # weights cast per call: the gradient reaches float32
            x = self.act(torch.baddbmm(layer.bias.to(dt), x.to(dt), layer.weight.to(dt)))
        return self.layers[-1](x.float())

    def init_seed(self, s: int, generator: torch.Generator) -> None:
        for layer, gain in zip(self.layers, self.gains, strict=True):
            layer.init_seed(s, gain, generator)

    def init_seed_fan_in(self, s: int, generator: torch.Generator, final_bound: float) -> None:
        """DDPG paper (Lillicrap et al. 2016, Sec. 7): hidden layers uniform in
        ``+-1/sqrt(fan_in)``, the output layer in ``+-final_bound`` (3e-3)."""
        for layer in self.layers[:-1]:
            layer.init_seed_uniform(s, 1.0 / math.sqrt(layer.weight.shape[1]), generator)
        self.layers[-1].init_seed_uniform(s, final_bound, generator)


    def init_seed_torch_default(self, s: int, generator: torch.Generator) -> None:
        """PyTorch's own ``nn.Linear`` initialisation (SB3's and CleanRL's SAC): every
        layer's weights and biases uniform in ``+-1/sqrt(fan_in)``."""
        for layer in self.layers:
            layer.init_seed_uniform(s, 1.0 / math.sqrt(layer.weight.shape[1]), generator)


class StackedActorCritic(nn.Module):
    """Gaussian actor with state-independent log-std (CleanRL) and a separate critic.

    Args:
        n_seeds: ``S``.
        obs_dim: observation size.
        act_dim: action size.
        hidden: hidden layer sizes of both networks (Table 6: (256, 256, 256)).
        activation: ``tanh`` or ``relu``.
        init_seeds: one integer per seed for the init generator.
    """

    def __init__(
        self,
        n_seeds: int,
        obs_dim: int,
        act_dim: int,
        hidden: tuple[int, ...],
        activation: str,
        init_seeds: list[int],
    ) -> None:
        super().__init__()
        self.n_seeds = n_seeds
        self.critic = StackedMLP(n_seeds, obs_dim, hidden, 1, activation, out_gain=1.0)
        self.actor_mean = StackedMLP(n_seeds, obs_dim, hidden, act_dim, activation, out_gain=0.01)
        self.actor_logstd = nn.Parameter(torch.zeros(n_seeds, 1, act_dim))
        for s, init_seed in enumerate(init_seeds):
            g = torch.Generator().manual_seed(int(init_seed))
            self.critic.init_seed(s, g)
            self.actor_mean.init_seed(s, g)

    def value(self, obs: torch.Tensor) -> torch.Tensor:
        """``obs [S, B, obs_dim] -> V [S, B]``."""
        return self.critic(obs).squeeze(-1)

    def mean_logstd(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``obs [S, B, obs_dim] -> (mean [S, B, act_dim], logstd [S, 1, act_dim])``."""
        return self.actor_mean(obs), self.actor_logstd

    @staticmethod
    def log_prob(mean: torch.Tensor, logstd: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        """Diagonal Gaussian log-density summed over the action axis: ``[S, B]``."""
        return gaussian_log_prob(mean, logstd, action)

    @staticmethod
    def entropy(logstd: torch.Tensor) -> torch.Tensor:
        """Entropy per seed of the (state-independent) Gaussian: ``[S]``."""
        return (0.5 + 0.5 * LOG_2PI + logstd).sum(-1).squeeze(-1)


def gaussian_log_prob(mean: torch.Tensor, logstd: torch.Tensor,
                      action: torch.Tensor) -> torch.Tensor:
    """``log N(action; mean, diag(exp(logstd))^2)`` summed over the last (action) axis.

    Args:
        mean: ``[S, B, act_dim]``.
        logstd: broadcastable to ``mean`` (``[S, 1, act_dim]`` or ``[act_dim]``).
        action: ``[S, B, act_dim]``.

    Returns:
        ``[S, B]``.
    """
    z = (action - mean) * torch.exp(-logstd)
    return (-0.5 * z.pow(2) - logstd - 0.5 * LOG_2PI).sum(-1)


class StackedDeterministicActor(nn.Module):
    """DDPG's actor ``eta_theta(s) = bias + scale * tanh(MLP(s))``, in the env's action
    space (``scale = (high - low) / 2``, ``bias = (high + low) / 2``; CleanRL), stacked over
    seeds, initialised as in the DDPG paper (:meth:`StackedMLP.init_seed_fan_in`).

    Args:
        n_seeds: ``S``.
        obs_dim: observation size.
        act_dim: action size.
        hidden: hidden layer sizes (Table 7: (256, 256, 256)).
        activation: ``relu`` (DDPG) or ``tanh``.
        low: finite action lower bounds ``[act_dim]``.
        high: finite action upper bounds ``[act_dim]``.
        init_seeds: one integer per seed for the init generator.
    """

    def __init__(self, n_seeds: int, obs_dim: int, act_dim: int, hidden: tuple[int, ...],
                 activation: str, low: torch.Tensor, high: torch.Tensor,
                 init_seeds: list[int]) -> None:
        super().__init__()
        self.net = StackedMLP(n_seeds, obs_dim, hidden, act_dim, activation, out_gain=1.0)
        self.register_buffer("action_scale", ((high - low) / 2).to(torch.float32))
        self.register_buffer("action_bias", ((high + low) / 2).to(torch.float32))
        for s, init_seed in enumerate(init_seeds):
            self.net.init_seed_fan_in(s, torch.Generator().manual_seed(int(init_seed)), 3e-3)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        """``obs [S, B, obs_dim] -> eta(obs) [S, B, act_dim]``."""
        return self.action_bias + self.action_scale * torch.tanh(self.net(obs))


class StackedQCritic(nn.Module):
    """DDPG's critic ``Q_phi(s, a)``: an MLP on ``[s, a]`` (CleanRL, SB3; the DDPG paper
    feeds ``a`` into the second layer), stacked over seeds, DDPG-paper initialisation.

    Args:
        n_seeds: ``S``.
        obs_dim: observation size.
        act_dim: action size.
        hidden: hidden layer sizes.
        activation: ``relu`` or ``tanh``.
        init_seeds: one integer per seed for the init generator.
    """

    def __init__(self, n_seeds: int, obs_dim: int, act_dim: int, hidden: tuple[int, ...],
                 activation: str, init_seeds: list[int]) -> None:
        super().__init__()
        self.net = StackedMLP(n_seeds, obs_dim + act_dim, hidden, 1, activation, out_gain=1.0)
        for s, init_seed in enumerate(init_seeds):
            self.net.init_seed_fan_in(s, torch.Generator().manual_seed(int(init_seed)), 3e-3)

    def forward(self, obs: torch.Tensor, act: torch.Tensor) -> torch.Tensor:
        """``obs [S, B, obs_dim], act [S, B, act_dim] -> Q [S, B]``."""
        return self.net(torch.cat([obs, act], dim=-1)).squeeze(-1)


LOG_STD_SQUASHES = ("clip", "tanh")
"""How SAC's actor bounds its log std: ``clip`` to ``[min, max]`` (SB3) or ``tanh`` mapped onto
it (CleanRL)."""


class StackedSquashedGaussianActor(nn.Module):
    """SAC's actor (Haarnoja et al. 2018, App. C): ``a = bias + scale * tanh(u)``,
    ``u ~ N(mu(s), diag(std(s))^2)``, in the env's action space (``scale = (high - low) /
    2``, ``bias = (high + low) / 2``), stacked over seeds. ``mu`` and ``log std`` are two
    heads on one MLP (SB3, CleanRL: here one output layer of ``2 * act_dim``), PyTorch's
    default initialisation.

    The density of an action is that of its squashed value ``tanh(u)`` in ``[-1, 1]`` (eq. (26)
    of Haarnoja et al.; SB3's convention): ``log pi(a|s) = log N(u; mu, std^2) - sum_i log(1 -
    tanh(u_i)^2 + 1e-6)``, SB3's ``1e-6`` keeping it finite at the bounds. The affine map to the
    env's bounds is left out of the density: with it (CleanRL's ``- sum_i log scale_i``) the
    entropy that automatic tuning aims at, ``-act_dim``, and the entropy bonus of the critics'
    target would depend on the units of the bounds (on Humanoid's ``[-0.4, 0.4]`` the target
    would sit about 15.6 nats higher). On bounds ``[-1, 1]`` the two are the same numbers.

    Args:
        n_seeds: ``S``.
        obs_dim: observation size.
        act_dim: action size.
        hidden: hidden layer sizes (SB3, CleanRL: (256, 256)).
        activation: ``relu`` or ``tanh``.
        low: finite action lower bounds ``[act_dim]``.
        high: finite action upper bounds ``[act_dim]``.
        log_std_bounds: ``(min, max)`` of the log std (SB3: (-20, 2); CleanRL: (-5, 2)).
        log_std_squash: ``clip`` (SB3) or ``tanh`` (CleanRL), :data:`LOG_STD_SQUASHES`.
        init_seeds: one integer per seed for the init generator.
    """

    EPS = 1e-6

    def __init__(self, n_seeds: int, obs_dim: int, act_dim: int, hidden: tuple[int, ...],
                 activation: str, low: torch.Tensor, high: torch.Tensor,
                 log_std_bounds: tuple[float, float], log_std_squash: str,
                 init_seeds: list[int]) -> None:
        super().__init__()
        self.act_dim = act_dim
        self.net = StackedMLP(n_seeds, obs_dim, hidden, 2 * act_dim, activation, out_gain=1.0)
        self.register_buffer("action_scale", ((high - low) / 2).to(torch.float32))
        self.register_buffer("action_bias", ((high + low) / 2).to(torch.float32))
        self.log_std_min, self.log_std_max = (float(b) for b in log_std_bounds)
        self.log_std_squash = log_std_squash
        for s, init_seed in enumerate(init_seeds):
            self.net.init_seed_torch_default(s, torch.Generator().manual_seed(int(init_seed)))

    def mean_logstd(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``obs [S, B, obs_dim] -> (mu, log std)``, each ``[S, B, act_dim]``, the log std
        within its bounds."""
        out = self.net(obs)
        mu, log_std = out[..., :self.act_dim], out[..., self.act_dim:]
        lo, hi = self.log_std_min, self.log_std_max
        if self.log_std_squash == "tanh":
            log_std = lo + 0.5 * (hi - lo) * (torch.tanh(log_std) + 1.0)
        else:
            log_std = log_std.clamp(lo, hi)
        return mu, log_std

    def _squash_log_det(self, y: torch.Tensor) -> torch.Tensor:
        """``sum_i log(1 - y_i^2 + eps)`` for ``y = tanh(u)``: ``[S, B]`` (the density's
        space: the class docstring)."""
        return torch.log(1.0 - y.pow(2) + self.EPS).sum(-1)

    def sample(self, mu: torch.Tensor, log_std: torch.Tensor,
               noise: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """A reparameterised sample ``u = mu + std * noise`` (``noise [S, B, act_dim]``
        standard normal): ``(a [S, B, act_dim], log pi(a|s) [S, B])``."""
        u = mu + torch.exp(log_std) * noise
        y = torch.tanh(u)
        logp = (-0.5 * noise.pow(2) - log_std - 0.5 * LOG_2PI).sum(-1)  # log N(u; mu, std^2)
        return self.action_bias + self.action_scale * y, logp - self._squash_log_det(y)

    def log_prob(self, mu: torch.Tensor, log_std: torch.Tensor,
                 action: torch.Tensor) -> torch.Tensor:
        """``log pi(action | s)`` of given actions ``[S, B, act_dim]`` in the env's space
        (the H-term's stored actions), the density of their squashed value in ``[-1, 1]``:
        ``[S, B]``. Actions on the bounds are moved inside by ``1e-6`` of the half-range
        before ``atanh``."""
        y = ((action - self.action_bias) / self.action_scale).clamp(-1 + self.EPS, 1 - self.EPS)
        u = torch.atanh(y)
        return gaussian_log_prob(mu, log_std, u) - self._squash_log_det(y)

    def deterministic(self, obs: torch.Tensor) -> torch.Tensor:
        """The deterministic action ``bias + scale * tanh(mu(s))`` (SB3's
        ``deterministic=True``): ``[S, B, act_dim]``."""
        mu, _ = self.mean_logstd(obs)
        return self.action_bias + self.action_scale * torch.tanh(mu)


class StackedTwinQ(nn.Module):
    """SAC's (and TD3's) two critics ``Q_1, Q_2`` on ``[s, a]``, stacked as ``2 S`` networks
    (``Q_1`` of every seed, then ``Q_2``) so that both run in one batched matmul per layer;
    PyTorch's default initialisation (SB3, CleanRL).

    Args:
        n_seeds: ``S``.
        obs_dim: observation size.
        act_dim: action size.
        hidden: hidden layer sizes.
        activation: ``relu`` or ``tanh``.
        init_seeds: ``2 S`` integers for the init generators (``Q_1``'s, then ``Q_2``'s).
    """

    def __init__(self, n_seeds: int, obs_dim: int, act_dim: int, hidden: tuple[int, ...],
                 activation: str, init_seeds: list[int]) -> None:
        super().__init__()
        assert len(init_seeds) == 2 * n_seeds
        self.n_seeds = n_seeds
        self.net = StackedMLP(2 * n_seeds, obs_dim + act_dim, hidden, 1, activation,
                              out_gain=1.0)
        for s, init_seed in enumerate(init_seeds):
            self.net.init_seed_torch_default(s, torch.Generator().manual_seed(int(init_seed)))

    def forward(self, obs: torch.Tensor, act: torch.Tensor) -> torch.Tensor:
        """``obs [S, B, obs_dim], act [S, B, act_dim] -> Q [2, S, B]``."""
        x = torch.cat([obs, act], dim=-1)
        return self.net(torch.cat([x, x], dim=0)).view(2, self.n_seeds, -1)


PRECISION_DTYPES: dict[str, torch.dtype | None] = {"fp32": None, "bf16": torch.bfloat16}
"""``precision`` -> the hidden layers' compute dtype."""


@contextmanager
def update_precision(precision: str, *modules: nn.Module) -> Iterator[None]:
    """Within the block, every :class:`StackedMLP` in ``modules`` computes its hidden layers in
    ``precision`` (``"bf16"``: inputs, weights and biases cast to bfloat16 per call, matmul
    and activation in bfloat16); the output layer, everything after it and the parameters'
    gradients and optimiser stay float32. ``"fp32"`` changes nothing."""
    dt = PRECISION_DTYPES[precision]
    if dt is None:
        yield
        return
    mlps = [m for mod in modules for m in mod.modules() if isinstance(m, StackedMLP)]
    for m in mlps:
        m.hidden_dtype = dt
    try:
        yield
    finally:
        for m in mlps:
            m.hidden_dtype = None


@torch.no_grad()
def soft_update(target: nn.Module, source: nn.Module, tau: float) -> None:
    """Polyak averaging of every parameter: ``target <- (1 - tau) target + tau source``
    (DDPG's target networks; computed as ``target + tau (source - target)``)."""
    torch._foreach_lerp_(list(target.parameters()), list(source.parameters()), tau)


def clip_grad_norm_per_seed(params: list[nn.Parameter], max_norm: float) -> torch.Tensor:
    """``torch.nn.utils.clip_grad_norm_`` applied to each seed's slice separately.

    Every parameter has the seed on axis 0. The norm of seed ``s`` is taken over its slices
    of all parameters; its gradients are scaled by ``min(1, max_norm / (norm + 1e-6))``.

    Returns:
        ``[S]`` pre-clipping gradient norms.
    """
    grads = [p.grad for p in params if p.grad is not None]
    assert grads, "no gradients"
    sq = torch.linalg.vector_norm(grads[0].reshape(len(grads[0]), -1), dim=1).square()
    for g in grads[1:]:
        sq = sq + torch.linalg.vector_norm(g.reshape(len(g), -1), dim=1).square()
    norm = sq.sqrt()
    coef = (max_norm / (norm + 1e-6)).clamp(max=1.0)
    shaped = {d: coef.view(-1, *([1] * (d - 1))) for d in {g.dim() for g in grads}}
    torch._foreach_mul_(grads, [shaped[g.dim()] for g in grads])  # one call for all
    return norm
