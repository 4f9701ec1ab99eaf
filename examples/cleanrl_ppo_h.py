"""PPO+H in one file, in the shape of CleanRL's ``ppo_continuous_action.py``.

    python examples/cleanrl_ppo_h.py --env-id Hopper-v5 --lam 0.001953125 \
        --h-reward-norm minmax --h-gamma 0.8          # the authors' variant at lam 2^-9
    python examples/cleanrl_ppo_h.py --lam 0         # plain PPO
    tensorboard --logdir runs

A single seed, read top to bottom: the hyperparameters (a typed dataclass, each field
documented; ``--help`` lists them), the envs, the agent, then one loop of rollout, GAE and
minibatch updates, TensorBoard scalars under ``charts/`` and ``losses/``. The H-term (eq.
(17) of the paper, Alg. 1 line 15) is the lines marked ``# H-term``: the rollout's finished
episodes go into kspin's buffer D2 (``RolloutEpisodes`` cuts them at the ``dones`` flags,
``D2Buffer`` keeps each episode's best windows of K steps), each minibatch draws B' windows,
and the loss subtracts ``lam * hterm_objective(log pi(a|s) of the windows, their rewards)``.
With ``--lam 0`` no window is drawn and the loop is plain PPO. Only kspin's H-term and D2
pieces are imported; the rest is PyTorch and Gymnasium.

D2's rewards are the env's raw per-step rewards (the paper's reading; ``--h-reward-norm
minmax`` scales them to [0, 1] over D2, as the authors' code does), recorded before
``NormalizeReward``; its observations are the normalised ones the agent saw.
"""

from __future__ import annotations

import argparse
import ast
import dataclasses
import inspect
import os
import time
from dataclasses import dataclass

import gymnasium as gym
import numpy as np
import torch
import torch.nn as nn
from torch.distributions.normal import Normal
from torch.utils.tensorboard import SummaryWriter

from kspin.deep.d2_buffer import D2Buffer, RolloutEpisodes
from kspin.deep.hterm import hterm_objective


@dataclass
class Args:
    exp_name: str = "cleanrl_ppo_h"
    """Name of the experiment (the run directory is ``runs/{env_id}__{exp_name}__{seed}__{time}``)."""
    seed: int = 1
    """Seed of PyTorch, the minibatch permutations, the envs and D2's sampling."""
    torch_deterministic: bool = True
    """``torch.backends.cudnn.deterministic``."""
    cuda: bool = False
    """Use CUDA when available."""
    env_id: str = "Hopper-v5"
    """Gymnasium id of an env with Box observations and actions."""
    total_timesteps: int = 1_000_000
    """Env steps of the run (all envs together)."""
    learning_rate: float = 3e-4
    """Adam step size."""
    num_envs: int = 1
    """Parallel envs (SyncVectorEnv)."""
    num_steps: int = 2048
    """Steps per env per rollout."""
    anneal_lr: bool = True
    """Decay the learning rate linearly to 0."""
    gamma: float = 0.99
    """Discount."""
    gae_lambda: float = 0.95
    """GAE lambda."""
    num_minibatches: int = 32
    """Minibatches per epoch."""
    update_epochs: int = 10
    """Passes over each rollout."""
    norm_adv: bool = True
    """Normalise advantages per minibatch."""
    clip_coef: float = 0.2
    """Surrogate clipping coefficient."""
    clip_vloss: bool = True
    """Clip the value loss."""
    ent_coef: float = 0.0
    """Entropy bonus weight."""
    vf_coef: float = 0.5
    """Value loss weight."""
    max_grad_norm: float = 0.5
    """Global gradient-norm clip."""
    target_kl: float | None = None
    """Stop an update's epochs when the approximate KL exceeds it (None: never)."""
    # H-term (eq. (17)) and buffer D2 (Sec. 4.1); lam = 0 is plain PPO
    lam: float = 0.125
    """H-term temperature lambda (Table 6: 2^-3; the authors' variant: 2^-9)."""
    k: int = 16
    """Window length K (Table 6: 16)."""
    h_gamma: float | None = None
    """Discount inside the H-term; None uses gamma (the paper); the authors' code: 0.8."""
    h_reward_norm: str = "none"
    """D2's rewards: none (raw, the paper) or minmax (scaled to [0, 1] over D2, the authors')."""
    d2_capacity: int = 1000
    """Windows kept in D2 (Sec. 5.5)."""
    keep_fraction: float = 0.8
    """Share of each episode's windows kept, best by cumulative reward (Sec. 4.1)."""
    windows_per_minibatch: int | None = None
    """B'; None -> max(1, minibatch_size // k)."""

    @property
    def batch_size(self) -> int:
        return self.num_envs * self.num_steps

    @property
    def minibatch_size(self) -> int:
        return self.batch_size // self.num_minibatches

    @property
    def num_iterations(self) -> int:
        return self.total_timesteps // self.batch_size


