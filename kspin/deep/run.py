"""The run driver every kspin.deep algorithm shares: the loop ``iterate -> log -> checkpoint``,
the run directory, resume, divergence, the final evaluation (:func:`train`).

An algorithm (``kspin/deep/algorithm.py``, ``kspin/deep/algos/``) supplies only its own part;
:func:`train` never branches on the algorithm's name. The trained policies are read back by
``kspin/deep/policy.py``.

Randomness per run seed ``seed`` (nothing is shared between seeds): env ``e`` is first reset
with ``derive_seed(seed, 1, e)`` and then continues its own ``np_random``; the algorithm's
``numpy.random.Generator`` is seeded ``derive_seed(seed, 2)``; network init uses a
``torch.Generator`` seeded ``derive_seed(seed, 3)``; test episode ``j`` starts from
``reset(seed=derive_seed(seed, 4, j))`` (``kspin/deep/envs.py``).

Checkpoints are taken between iterations and hold every piece of state the rest of the run
depends on, so a resumed run reproduces the uninterrupted one exactly (except the
wall-clock columns ``charts/SPS`` and ``time/elapsed_s``).
"""

from __future__ import annotations

import csv
import dataclasses
import io
import math
import shutil
import time
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import torch

from kspin.deep.algorithm import ActFn, metric_columns
from kspin.deep.checkpoint import (
    CHECKPOINT,
    CHECKPOINT_FORMAT,
    CONFIG,
    EVAL,
    GROUPS_DIR,
    METRICS,
    POLICY,
    atomic_torch_save,
    atomic_write_json,
    atomic_write_text,
    load_checkpoint,
    load_policy_file,
)
from kspin.deep.config import ADDED_FIELDS, RunConfig, bf16_unsupported, tuples_as_lists
from kspin.deep.d2_buffer import D2Buffer
from kspin.deep.divergence import (
    DivergedWarning,
    describe,
    diverged_record,
    finite_per_seed,
    first_nonfinite,
    metric_finite,
    put_seed_slice,
    seed_slice,
)
from kspin.deep.envs import EnvSet
from kspin.deep.evaluate import evaluate
from kspin.deep.gaits import has_rules, label_eval
from kspin.deep.metrics import format_value, nanmean, write_metrics
from kspin.deep.policy import load_policy
from kspin.deep.registry import algorithm_for, read_config
from kspin.deep.seed_groups import train_grouped
from kspin.deep.system import record_system


