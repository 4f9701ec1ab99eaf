"""The training loop: rollout of all seeds in lockstep, GAE, batched PPO(+H) update, logging,
checkpoints, final evaluation. ``train(config)`` is the Python API of
``python -m kspin.deep.train``.

Randomness per seed ``seed`` (nothing is shared between seeds):

- network init: ``torch.Generator`` seeded ``derive_seed(seed, 3)``;
- action noise, minibatch permutations, D2 sampling: one ``numpy.random.Generator``
  (PCG64, ``derive_seed(seed, 2)``), drawn in a fixed order;
- env ``e``: first ``reset(seed=derive_seed(seed, 1, e))``, then the env's own ``np_random``;
- test episode ``j``: ``reset(seed=derive_seed(seed, 4, j))``.

Checkpoints are taken between updates and hold every piece of state the rest of the run
depends on (see ``docs/deep.md``), so a resumed run reproduces the uninterrupted one
exactly (except the wall-clock columns ``charts/SPS`` and ``time/elapsed_s``).
"""

from __future__ import annotations

import copy
import csv
import io
import json
import math
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch

from kspin.deep.checkpoint import (
    CHECKPOINT,
    CONFIG,
    EVAL,
    METRICS,
    POLICY,
    atomic_torch_save,
    atomic_write_json,
    atomic_write_text,
    load_checkpoint,
)
from kspin.deep.config import PPOConfig
from kspin.deep.d2_buffer import D2Buffer
from kspin.deep.envs import STREAM_INIT, STREAM_POLICY, EnvSet, derive_seed
from kspin.deep.evaluate import evaluate
from kspin.deep.gae import compute_gae
from kspin.deep.networks import StackedActorCritic
from kspin.deep.normalize import ObsNormalizer, RewardNormalizer
from kspin.deep.ppo import STAT_NAMES, HBatch, RolloutBatch, ppo_update

VALUE_PASS_ROWS = 65536
"""Most observations (all seeds together) in one pass of the rollout's batched critic."""

TIME_COLUMNS = ("time/elapsed_s", "charts/SPS")
"""Wall-clock columns of metrics.csv: the only ones that differ between identical runs."""


def metric_columns(seeds: tuple[int, ...]) -> list[str]:
    """The columns of metrics.csv, in order."""
    cols = ["update", "global_step", "env_steps_total", *TIME_COLUMNS, "charts/learning_rate"]
    per_seed = [
        "charts/episodic_return",
        "charts/episodic_length",
        "charts/episodes",
        "charts/hvalue",
        "charts/d2_size",
        *(f"losses/{k}" for k in STAT_NAMES),
        "losses/explained_variance",
    ]
    for name in per_seed:
        cols.append(name)
        cols.extend(f"{name}/seed_{s}" for s in seeds)
    return cols


def _fmt(x: Any) -> str:
    if isinstance(x, (float, np.floating)):
        return repr(float(x))
    return str(x)


def _nanmean(x: np.ndarray) -> float:
    x = np.asarray(x, dtype=np.float64)
    ok = ~np.isnan(x)
    return float(x[ok].mean()) if ok.any() else float("nan")