def field_help() -> dict[str, str]:
    """Field name -> the docstring under it in :class:`Args`."""
    body = next(n for n in ast.parse(inspect.getsource(Args)).body).body  # type: ignore[attr-defined]
    return {a.target.id: b.value.value for a, b in zip(body, body[1:], strict=False)
            if isinstance(a, ast.AnnAssign) and isinstance(b, ast.Expr)}


def parse_args(argv: list[str] | None = None) -> Args:
    """``--field-name VALUE`` for every field of :class:`Args` (its docstring the help)."""
    docs = field_help()
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    for f in dataclasses.fields(Args):
        flag = "--" + f.name.replace("_", "-")
        doc = docs[f.name]
        if f.type in ("bool", bool):
            parser.add_argument(flag, type=lambda s: s.lower() in ("1", "true", "yes"),
                                default=f.default, help=doc, metavar="BOOL")
        elif "None" in str(f.type):
            kind = float if "float" in str(f.type) else int
            parser.add_argument(flag, type=lambda s, kind=kind: None if s == "None" else kind(s),
                                default=f.default, help=doc)
        else:
            kind = {"int": int, "float": float, "str": str}[str(f.type)]
            parser.add_argument(flag, type=kind, default=f.default, help=doc)
    args = Args(**vars(parser.parse_args(argv)))
    check(args)
    return args


def check(args: Args) -> None:
    """Refuse settings the loop cannot run, naming the argument."""
    def need(ok: bool, name: str, accepted: str) -> None:
        if not ok:
            raise ValueError(f"{name}: got {getattr(args, name)!r}, accepted: {accepted}")
    need(args.lam >= 0, "lam", "a float >= 0 (0 = plain PPO)")
    need(args.k >= 1, "k", "an int >= 1")
    need(args.h_reward_norm in ("none", "minmax"), "h_reward_norm", "'none' or 'minmax'")
    need(args.h_gamma is None or 0 < args.h_gamma <= 1, "h_gamma", "None or a float in (0, 1]")
    need(0 < args.keep_fraction <= 1, "keep_fraction", "a float in (0, 1]")
    need(args.d2_capacity >= 1, "d2_capacity", "an int >= 1")
    need(args.windows_per_minibatch is None or args.windows_per_minibatch >= 1,
         "windows_per_minibatch", "None (minibatch_size // k) or an int >= 1")
    need(args.num_minibatches >= 1 and args.batch_size % args.num_minibatches == 0,
         "num_minibatches", f"a divisor of num_envs * num_steps = {args.batch_size}")
    need(args.num_iterations >= 1, "total_timesteps",
         f"at least num_envs * num_steps = {args.batch_size}")


class RawReward(gym.Wrapper):
    """Keeps the env's last reward before normalisation, ``raw_reward`` (D2's reward)."""

    raw_reward = 0.0

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        self.raw_reward = float(reward)
        return obs, reward, terminated, truncated, info


def make_env(env_id: str, gamma: float):
    def thunk():
        env = gym.make(env_id)
        env = gym.wrappers.FlattenObservation(env)
        env = gym.wrappers.RecordEpisodeStatistics(env)
        env = gym.wrappers.ClipAction(env)
        env = gym.wrappers.NormalizeObservation(env)
        env = gym.wrappers.TransformObservation(env, lambda obs: np.clip(obs, -10, 10),
                                                env.observation_space)
        env = RawReward(env)
        env = gym.wrappers.NormalizeReward(env, gamma=gamma)
        env = gym.wrappers.TransformReward(env, lambda reward: np.clip(reward, -10, 10))
        return env
    return thunk