class Run:
    """An algorithm plus the shared bookkeeping: counters, metrics rows, checkpoints.

    Args:
        cfg: a validated, resolved config.
        run_dir: the run directory.
    """

    def __init__(self, cfg: RunConfig, run_dir: Path) -> None:
        self.cfg = cfg
        self.run_dir = run_dir
        torch.set_num_threads(1)  # the algorithm raises it for its updates
        self.algo_cls = algorithm_for(cfg.algo)
        self.algo = self.algo_cls(cfg, run_dir)
        self.update = 0  # iterations done
        self.global_step = 0  # env steps per seed
        self.elapsed = 0.0
        self.rows: list[dict[str, str]] = []
        self.finished = False
        self.columns = metric_columns(self.algo_cls, cfg.seeds)
        self.diverged: dict[str, dict[str, Any]] = {}
        """str(seed) -> :func:`~kspin.deep.divergence.diverged_record` of each diverged seed."""
        self.last_good: dict[str, Any] = {}
        """str(seed) -> the diverged seed's policy state (:func:`seed_slice`) at the end of
        its last iteration that ended finite."""
        self._good: dict[str, Any] | None = None  # policy state after the last iteration

    def state_dict(self) -> dict[str, Any]:
        return {
            "format": CHECKPOINT_FORMAT,
            "config": self.cfg.to_dict(),
            "update": self.update,
            "global_step": self.global_step,
            "elapsed": self.elapsed,
            "finished": self.finished,
            "rows": list(self.rows),
            "diverged": {s: {"record": dict(r), "policy": self.last_good[s]}
                         for s, r in self.diverged.items()},
            "torch_rng": torch.get_rng_state(),
            "envs": self.algo.envs.get_state(),
            "algo": self.algo.state_dict(),
        }

    def load_state_dict(self, st: dict[str, Any]) -> None:
        if st.get("format") != CHECKPOINT_FORMAT:
            raise ValueError(f"resume: checkpoint format {st.get('format')!r}, accepted: "
                             f"{CHECKPOINT_FORMAT} (written by this version of kspin)")
        self.update = int(st["update"])
        self.global_step = int(st["global_step"])
        self.elapsed = float(st["elapsed"])
        self.finished = bool(st["finished"])
        self.rows = list(st["rows"])
        div = st.get("diverged", {})  # absent from checkpoints written before it existed
        self.diverged = {s: dict(d["record"]) for s, d in div.items()}
        self.last_good = {s: d["policy"] for s, d in div.items()}
        torch.set_rng_state(st["torch_rng"])
        self.algo.envs.set_state(st["envs"])
        self.algo.load_state_dict(st["algo"])

    def save_checkpoint(self) -> None:
        self.algo.before_checkpoint(self.finished)
        atomic_torch_save(self.run_dir / CHECKPOINT, self.state_dict())

    def step(self) -> dict[str, str]:
        """One iteration of the algorithm; returns (and keeps) its metrics row."""
        cfg = self.cfg
        t0 = time.perf_counter()
        if self._good is None:
            self._good = self.algo.policy_state()
        self.update += 1
        stopped = self.algo.stopped.copy()  # seeds that diverged before this iteration
        if stopped.all():  # every seed diverged: the rest of the run is rows of NaN
            self.global_step += cfg.iteration_steps
            row = {c: float("nan") for c in self.columns}
            row.update(update=self.update, global_step=self.global_step,
                       env_steps_total=self.global_step * len(cfg.seeds))
            out = {c: format_value(row[c]) for c in self.columns}
            self.rows.append(out)
            return out
        scalars, per_seed = self.algo.iterate(self.update)
        self.global_step += cfg.iteration_steps
        self._check_divergence(per_seed)
        for name, vals in per_seed.items():  # a stopped seed has no metrics
            per_seed[name] = np.where(stopped, np.nan, np.asarray(vals, dtype=np.float64))
        if not self.algo.stopped.all():
            self._good = self.algo.policy_state()
        dt = time.perf_counter() - t0
        self.elapsed += dt
        row: dict[str, Any] = {
            "update": self.update,
            "global_step": self.global_step,
            "env_steps_total": self.global_step * len(cfg.seeds),
            "time/elapsed_s": self.elapsed,
            "charts/SPS": cfg.iteration_steps * len(cfg.seeds) / dt,
            **scalars,
        }
        for name, vals in per_seed.items():
            row[name] = nanmean(vals)
            for s, v in zip(cfg.seeds, vals, strict=True):
                row[f"{name}/seed_{s}"] = float(v)
        out = {c: format_value(row[c]) for c in self.columns}
        self.rows.append(out)
        return out

    def _check_divergence(self, per_seed: dict[str, np.ndarray]) -> None:
        """Stop every seed whose loss, gradient or parameters are no longer finite after
        this iteration (``kspin/deep/divergence.py``), keeping its last good policy."""
        algo, n_s = self.algo, len(self.cfg.seeds)
        checks: dict[str, list[tuple[str, np.ndarray, np.ndarray]]] = {}
        for quantity, names in (("loss", self.algo_cls.loss_metrics),
                                ("gradient", self.algo_cls.gradient_metrics)):
            checks[quantity] = []
            for name in names:
                v = np.asarray(per_seed[name], dtype=np.float64)
                checks[quantity].append((name, metric_finite(v, algo.metric_counts.get(name)),
                                         v))
        ok = finite_per_seed(algo.seed_tensors(), n_s)
        checks["parameter"] = [("parameters", ok, np.full(n_s, np.nan))]
        for i in np.flatnonzero(~algo.stopped):
            hit = first_nonfinite(checks, int(i))
            if hit is None:
                continue
            seed = str(self.cfg.seeds[i])
            quantity, what, value = hit
            rec = diverged_record(int(seed), self.update, self.global_step, quantity, what,
                                  None if quantity == "parameter" else value)
            self.diverged[seed] = rec
            assert self._good is not None
            self.last_good[seed] = seed_slice(self._good, int(i))
            algo.envs.stop(int(i))
            left = int((~algo.stopped).sum())
            warnings.warn(f"{describe(rec)}; its training stopped, its policy file keeps the "
                          f"parameters of iteration {self.update - 1}, {left} of {n_s} seeds "
                          "go on", DivergedWarning, stacklevel=2)

    def policy_file(self) -> dict[str, Any]:
        """What ``policy.pt`` holds: the config, the algorithm's policy state with each
        diverged seed's last good slice, and the divergence records."""
        state = self.algo.policy_state()
        for seed, part in self.last_good.items():
            put_seed_slice(state, part, self.cfg.seeds.index(int(seed)))
        return {"config": self.cfg.to_dict(), **state, "diverged": dict(self.diverged)}

    def close(self) -> None:
        self.algo.close()