class Trainer:
    """All state of one run (``S`` seeds). See the module docstring.

    Sets torch's intra-op thread count, process-wide as ``torch.set_num_threads`` does: 1
    during rollouts, ``cfg.torch_threads`` (resolved) during updates.

    Args:
        cfg: a validated config.
        run_dir: the run directory (created by :func:`train`).
    """

    def __init__(self, cfg: PPOConfig, run_dir: Path) -> None:
        self.cfg = cfg
        self.run_dir = run_dir
        self.update_threads = cfg.resolved_torch_threads
        torch.set_num_threads(1)
        self.device = torch.device(cfg.device)
        seeds = cfg.seeds
        n_s, n_e = len(seeds), cfg.num_envs
        self.t_max = cfg.resolved_max_episode_steps()
        self.envs = EnvSet(cfg.env_id, seeds, n_e, self.t_max)
        d, a = self.envs.obs_dim, self.envs.act_dim
        self.model = StackedActorCritic(
            n_s, d, a, cfg.hidden_sizes, cfg.activation,
            [derive_seed(s, STREAM_INIT) for s in seeds],
        ).to(self.device)
        self.optimizer = torch.optim.Adam(
            self.model.parameters(), lr=cfg.learning_rate, eps=cfg.adam_eps, fused=True
        )
        self.rngs = [np.random.Generator(np.random.PCG64(derive_seed(s, STREAM_POLICY)))
                     for s in seeds]
        self.obs_norm = ObsNormalizer(n_s, d, cfg.clip_obs, enabled=cfg.normalize_obs)
        self.rew_norm = RewardNormalizer(n_s, n_e, cfg.gamma, cfg.clip_reward,
                                         enabled=cfg.normalize_reward)
        self.d2 = D2Buffer(n_s, cfg.d2_capacity, cfg.k, d, a, cfg.keep_fraction)
        # the running episode of every env (raw), for D2 and the training-return metrics
        self.ep_obs = np.zeros((n_s, n_e, self.t_max, d), dtype=np.float32)
        self.ep_act = np.zeros((n_s, n_e, self.t_max, a), dtype=np.float32)
        self.ep_rew = np.zeros((n_s, n_e, self.t_max), dtype=np.float64)
        self.ep_return = np.zeros((n_s, n_e))
        self.update = 0
        self.global_step = 0  # per seed
        self.elapsed = 0.0
        self.rows: list[dict[str, str]] = []
        self.finished = False
        raw = self.envs.reset_all()
        self.obs_norm.update(raw)
        self.raw_obs = raw
        self.obs = self.obs_norm.normalize(raw)

    # ------------------------------------------------------------------------------ state
    def state_dict(self) -> dict[str, Any]:
        """Everything the rest of the run depends on."""
        return {
            "format": 1,
            "config": self.cfg.to_dict(),
            "update": self.update,
            "global_step": self.global_step,
            "elapsed": self.elapsed,
            "finished": self.finished,
            "model": {k: v.detach().cpu().clone() for k, v in self.model.state_dict().items()},
            "optimizer": copy.deepcopy(self.optimizer.state_dict()),
            "rngs": [r.bit_generator.state for r in self.rngs],
            "torch_rng": torch.get_rng_state(),
            "obs_norm": self.obs_norm.rms.state_dict(),
            "rew_norm": self.rew_norm.state_dict(),
            "d2": self.d2.state_dict(),
            "envs": self.envs.get_state(),
            "raw_obs": self.raw_obs.copy(),
            "obs": self.obs.copy(),
            "ep_obs": self.ep_obs.copy(),
            "ep_act": self.ep_act.copy(),
            "ep_rew": self.ep_rew.copy(),
            "ep_return": self.ep_return.copy(),
            "rows": list(self.rows),
        }

    def load_state_dict(self, st: dict[str, Any]) -> None:
        self.update = int(st["update"])
        self.global_step = int(st["global_step"])
        self.elapsed = float(st["elapsed"])
        self.finished = bool(st["finished"])
        self.model.load_state_dict(st["model"])
        self.optimizer.load_state_dict(st["optimizer"])
        for r, s in zip(self.rngs, st["rngs"], strict=True):
            r.bit_generator.state = s
        torch.set_rng_state(st["torch_rng"])
        self.obs_norm.rms.load_state_dict(st["obs_norm"])
        self.rew_norm.load_state_dict(st["rew_norm"])
        self.d2.load_state_dict(st["d2"])
        self.envs.set_state(st["envs"])
        self.raw_obs = st["raw_obs"]
        self.obs = st["obs"]
        self.ep_obs[...] = st["ep_obs"]
        self.ep_act[...] = st["ep_act"]
        self.ep_rew[...] = st["ep_rew"]
        self.ep_return[...] = st["ep_return"]
        self.rows = list(st["rows"])

    def save_checkpoint(self) -> None:
        atomic_torch_save(self.run_dir / CHECKPOINT, self.state_dict())

    def close(self) -> None:
        """Close the environments."""
        self.envs.close()

    # ------------------------------------------------------------------------------ rollout
    @torch.no_grad()
    def rollout(self) -> tuple[RolloutBatch, list[list[float]], list[list[int]]]:
        """``n_steps`` steps of every env; returns the batch and finished episodes per seed.

        Only the actor runs at each step; the critic values ``V(o_t)`` of the whole rollout
        are batched passes at the end, ``VALUE_PASS_ROWS`` observations at most each (the
        critic does not change during a rollout), and the bootstrap values of truncated
        episodes' final observations one pass per step that has any.
        """
        cfg, dev = self.cfg, self.device
        n_s, n_e, t_len = len(cfg.seeds), cfg.num_envs, cfg.n_steps
        d, a = self.envs.obs_dim, self.envs.act_dim
        obs_buf = torch.zeros((t_len, n_s, n_e, d), device=dev)
        act_buf = torch.zeros((t_len, n_s, n_e, a), device=dev)
        logp_buf = torch.zeros((t_len, n_s, n_e), device=dev)
        rew_buf = np.zeros((t_len, n_s, n_e), dtype=np.float32)
        end_buf = np.zeros((t_len, n_s, n_e), dtype=np.float32)
        ep_returns: list[list[float]] = [[] for _ in range(n_s)]
        ep_lengths: list[list[int]] = [[] for _ in range(n_s)]
        s_idx, e_idx = np.meshgrid(np.arange(n_s), np.arange(n_e), indexing="ij")
        model = self.model
        for t in range(t_len):
            obs_t = torch.as_tensor(self.obs, device=dev)
            mean, logstd = model.mean_logstd(obs_t)
            noise = np.stack([r.standard_normal((n_e, a)) for r in self.rngs]).astype(np.float32)
            action = mean + logstd.exp() * torch.as_tensor(noise, device=dev)
            logp = model.log_prob(mean, logstd, action)
            obs_buf[t], act_buf[t], logp_buf[t] = obs_t, action, logp
            act_np = action.cpu().numpy()

            pos = self.envs.ep_len.copy()  # step index within the running episode
            self.ep_obs[s_idx, e_idx, pos] = self.raw_obs
            self.ep_act[s_idx, e_idx, pos] = act_np
            next_raw, r, term, trunc, final = self.envs.step(act_np.astype(np.float64))
            self.ep_rew[s_idx, e_idx, pos] = r
            self.ep_return += r
            ends = term | trunc
            r_norm = self.rew_norm(r, ends)
            if cfg.bootstrap_truncated and trunc.any():
                fin = np.zeros_like(self.raw_obs)
                for (s, e), o in final.items():
                    fin[s, e] = o
                v_fin = model.value(torch.as_tensor(self.obs_norm.normalize(fin), device=dev))
                r_norm = r_norm + cfg.gamma * v_fin.cpu().numpy().astype(np.float64) * trunc
            for s, e in sorted(final):
                length = int(pos[s, e]) + 1
                ep_returns[s].append(float(self.ep_return[s, e]))
                ep_lengths[s].append(length)
                self.d2.add_episode(
                    s, self.ep_obs[s, e, :length], self.ep_act[s, e, :length],
                    self.ep_rew[s, e, :length],
                )
                self.ep_return[s, e] = 0.0
            rew_buf[t] = r_norm
            end_buf[t] = ends
            self.obs_norm.update(next_raw)
            self.raw_obs = next_raw
            self.obs = self.obs_norm.normalize(next_raw)

        # V(o_t) for every step, batched: [T, S, E, d] -> [S, T'*E, d] -> [T', S, E] per chunk
        # of T' steps (at most VALUE_PASS_ROWS rows per pass, to bound the activations' memory)
        chunk = max(1, VALUE_PASS_ROWS // (n_s * n_e))
        val_buf = torch.cat([
            model.value(obs_buf[t0:t0 + chunk].transpose(0, 1).reshape(n_s, -1, d))
            .view(n_s, -1, n_e).transpose(0, 1)
            for t0 in range(0, t_len, chunk)
        ])
        last_v = model.value(torch.as_tensor(self.obs, device=dev))
        rew_t = torch.as_tensor(rew_buf, device=dev)
        adv, ret = compute_gae(rew_t, val_buf, torch.as_tensor(end_buf, device=dev), last_v,
                               cfg.gamma, cfg.gae_lambda)

        def flat(x: torch.Tensor) -> torch.Tensor:  # [T, S, E, ...] -> [S, T*E, ...]
            x = x.transpose(0, 1)
            return x.reshape(n_s, t_len * n_e, *x.shape[3:])

        batch = RolloutBatch(flat(obs_buf), flat(act_buf), flat(logp_buf), flat(val_buf),
                             flat(adv), flat(ret))
        return batch, ep_returns, ep_lengths

    def h_batch(self, n_minibatches: int) -> HBatch:
        """Sample ``B'`` D2 windows per minibatch for every seed (Alg. 1 line 13)."""
        cfg = self.cfg
        bp, k = cfg.resolved_windows_per_minibatch, cfg.k
        n_s = len(cfg.seeds)
        idx = self.d2.sample_indices(self.rngs, n_minibatches * bp)
        obs, act, rew = self.d2.gather(idx)  # [S, M*B', K, ...]
        if cfg.h_reward_norm == "minmax":
            lo, hi = self.d2.reward_minmax()
            rew = (rew - lo[:, None, None]) / np.maximum(hi - lo, 1e-8)[:, None, None]
        d, a = obs.shape[-1], act.shape[-1]
        obs_n = self.obs_norm.normalize(obs.astype(np.float64).reshape(n_s, -1, d))
        dev = self.device
        return HBatch(
            obs=torch.as_tensor(obs_n.reshape(n_s, n_minibatches, bp * k, d), device=dev),
            actions=torch.as_tensor(act.reshape(n_s, n_minibatches, bp * k, a), device=dev),
            rewards=torch.as_tensor(rew.reshape(n_s, n_minibatches, bp, k).astype(np.float32),
                                    device=dev),
            mask=torch.as_tensor((self.d2.size > 0).astype(np.float32), device=dev),
            gamma=cfg.resolved_h_gamma,
        )

    # ------------------------------------------------------------------------------ one update
    def step_update(self) -> dict[str, str]:
        """One rollout + PPO(+H) update; returns the metrics row."""
        cfg = self.cfg
        t0 = time.perf_counter()
        self.update += 1
        lr = cfg.learning_rate
        if cfg.anneal_lr:
            lr = (1.0 - (self.update - 1.0) / cfg.num_updates) * cfg.learning_rate
        for g in self.optimizer.param_groups:
            g["lr"] = lr
        torch.set_num_threads(1)  # the rollout's forwards are too small for threads
        batch, ep_ret, ep_len = self.rollout()
        torch.set_num_threads(self.update_threads)
        self.global_step += cfg.batch_size
        n = cfg.batch_size
        perms = np.stack([np.stack([r.permutation(n) for r in self.rngs])
                          for _ in range(cfg.update_epochs)])  # [epochs, S, N]
        hb = None
        if cfg.lam > 0:
            hb = self.h_batch(cfg.update_epochs * (n // cfg.minibatch_size))
        stats = ppo_update(
            self.model, self.optimizer, batch, perms, cfg.minibatch_size, cfg.clip_coef,
            cfg.clip_vloss, cfg.ent_coef, cfg.vf_coef, cfg.max_grad_norm, cfg.norm_adv,
            lam=cfg.lam, hbatch=hb,
        )
        with torch.no_grad():
            y = batch.returns
            var_y = y.var(1)
            ev = 1.0 - (y - batch.values).var(1) / var_y
            ev = torch.where(var_y == 0, torch.full_like(ev, float("nan")), ev)
        dt = time.perf_counter() - t0
        self.elapsed += dt
        seeds = cfg.seeds
        per_seed: dict[str, np.ndarray] = {
            "charts/episodic_return": np.array(
                [np.mean(x) if x else np.nan for x in ep_ret], dtype=np.float64),
            "charts/episodic_length": np.array(
                [np.mean(x) if x else np.nan for x in ep_len], dtype=np.float64),
            "charts/episodes": np.array([len(x) for x in ep_ret], dtype=np.float64),
            "charts/hvalue": self.d2.h_values(cfg.resolved_h_gamma,
                                              minmax=cfg.h_reward_norm == "minmax"),
            "charts/d2_size": self.d2.size.astype(np.float64),
        }
        for key, val in stats.items():
            per_seed[f"losses/{key}"] = val.cpu().numpy().astype(np.float64)
        per_seed["losses/explained_variance"] = ev.cpu().numpy().astype(np.float64)
        row: dict[str, Any] = {
            "update": self.update,
            "global_step": self.global_step,
            "env_steps_total": self.global_step * len(seeds),
            "time/elapsed_s": self.elapsed,
            "charts/SPS": cfg.batch_size * len(seeds) / dt,
            "charts/learning_rate": lr,
        }
        for name, vals in per_seed.items():
            row[name] = _nanmean(vals)
            for s, v in zip(seeds, vals, strict=True):
                row[f"{name}/seed_{s}"] = float(v)
        out = {c: _fmt(row[c]) for c in metric_columns(seeds)}
        self.rows.append(out)
        return out


# ---------------------------------------------------------------------------------- driver
def _write_metrics(path: Path, rows: list[dict[str, str]], cols: list[str]) -> None:
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=cols, lineterminator="\n")
    w.writeheader()
    w.writerows(rows)
    atomic_write_text(path, buf.getvalue())


def _resolved_like(config: PPOConfig, saved: PPOConfig, run_dir: Path) -> dict[str, Any]:
    """``config`` resolved as a new run would have been, for comparison with ``saved`` (the
    run's config.json): ``torch_threads=0`` matches the count recorded there, which may differ
    from this machine's CPU count."""
    d = config.resolved(saved.out or str(run_dir)).to_dict()
    if config.torch_threads == 0:
        d["torch_threads"] = saved.torch_threads
    return d


def default_run_dir(cfg: PPOConfig) -> Path:
    return Path("runs") / f"{cfg.env_id}-lam{cfg.lam:g}-k{cfg.k}"


def train(
    config: PPOConfig | None = None,
    *,
    resume: str | Path | None = None,
    quiet: bool | None = None,
) -> Path:
    """Train (or, with ``resume=RUN_DIR``, continue) a run; returns the run directory.

    A new run needs a ``config``; the run directory (``config.out``) must not hold a run
    already (none of ``config.json``, ``checkpoint.pt``, ``metrics.csv``, ``policy.pt``,
    ``eval.json``). Writes ``config.json`` (the config with its derived values filled in,
    :meth:`PPOConfig.resolved`, written once the run is set up), ``metrics.csv`` (one row
    per update, appended and flushed), ``checkpoint.pt`` (atomically every
    ``checkpoint_every`` updates and at the end), ``policy.pt`` and ``eval.json``;
    TensorBoard logs under ``tb/`` if asked.
    """
    if resume is not None:
        run_dir = Path(resume)
        cfg_path = run_dir / CONFIG
        if not cfg_path.exists():
            raise ValueError(f"resume: {run_dir} has no {CONFIG}; accepted: a run directory")
        try:
            cfg = PPOConfig.from_dict(json.loads(cfg_path.read_text()))
        except (json.JSONDecodeError, UnicodeDecodeError, TypeError) as exc:
            raise ValueError(f"resume: {cfg_path} is not a kspin config "
                             f"({type(exc).__name__}: {exc}); accepted: the config.json "
                             "a run wrote") from None
        if config is not None and config.to_dict() != cfg.to_dict() and (
            _resolved_like(config.validate(), cfg, run_dir) != cfg.to_dict()
        ):  # the config.json of a new run holds the resolved config
            raise ValueError("resume: config differs from the run's config.json; "
                             "accepted: no config (or the same one) with resume")
        cfg.validate()
        state = load_checkpoint(run_dir) if (run_dir / CHECKPOINT).exists() else None
        if state is not None and state.get("config") != cfg.to_dict():
            raise ValueError(f"resume: {run_dir / CHECKPOINT} was written with another config "
                             f"than {run_dir / CONFIG}; accepted: an unmodified run directory")
    else:
        if config is None:
            raise ValueError("config: got None, accepted: a PPOConfig (or resume=RUN_DIR)")
        cfg = config.validate()
        run_dir = Path(cfg.out) if cfg.out is not None else default_run_dir(cfg)
        if run_dir.exists() and not run_dir.is_dir():
            raise ValueError(f"out: {run_dir} is a file; accepted: a directory path")
        held = [n for n in (CONFIG, CHECKPOINT, METRICS, POLICY, EVAL) if (run_dir / n).exists()]
        if held:
            raise ValueError(f"out: {run_dir} already holds a run ({', '.join(held)}); "
                             f"accepted: a new directory, or resume={str(run_dir)!r} to "
                             "continue it")
        try:
            run_dir.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise ValueError(f"out: cannot create {run_dir} ({exc}); accepted: a writable "
                             "directory path") from None
        cfg = cfg.resolved(str(run_dir))
        state = None
    if quiet is None:
        quiet = cfg.quiet

    trainer = Trainer(cfg, run_dir)
    if state is not None:
        trainer.load_state_dict(state)
    if resume is None:
        try:  # the env state must pickle, or the first checkpoint would fail mid-run
            trainer.envs.get_state()
        except Exception as exc:
            trainer.envs.close()
            raise ValueError(f"env_id: the state of {cfg.env_id!r} cannot be saved in a "
                             f"checkpoint ({type(exc).__name__}: {exc}); accepted: MuJoCo "
                             "envs, or envs whose attributes pickle") from None
        atomic_write_text(run_dir / CONFIG, cfg.to_json() + "\n")
    cols = metric_columns(cfg.seeds)
    metrics_path = run_dir / METRICS
    _write_metrics(metrics_path, trainer.rows, cols)  # drops rows after the checkpoint

    writer = None
    if cfg.tensorboard:
        from torch.utils.tensorboard import SummaryWriter

        writer = SummaryWriter(str(run_dir / "tb"), purge_step=trainer.global_step + 1)

    from tqdm import tqdm

    total = cfg.num_updates * cfg.batch_size
    bar = tqdm(total=total, initial=trainer.global_step, unit="step", disable=quiet,
               desc=f"{cfg.env_id} x{len(cfg.seeds)} seeds", dynamic_ncols=True)
    try:
        with open(metrics_path, "a", newline="") as fh:
            w = csv.DictWriter(fh, fieldnames=cols, lineterminator="\n")
            while trainer.update < cfg.num_updates:
                row = trainer.step_update()
                w.writerow(row)
                fh.flush()
                if writer is not None:
                    for c in cols[3:]:
                        v = float(row[c])
                        if not math.isnan(v):
                            writer.add_scalar(c, v, trainer.global_step)
                    writer.flush()
                last = trainer.update == cfg.num_updates
                if last or (cfg.checkpoint_every and trainer.update % cfg.checkpoint_every == 0):
                    trainer.finished = last
                    trainer.save_checkpoint()
                bar.update(cfg.batch_size)
                bar.set_postfix(SPS=f"{float(row['charts/SPS']):.0f}",
                                ret=f"{float(row['charts/episodic_return']):.1f}")
    finally:
        bar.close()
        if writer is not None:
            writer.close()

    if not (run_dir / POLICY).exists() or not (run_dir / EVAL).exists():
        atomic_torch_save(run_dir / POLICY, {
            "config": cfg.to_dict(),
            "model": {k: v.detach().cpu().clone() for k, v in trainer.model.state_dict().items()},
            "obs_norm": trainer.obs_norm.rms.state_dict(),
        })
        torch.set_num_threads(1)  # lockstep test episodes: small forwards, as in a rollout
        result = evaluate(trainer.model, trainer.obs_norm, cfg, cfg.eval_episodes)
        atomic_write_json(run_dir / EVAL, result)
        if not quiet and cfg.eval_episodes > 0:
            print(f"eval ({cfg.eval_episodes} episodes per seed): mean of seed means "
                  f"{result['mean_of_seed_means']:.1f}, std {result['std_of_seed_means']:.1f}"
                  f" -> {run_dir / EVAL}")
    trainer.close()
    return run_dir