def layer_init(layer: nn.Linear, std: float = np.sqrt(2), bias_const: float = 0.0) -> nn.Linear:
    torch.nn.init.orthogonal_(layer.weight, std)
    torch.nn.init.constant_(layer.bias, bias_const)
    return layer


class Agent(nn.Module):
    def __init__(self, envs: gym.vector.VectorEnv) -> None:
        super().__init__()
        obs_dim = int(np.prod(envs.single_observation_space.shape))
        act_dim = int(np.prod(envs.single_action_space.shape))
        self.critic = nn.Sequential(
            layer_init(nn.Linear(obs_dim, 64)), nn.Tanh(),
            layer_init(nn.Linear(64, 64)), nn.Tanh(),
            layer_init(nn.Linear(64, 1), std=1.0),
        )
        self.actor_mean = nn.Sequential(
            layer_init(nn.Linear(obs_dim, 64)), nn.Tanh(),
            layer_init(nn.Linear(64, 64)), nn.Tanh(),
            layer_init(nn.Linear(64, act_dim), std=0.01),
        )
        self.actor_logstd = nn.Parameter(torch.zeros(1, act_dim))

    def get_value(self, x: torch.Tensor) -> torch.Tensor:
        return self.critic(x)

    def get_action_and_value(self, x: torch.Tensor, action: torch.Tensor | None = None):
        action_mean = self.actor_mean(x)
        probs = Normal(action_mean, self.actor_logstd.expand_as(action_mean).exp())
        if action is None:
            action = probs.sample()
        return action, probs.log_prob(action).sum(1), probs.entropy().sum(1), self.critic(x)