# ---------------------------------------------------------------------------------- driver
def _resolved_like(config: RunConfig, saved: RunConfig, run_dir: Path) -> dict[str, Any]:
    """``config`` resolved as a new run would have been, for comparison with ``saved`` (the
    run's config.json): ``torch_threads=0`` matches the count recorded there, which may differ
    from this machine's CPU count."""
    d = config.resolved(saved.out or str(run_dir)).to_dict()
    if config.torch_threads == 0:
        d["torch_threads"] = saved.torch_threads
    return d


@dataclasses.dataclass(frozen=True)
class Progress:
    """What a :func:`train` callback is given after each iteration."""

    run_dir: Path
    update: int
    """Iterations done (the one just finished included)."""
    num_iterations: int
    global_step: int
    """Env steps per seed so far."""
    row: dict[str, str]
    """The metrics row just written (metrics.csv's columns, as text)."""
    checkpointed: bool
    """Whether a checkpoint was written after this iteration."""


Callback = Callable[[Progress], "bool | None"]
"""Called after each iteration; returning ``False`` stops training there (as
Stable-Baselines3's callbacks do)."""


def train(
    config: RunConfig | None = None,
    *,
    resume: str | Path | None = None,
    quiet: bool | None = None,
    callback: Callback | None = None,
) -> Path:
    """Train (or, with ``resume=RUN_DIR``, continue) a run; returns the run directory.

    ``config`` is any algorithm's config (``PPOConfig``, ``DDPGConfig``, ...). A new run's
    directory (``config.out``) must not hold a run already (none of ``config.json``,
    ``checkpoint.pt``, ``metrics.csv``, ``policy.pt``, ``eval.json``). Writes
    ``config.json`` (the config with its derived values filled in,
    :meth:`RunConfig.resolved`, written once the run is set up), ``metrics.csv`` (one row
    per iteration, appended and flushed), ``checkpoint.pt`` (atomically every
    ``checkpoint_every`` iterations and at the end), ``policy.pt`` and ``eval.json`` (with
    each seed's gait label for tasks that have gait rules, ``gait_episodes``); TensorBoard
    logs under ``tb/`` if asked.

    ``callback(progress)`` runs after each iteration (after its checkpoint, when one is
    due) with a :class:`Progress`; when it returns ``False`` training stops there and the
    run is left as an interrupted one (no policy.pt or eval.json; ``resume=RUN_DIR``
    continues from its last checkpoint, as after a kill). Not with ``seed_groups > 1``
    (the groups train in other processes).
    """
    if callback is not None and not callable(callback):
        raise ValueError(f"callback: got {type(callback).__name__}, accepted: a function of "
                         "a Progress, or None")
    if resume is not None:
        run_dir = Path(resume)
        cfg = read_config(run_dir, "resume")
        if config is not None and not isinstance(config, RunConfig):
            raise ValueError(f"config: got {type(config).__name__}, accepted: None or the "
                             "run's own config (an algorithm's config such as PPOConfig) with "
                             "resume")
        if config is not None and config.to_dict() != cfg.to_dict() and (
            type(config) is not type(cfg)
            or _resolved_like(config.validate(), cfg, run_dir) != cfg.to_dict()
        ):  # the config.json of a new run holds the resolved config
            raise ValueError("resume: config differs from the run's config.json; "
                             "accepted: no config (or the same one) with resume")
        why = bf16_unsupported(cfg.device) if cfg.precision == "bf16" else ""
        if why:  # validate() would advise fp32, which a resume cannot switch to
            raise ValueError(f"resume: {run_dir} trains in bfloat16 (precision 'bf16'), which "
                             f"this machine cannot run natively ({why}); accepted: resuming "
                             "it on a machine with AVX512-BF16 or AMX (or a bf16 GPU), or a "
                             "new run with --precision fp32")
        cfg.validate()
        state = load_checkpoint(run_dir) if (run_dir / CHECKPOINT).exists() else None
        if state is None and (run_dir / EVAL).exists() and cfg.seed_groups == 1:
            raise ValueError(f"resume: {run_dir} holds a finished run's {EVAL} but no "
                             f"{CHECKPOINT} (an archived copy, or a run whose checkpoint was "
                             "deleted): training it again from step 0 would overwrite its "
                             "results; accepted: a run directory with its checkpoint (or a "
                             "new run)")
        if state is not None and _saved_config(state.get("config")) != cfg.to_dict():
            raise ValueError(f"resume: {run_dir / CHECKPOINT} was written with another config "
                             f"than {run_dir / CONFIG}; accepted: an unmodified run directory")
    else:
        if config is None:
            raise ValueError("config: got None, accepted: an algorithm's config such as "
                             "PPOConfig (or resume=RUN_DIR)")
        if not isinstance(config, RunConfig):
            raise ValueError(f"config: got {type(config).__name__}, accepted: an algorithm's "
                             "config such as PPOConfig or DDPGConfig")
        cfg = config.validate()
        run_dir = Path(cfg.out if cfg.out is not None else cfg.default_out())
        if run_dir.exists() and not run_dir.is_dir():
            raise ValueError(f"out: {run_dir} is a file; accepted: a directory path")
        held = [n for n in (CONFIG, CHECKPOINT, METRICS, POLICY, EVAL, GROUPS_DIR)
                if (run_dir / n).exists()]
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
    if cfg.seed_groups > 1:
        if callback is not None:
            raise ValueError(f"callback: got a callback with seed_groups = {cfg.seed_groups}, "
                             "accepted: None (the seed groups train in processes of their "
                             "own)")
        return _train_grouped(cfg, run_dir, quiet, new=resume is None)

    run = Run(cfg, run_dir)
    if state is not None:
        run.load_state_dict(state)
    try:
        if resume is None:
            _check_env_state(run.algo.envs, cfg.env_id)
        check_disk(run, run_dir)
    except ValueError:
        run.close()
        raise
    if resume is None:
        atomic_write_text(run_dir / CONFIG, cfg.to_json() + "\n")
    _record_system(run_dir, run.global_step, new=resume is None)
    cols = run.columns
    metrics_path = run_dir / METRICS
    write_metrics(metrics_path, run.rows, cols)  # drops rows after the checkpoint

    writer = None
    if cfg.tensorboard:
        from torch.utils.tensorboard import SummaryWriter

        writer = SummaryWriter(str(run_dir / "tb"), purge_step=run.global_step + 1)

    from tqdm import tqdm

    n_iter, it_steps = cfg.num_iterations, cfg.iteration_steps
    interrupted = False
    bar = tqdm(total=cfg.run_steps, initial=run.global_step, unit="step", disable=quiet,
               desc=f"{cfg.env_id} {cfg.algo} x{len(cfg.seeds)} seeds", dynamic_ncols=True)
    try:
        with open(metrics_path, "a", newline="") as fh:
            w = csv.DictWriter(fh, fieldnames=cols, lineterminator="\n")
            while run.update < n_iter:
                row = run.step()
                w.writerow(row)
                fh.flush()
                if writer is not None:
                    for c in cols[3:]:
                        v = float(row[c])
                        if not math.isnan(v):
                            writer.add_scalar(c, v, run.global_step)
                    writer.flush()
                last = run.update == n_iter
                saved = False
                if run.algo.stopped.all():  # every seed diverged: the last checkpoint stays
                    pass                    # the last good one
                elif last or (cfg.checkpoint_every and run.update % cfg.checkpoint_every == 0):
                    run.finished = last
                    run.save_checkpoint()
                    saved = True
                bar.update(it_steps)
                bar.set_postfix(SPS=f"{float(row['charts/SPS']):.0f}",
                                ret=f"{float(row['charts/episodic_return']):.1f}")
                if callback is not None and callback(Progress(
                        run_dir, run.update, n_iter, run.global_step, dict(row), saved)
                ) is False and not last:  # after the last iteration there is nothing to stop
                    interrupted = True
                    break
    finally:
        bar.close()
        if writer is not None:
            writer.close()

    if interrupted:  # the callback stopped it: resumable, as after a kill
        run.close()
        return run_dir
    if not (run_dir / POLICY).exists() or not (run_dir / EVAL).exists():
        atomic_torch_save(run_dir / POLICY, run.policy_file())
        write_evaluation(run.algo.act, cfg, run_dir, run.algo.policy_description, quiet,
                         run.algo.final_evaluation, run.diverged)
    run.close()
    return run_dir


def write_evaluation(act: ActFn, cfg: RunConfig, run_dir: Path, description: str,
                     quiet: bool, extra: Callable[[], dict[str, Any]] | None = None,
                     diverged: dict[str, dict[str, Any]] | None = None) -> None:
    """The final evaluation of a trained run: ``cfg.eval_episodes`` test episodes per seed of
    ``act``, the sections ``extra()`` adds and the gait labels (policy types, Table 2) for
    tasks that have gait rules, read from ``run_dir``'s policy, written to ``eval.json`` in
    one atomic write: a run stopped before it has no eval.json and evaluates again.
    A seed in ``diverged`` (str(seed) -> its divergence record) gets no test episodes: its
    entry holds the record instead of a return (:func:`kspin.deep.evaluate.evaluate`)."""
    torch.set_num_threads(1)  # lockstep test episodes: small forwards, as in a rollout
    result = evaluate(act, cfg, cfg.eval_episodes, description=description, diverged=diverged)
    if extra is not None:
        result.update(extra())
    if cfg.gait_episodes > 0 and has_rules(cfg.env_id) and len(diverged or ()) < len(cfg.seeds):
        result = label_eval(run_dir, result, episodes=cfg.gait_episodes)
    atomic_write_json(run_dir / EVAL, result)  # once, labels included: eval.json means done
    if diverged:
        warnings.warn(f"{len(diverged)} of {len(cfg.seeds)} seeds diverged (seeds "
                      f"{sorted(map(int, diverged))}): eval.json records them instead of a "
                      f"return -> {run_dir / EVAL}", DivergedWarning, stacklevel=2)
    if not quiet and cfg.eval_episodes > 0 and result["mean_of_seed_means"] is not None:
        print(f"eval ({cfg.eval_episodes} episodes per seed): mean of seed means "
              f"{result['mean_of_seed_means']:.1f}, std {result['std_of_seed_means']:.1f}"
              f" -> {run_dir / EVAL}")