def main(args: Args) -> str:
    """Train; returns the run directory (TensorBoard events, ``agent.pt``)."""
    check(args)
    run_name = f"{args.env_id}__{args.exp_name}__{args.seed}__{int(time.time())}"
    run_dir = os.path.join("runs", run_name)
    writer = SummaryWriter(run_dir)
    writer.add_text("hyperparameters", "|param|value|\n|-|-|\n" + "\n".join(
        f"|{key}|{value}|" for key, value in vars(args).items()))

    rng = np.random.default_rng(args.seed)  # the minibatch permutations
    torch.manual_seed(args.seed)
    torch.backends.cudnn.deterministic = args.torch_deterministic
    device = torch.device("cuda" if torch.cuda.is_available() and args.cuda else "cpu")

    envs = gym.vector.SyncVectorEnv(
        [make_env(args.env_id, args.gamma) for _ in range(args.num_envs)],
        autoreset_mode=gym.vector.AutoresetMode.SAME_STEP)  # a done step returns the reset obs
    assert isinstance(envs.single_action_space, gym.spaces.Box), "continuous actions only"
    limit = envs.envs[0].spec.max_episode_steps if envs.envs[0].spec else None
    if limit is not None and args.k > limit:  # no episode would give a window: h stays 0
        raise ValueError(f"k: got {args.k}, accepted: an int in [1, {limit}] (an episode of "
                         f"{args.env_id} lasts at most {limit} steps)")
    agent = Agent(envs).to(device)
    optimizer = torch.optim.Adam(agent.parameters(), lr=args.learning_rate, eps=1e-5)

    # storage of one rollout; dones[t] = 1 where step t begins an episode
    obs = torch.zeros((args.num_steps, args.num_envs)
                      + envs.single_observation_space.shape).to(device)
    actions = torch.zeros((args.num_steps, args.num_envs)
                          + envs.single_action_space.shape).to(device)
    logprobs = torch.zeros((args.num_steps, args.num_envs)).to(device)
    rewards = torch.zeros((args.num_steps, args.num_envs)).to(device)
    dones = torch.zeros((args.num_steps, args.num_envs)).to(device)
    values = torch.zeros((args.num_steps, args.num_envs)).to(device)
    raw_rewards = np.zeros((args.num_steps, args.num_envs))  # H-term: D2's rewards

    # H-term: buffer D2 and its own generator (the lam = 0 loop draws nothing from it)
    k = args.k
    windows = args.windows_per_minibatch or max(1, args.minibatch_size // k)
    h_gamma = args.gamma if args.h_gamma is None else args.h_gamma
    d2 = D2Buffer(1, args.d2_capacity, k, int(np.prod(envs.single_observation_space.shape)),
                  int(np.prod(envs.single_action_space.shape)), args.keep_fraction,
                  rewards_only=args.lam == 0)
    episodes = RolloutEpisodes(args.num_envs)
    d2_rng = np.random.default_rng([args.seed, 0x4B32])

    global_step = 0
    start_time = time.time()
    next_obs, _ = envs.reset(seed=args.seed)
    next_obs = torch.Tensor(next_obs).to(device)
    next_done = torch.ones(args.num_envs).to(device)  # the first step begins an episode

    for iteration in range(1, args.num_iterations + 1):
        if args.anneal_lr:
            frac = 1.0 - (iteration - 1.0) / args.num_iterations
            optimizer.param_groups[0]["lr"] = frac * args.learning_rate

        for step in range(args.num_steps):
            global_step += args.num_envs
            obs[step] = next_obs
            dones[step] = next_done
            with torch.no_grad():
                action, logprob, _, value = agent.get_action_and_value(next_obs)
                values[step] = value.flatten()
            actions[step] = action
            logprobs[step] = logprob

            next_obs, reward, terminations, truncations, infos = envs.step(action.cpu().numpy())
            next_done = np.logical_or(terminations, truncations)
            rewards[step] = torch.tensor(reward).to(device).view(-1)
            raw_rewards[step] = [e.get_wrapper_attr("raw_reward") for e in envs.envs]  # H-term
            next_obs = torch.Tensor(next_obs).to(device)
            next_done = torch.Tensor(next_done).to(device)
            final = infos.get("final_info", {})  # the done envs' last step (reset the same step)
            for i in np.flatnonzero(final.get("_episode", [])):
                writer.add_scalar("charts/episodic_return", final["episode"]["r"][i], global_step)
                writer.add_scalar("charts/episodic_length", final["episode"]["l"][i], global_step)

        # H-term: the rollout's finished episodes into D2 (windows never cross an episode)
        full = args.lam > 0
        episodes.add(d2, 0, obs.cpu().numpy() if full else None,
                     actions.cpu().numpy() if full else None, raw_rewards,
                     dones.cpu().numpy().astype(bool), next_done.cpu().numpy().astype(bool))

        # GAE (dones[t + 1] = 1: step t ended its episode; truncation treated as termination)
        with torch.no_grad():
            next_value = agent.get_value(next_obs).reshape(1, -1)
            advantages = torch.zeros_like(rewards).to(device)
            lastgaelam = 0
            for t in reversed(range(args.num_steps)):
                if t == args.num_steps - 1:
                    nextnonterminal = 1.0 - next_done
                    nextvalues = next_value
                else:
                    nextnonterminal = 1.0 - dones[t + 1]
                    nextvalues = values[t + 1]
                delta = rewards[t] + args.gamma * nextvalues * nextnonterminal - values[t]
                lastgaelam = delta + args.gamma * args.gae_lambda * nextnonterminal * lastgaelam
                advantages[t] = lastgaelam
            returns = advantages + values

        b_obs = obs.reshape((-1,) + envs.single_observation_space.shape)
        b_logprobs = logprobs.reshape(-1)
        b_actions = actions.reshape((-1,) + envs.single_action_space.shape)
        b_advantages = advantages.reshape(-1)
        b_returns = returns.reshape(-1)
        b_values = values.reshape(-1)

        # H-term: B' windows for every minibatch of this update, drawn at once
        if args.lam > 0:
            hb = d2.h_batch([d2_rng], args.update_epochs * args.num_minibatches, windows,
                            h_gamma, args.h_reward_norm == "minmax",
                            lambda o: o.astype(np.float32), device)
        b_inds = np.arange(args.batch_size)
        clipfracs, hterms = [], []
        m = 0
        for _epoch in range(args.update_epochs):
            rng.shuffle(b_inds)
            for start in range(0, args.batch_size, args.minibatch_size):
                mb_inds = b_inds[start:start + args.minibatch_size]
                _, newlogprob, entropy, newvalue = agent.get_action_and_value(
                    b_obs[mb_inds], b_actions[mb_inds])
                logratio = newlogprob - b_logprobs[mb_inds]
                ratio = logratio.exp()
                with torch.no_grad():
                    old_approx_kl = (-logratio).mean()
                    approx_kl = ((ratio - 1) - logratio).mean()
                    clipfracs += [((ratio - 1.0).abs() > args.clip_coef).float().mean().item()]

                mb_advantages = b_advantages[mb_inds]
                if args.norm_adv:
                    mb_advantages = (mb_advantages - mb_advantages.mean()) / (
                        mb_advantages.std() + 1e-8)
                pg_loss1 = -mb_advantages * ratio
                pg_loss2 = -mb_advantages * torch.clamp(ratio, 1 - args.clip_coef,
                                                        1 + args.clip_coef)
                pg_loss = torch.max(pg_loss1, pg_loss2).mean()

                newvalue = newvalue.view(-1)
                if args.clip_vloss:
                    v_loss_unclipped = (newvalue - b_returns[mb_inds]) ** 2
                    v_clipped = b_values[mb_inds] + torch.clamp(
                        newvalue - b_values[mb_inds], -args.clip_coef, args.clip_coef)
                    v_loss_clipped = (v_clipped - b_returns[mb_inds]) ** 2
                    v_loss = 0.5 * torch.max(v_loss_unclipped, v_loss_clipped).mean()
                else:
                    v_loss = 0.5 * ((newvalue - b_returns[mb_inds]) ** 2).mean()
                entropy_loss = entropy.mean()
                loss = pg_loss - args.ent_coef * entropy_loss + v_loss * args.vf_coef

                if args.lam > 0:  # H-term: eq. (17) on this minibatch's windows
                    _, h_logp, _, _ = agent.get_action_and_value(hb.obs[0, m], hb.actions[0, m])
                    h = hterm_objective(h_logp.view(windows, k), hb.rewards[0, m], h_gamma)
                    h = h * hb.mask[0]  # 0 while D2 is empty
                    loss = loss - args.lam * h
                    hterms.append(h.item())
                m += 1

                optimizer.zero_grad()
                loss.backward()
                nn.utils.clip_grad_norm_(agent.parameters(), args.max_grad_norm)
                optimizer.step()

            if args.target_kl is not None and approx_kl > args.target_kl:
                break

        y_pred, y_true = b_values.cpu().numpy(), b_returns.cpu().numpy()
        var_y = np.var(y_true)
        explained_var = np.nan if var_y == 0 else 1 - np.var(y_true - y_pred) / var_y

        writer.add_scalar("charts/learning_rate", optimizer.param_groups[0]["lr"], global_step)
        writer.add_scalar("losses/value_loss", v_loss.item(), global_step)
        writer.add_scalar("losses/policy_loss", pg_loss.item(), global_step)
        writer.add_scalar("losses/entropy", entropy_loss.item(), global_step)
        writer.add_scalar("losses/old_approx_kl", old_approx_kl.item(), global_step)
        writer.add_scalar("losses/approx_kl", approx_kl.item(), global_step)
        writer.add_scalar("losses/clipfrac", np.mean(clipfracs), global_step)
        writer.add_scalar("losses/explained_variance", explained_var, global_step)
        writer.add_scalar("losses/hterm", np.mean(hterms) if hterms else 0.0, global_step)
        h_value = d2.h_values(h_gamma, args.h_reward_norm == "minmax")[0]  # Fig. 6's H value
        if np.isfinite(h_value):
            writer.add_scalar("charts/h_value", h_value, global_step)
        sps = int(global_step / (time.time() - start_time))
        writer.add_scalar("charts/SPS", sps, global_step)
        print(f"iteration {iteration}/{args.num_iterations} global_step={global_step} SPS={sps}")

    torch.save(agent.state_dict(), os.path.join(run_dir, "agent.pt"))
    envs.close()
    writer.close()
    return run_dir


if __name__ == "__main__":
    main(parse_args())