def _saved_config(d: Any) -> Any:
    """A checkpoint's config dict with the fields added since it was written
    (:data:`kspin.deep.config.ADDED_FIELDS`) at the value they mean, for comparison with the
    run's config; any other difference still counts."""
    return tuples_as_lists({**ADDED_FIELDS, **d}) if isinstance(d, dict) else d


def _record_system(run_dir: Path, global_step: int | None, new: bool) -> None:
    """Record this process's CPU and library versions in ``system.json`` (a new run starts
    it afresh); warn when a resume runs on another stack than the run's last segment (it
    cannot then reproduce an uninterrupted run bit for bit)."""
    changed = record_system(run_dir, global_step, new=new)
    if changed:
        warnings.warn(f"resume: {run_dir} continues on another CPU or library versions than "
                      f"its last segment ({'; '.join(changed)}): the run stays valid, but it "
                      "will not equal an uninterrupted run bit for bit (system.json records "
                      "each segment)", RuntimeWarning, stacklevel=3)


ROW_VALUE_BYTES = 24
"""Room for one value of a metrics row (``repr`` of a float64 and a separator)."""


def check_disk(run: Run, run_dir: Path) -> None:
    """Refuse to start (or resume) a run whose checkpoints would not fit on the disk of
    ``run_dir``: the checkpoint as it will be at the end (its size now, serialised once,
    plus the metrics rows still to come, two tensors per parameter for an optimiser that
    has not stepped yet and D2's windows once it is full) twice (the previous one stays until the next has been
    written), the policy file and the rest of metrics.csv, less the checkpoint already
    there. Arrays an algorithm keeps on disk are checked by the algorithm when it
    allocates them (DDPG's replay)."""
    buf = io.BytesIO()
    torch.save(run.state_dict(), buf)
    left = max(run.cfg.num_iterations - run.update, 0)
    row = sum(len(c) + ROW_VALUE_BYTES for c in run.columns)
    ckpt = buf.tell() + left * row + sum(  # an optimiser holds no state before its first
        2 * p.numel() * p.element_size()      # step; then two per parameter (Adam) at most
        for o in vars(run.algo).values() if isinstance(o, torch.optim.Optimizer) and not o.state
        for g in o.param_groups for p in g["params"]) + sum(
        d.max_window_bytes() for d in vars(run.algo).values() if isinstance(d, D2Buffer))
    policy = sum(t.numel() * t.element_size() for t in _tensors(run.algo.policy_state()))
    old = (run_dir / CHECKPOINT).stat().st_size if (run_dir / CHECKPOINT).exists() else 0
    need = 2 * ckpt + policy + left * row - old
    free = shutil.disk_usage(run_dir).free
    if need > free:
        raise ValueError(f"out: {run_dir} is on a disk with {free} bytes free; the run's "
                         f"checkpoints (about {ckpt} bytes, two at a time while one is "
                         f"replaced), policy file and metrics need about {need}; accepted: a "
                         "run directory on a disk with room (free space, or fewer --seeds)")


def _tensors(state: Any) -> list[torch.Tensor]:
    """The tensors (and arrays, as tensors) of a nested dict."""
    if isinstance(state, dict):
        return [t for v in state.values() for t in _tensors(v)]
    if isinstance(state, np.ndarray):
        return [torch.from_numpy(state)]
    return [state] if isinstance(state, torch.Tensor) else []


def _check_env_state(envs: EnvSet, env_id: str) -> None:
    """The env state must be savable as data, or the first checkpoint would fail mid-run."""
    try:
        envs.get_state()
    except Exception as exc:
        raise ValueError(f"env_id: the state of {env_id!r} cannot be saved in a checkpoint "
                         f"({type(exc).__name__}: {exc}); accepted: MuJoCo envs, or envs "
                         "whose attributes are data (numbers, strings, arrays, plain "
                         "containers)") from None


def _train_grouped(cfg: RunConfig, run_dir: Path, quiet: bool, new: bool) -> Path:
    """``seed_groups > 1``: the groups train in processes of their own
    (``kspin/deep/seed_groups.py``); then the final evaluation of the merged policy."""
    if new:  # what a group would find wrong only after this run's config.json exists
        envs = EnvSet(cfg.env_id, cfg.seeds[:1], cfg.num_envs, cfg.resolved_max_episode_steps(),
                      cfg.env_kwargs)
        try:
            envs.reset_all()
            _check_env_state(envs, cfg.env_id)
        finally:
            envs.close()
        atomic_write_text(run_dir / CONFIG, cfg.to_json() + "\n")
    _record_system(run_dir, None, new=new)  # each group records its own in its directory
    train_grouped(cfg, run_dir, quiet)
    if not (run_dir / EVAL).exists():
        _evaluate_grouped(cfg, run_dir, quiet)
    return run_dir


def _evaluate_grouped(cfg: RunConfig, run_dir: Path, quiet: bool) -> None:
    """The final evaluation of a grouped run, every seed's policy read from its merged
    ``policy.pt``; each group's policy state lists its diverged seeds."""
    acts = [load_policy(run_dir, s).act for s in cfg.seeds]
    diverged: dict[str, Any] = {}
    for st in load_policy_file(run_dir / POLICY)["groups"]:
        diverged.update(st.get("diverged", {}))

    def act(raw_obs: np.ndarray) -> np.ndarray:  # [S, B, d] -> [S, B, a], one seed at a time
        return np.concatenate([a(raw_obs[i : i + 1]) for i, a in enumerate(acts)])

    write_evaluation(act, cfg, run_dir, algorithm_for(cfg.algo).policy_description, quiet,
                     diverged=diverged)
