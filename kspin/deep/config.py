"""The configuration every kspin.deep algorithm shares, and the H-term's settings.

An algorithm's config is a dataclass deriving from :class:`RunConfig` (the task, seeds,
run bookkeeping) and, where the algorithm carries the H-term, :class:`HTermConfig` (eq.
(17), buffer D2); it adds its own fields (for example ``PPOConfig`` in
``kspin/deep/algos/ppo.py``, ``DDPGConfig`` in ``kspin/deep/algos/ddpg.py``). Every field
has a docstring (the ``--help`` text and the table in ``docs/deep.md``) saying where its
default comes from. :meth:`RunConfig.validate` checks every field, the shared ones here and
the algorithm's own in its ``_validate_fields``, and raises one :class:`ValueError`
``"<field>: got <value>, accepted: <range>"`` before any work.

Presets (``--preset``) are per algorithm (``PRESETS`` of its config class): ``paper`` (the
paper's Tables 6 and 7, the default) and ``cleanrl`` (CleanRL's defaults where they differ).
"""

from __future__ import annotations

import ast
import dataclasses
import inspect
import json
import math
import os
from dataclasses import dataclass, field
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np

from kspin.deep.envs import check_env_id
from kspin.validation import invalid


# ---------------------------------------------------------------------------- value checks
def is_int(x: Any) -> bool:
    """An int that is not a bool."""
    return isinstance(x, int) and not isinstance(x, bool)


def is_num(x: Any) -> bool:
    """A finite int or float that is not a bool."""
    return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)


class FieldChecks:
    """What every config's field checks share: :meth:`need`."""

    def need(self, cond: bool, name: str, accepted: str) -> None:
        """Raise :func:`kspin.validation.invalid` for field ``name`` unless ``cond``."""
        if not cond:
            raise invalid(name, getattr(self, name), accepted)


@dataclass
class RunConfig(FieldChecks):
    """Settings of a run that do not depend on the algorithm.

    ``total_steps`` counts environment steps *per seed*. All seeds train in one process as
    one batched computation (networks stacked on a leading seed axis), each with its own
    environments, RNG streams and algorithm state.
    """

    algo: ClassVar[str] = ""
    """Name of the algorithm (``--algo``); set by each config class."""
    PRESETS: ClassVar[dict[str, dict[str, Any]]] = {"paper": {}}
    """Preset name -> field overrides; :attr:`DEFAULT_PRESET` (the class defaults) first."""
    DEFAULT_PRESET: ClassVar[str] = "paper"
    """The preset a config without ``--preset`` takes (the class defaults): ``paper`` where
    the paper gives the algorithm's settings."""
    SEED_GROUPS: ClassVar[bool] = True
    """Whether the algorithm's seeds may train in groups of processes (``seed_groups > 1``):
    false where its final evaluation needs every seed in one process."""
    BF16: ClassVar[bool] = False
    """Whether the algorithm's updates take ``precision = "bf16"``."""

    # --- task and seeds ---------------------------------------------------------------------
    env_id: str = "Hopper-v5"
    """Gymnasium id of any environment with a ``Box`` action space."""
    env_kwargs: dict[str, Any] = field(default_factory=dict)
    """Keyword arguments of ``gymnasium.make`` (``--env-kwargs KEY=VALUE ...``, values read as
    Python literals, ``true``/``false``/``none`` in any case as booleans and None, else as
    strings; as the SB3 zoo)."""
    seeds: tuple[int, ...] = (0,)
    """Run seeds (distinct, in [0, 2**31)). Seed i's result does not depend on the other seeds (to
    float32 round-off: a batched matmul may round differently for another batch size)."""
    total_steps: int = 1_000_000
    """Environment steps per seed; rounded down to whole iterations of the algorithm."""
    num_envs: int = 1
    """Environments per seed, stepped in lockstep (CleanRL default 1)."""
    max_episode_steps: int | None = None
    """Time limit; ``None`` takes ``gymnasium.spec(env_id).max_episode_steps`` (1000 for MuJoCo)."""

    # --- run bookkeeping --------------------------------------------------------------------
    eval_episodes: int = 10
    """Deterministic test episodes per seed at the end (paper: 100)."""
    gait_episodes: int = 3
    """Test episodes per seed (the first ones) recorded at the end and labelled with the
    gait classifier (:mod:`kspin.deep.gaits`; tasks with gait rules only); 0 = none."""
    checkpoint_every: int = 10
    """Write a checkpoint every N iterations (and always after the last); 0 = only at the end."""
    tensorboard: bool = False
    """Also write TensorBoard event files under ``RUN_DIR/tb``."""
    device: str = "cpu"
    """Torch device of the networks."""
    torch_threads: int = 1
    """Intra-op threads of the gradient updates (``torch.set_num_threads``); PPO's rollout and
    the final evaluation use 1, the off-policy algorithms run their whole iteration with it
    (their action forwards are too small to be split either way). 0 = the CPUs this process
    may use (filled in by :meth:`resolved`; a resumed run keeps the recorded count). 2
    threads gave the same parameters as 1 (within 1e-6) in the tests here, but reductions
    may round differently with other counts or machines; measure with
    ``benchmarks/time_update_phases.py``."""
    seed_groups: int = 1
    """Train the seeds in this many groups at once, each group a process of its own with
    ``torch_threads // seed_groups`` update threads (at least 1), so that while one group
    rolls out, another updates on another core (``kspin/deep/seed_groups.py``). 1 = every
    seed in this process. A seed's result equals its result in one process up to float32
    round-off (a batched matmul may round differently for another batch size)."""
    precision: str = "fp32"
    """Matmuls of the gradient updates: ``fp32``, or ``bf16`` (the hidden layers' matmuls in
    bfloat16, for CPUs with AVX512-BF16 or AMX; the output layers, losses, gradients'
    accumulation and Adam stay float32; the forwards that pick actions stay float32)."""
    out: str | None = None
    """Run directory; ``None`` -> ``runs/<env>-<algo>-lam<lam>-k<k>``."""
    quiet: bool = False
    """No progress bar."""

    # ------------------------------------------------------------------------------ derived
    @property
    def iteration_steps(self) -> int:
        """Environment steps per seed of one iteration (one metrics row)."""
        raise NotImplementedError

    @property
    def num_iterations(self) -> int:
        """Iterations of the run: ``total_steps // iteration_steps``."""
        return self.total_steps // self.iteration_steps

    @property
    def run_steps(self) -> int:
        """Env steps per seed the run takes: whole iterations, at most ``total_steps``."""
        return self.num_iterations * self.iteration_steps

    @property
    def resolved_torch_threads(self) -> int:
        """``torch_threads``, with 0 replaced by the number of CPUs this process may use."""
        return self.torch_threads if self.torch_threads > 0 else available_cpus()

    def resolved_max_episode_steps(self) -> int:
        """Time limit in steps (from the env spec when not set)."""
        if self.max_episode_steps is not None:
            return self.max_episode_steps
        spec = gym.spec(check_env_id(self.env_id))
        if spec.max_episode_steps is None:
            raise ValueError(
                f"max_episode_steps: env {self.env_id!r} has no time limit in its spec; "
                "accepted: an int >= 1 (pass max_episode_steps)"
            )
        return int(spec.max_episode_steps)

    def default_out(self) -> str:
        """The run directory used when ``out`` is None: ``runs/<env>-<algo>`` (with
        ``-lam<lam>-k<k>`` for an algorithm carrying the H-term)."""
        name = f"{self.env_id}-{self.algo}"
        if isinstance(self, HTermConfig):
            name += f"-lam{self.lam:g}-k{self.k}"
        return os.path.join("runs", name)

    # ------------------------------------------------------------------------------ checks
    def validate(self, env: bool = True) -> RunConfig:
        """Check every field; raise ``ValueError`` naming the field and its accepted range.

        Types of the boolean flags first, then the numbers (cheap: the shared ones, then the
        algorithm's ``_validate_fields``), then the environment: that ``env_id`` is
        registered, that ``gymnasium.make(env_id, **env_kwargs)`` builds it and runs a step,
        and the algorithm's ``_validate_env`` on its spaces. ``env=False`` stops before
        building the env (checking only that ``env_id`` is registered): the checks of a
        config read back from a run directory. Returns ``self``.
        """
        for f in dataclasses.fields(self):
            if f.type in (bool, "bool"):
                self.need(isinstance(getattr(self, f.name), bool), f.name, "True or False")
        self.need(self.out is None or (isinstance(self.out, str) and len(self.out) > 0), "out",
                  "None or a non-empty directory path")
        self.need(isinstance(self.seeds, tuple) and len(self.seeds) >= 1, "seeds",
                  "a non-empty tuple of distinct ints >= 0")
        self.need(all(is_int(s) and 0 <= s < 2**31 for s in self.seeds), "seeds",
                  "ints in [0, 2**31)")
        self.need(len(set(self.seeds)) == len(self.seeds), "seeds", "distinct ints (no repeats)")
        self.need(is_int(self.num_envs) and self.num_envs >= 1, "num_envs", "an int >= 1")
        self.need(self.max_episode_steps is None
                  or (is_int(self.max_episode_steps) and self.max_episode_steps >= 1),
                  "max_episode_steps", "None or an int >= 1")
        self.need(is_int(self.eval_episodes) and self.eval_episodes >= 0, "eval_episodes",
                  "an int >= 0")
        self.need(is_int(self.gait_episodes) and self.gait_episodes >= 0, "gait_episodes",
                  "an int >= 0 (0 = no gait labels)")
        self.need(is_int(self.checkpoint_every) and self.checkpoint_every >= 0,
                  "checkpoint_every", "an int >= 0 (0 = only at the end)")
        self.need(is_int(self.torch_threads) and self.torch_threads >= 0, "torch_threads",
                  "an int >= 0 (0 = all CPUs this process may use)")
        self.need(isinstance(self.device, str) and (not env or _device_ok(self.device)),
                  "device", "a torch device string that exists here, e.g. 'cpu', 'cuda' or "
                  "'cuda:0'")  # (env=False: a run read back may have trained elsewhere)
        self.need(is_int(self.seed_groups) and 1 <= self.seed_groups <= max(1, len(self.seeds)),
                  "seed_groups", f"an int in [1, number of seeds = {len(self.seeds)}]")
        if self.seed_groups != 1:
            self.need(self.SEED_GROUPS, "seed_groups", f"1 for --algo {self.algo} (its final "
                      "evaluation needs every seed in one process)")
        self.need(self.precision in PRECISIONS, "precision", f"one of {list(PRECISIONS)}")
        if self.precision == "bf16":
            self.need(self.BF16, "precision", f"'fp32' for --algo {self.algo} (bf16 is an "
                      "option of the PPO, DDPG and SAC updates)")
            why = bf16_unsupported(self.device) if env else ""
            if why:
                raise invalid("precision", self.precision, f"'fp32' on this machine ({why})")
        self.need(isinstance(self.env_kwargs, dict)
                  and all(isinstance(k, str) and k.isidentifier() for k in self.env_kwargs)
                  and _json_plain(self.env_kwargs), "env_kwargs",
                  "a dict of keyword names to JSON values (numbers, strings, booleans, None, "
                  "lists, dicts)")
        make_only = sorted(set(self.env_kwargs) & set(MAKE_ONLY_KWARGS))
        if make_only:
            key = make_only[0]
            raise invalid(f"env_kwargs.{key}", self.env_kwargs[key], MAKE_ONLY_KWARGS[key])
        spelled = sorted(k for k, v in self.env_kwargs.items()
                         if isinstance(v, str) and v.strip().lower() in ("true", "false"))
        if spelled:
            key = spelled[0]
            raise invalid(f"env_kwargs.{key}", self.env_kwargs[key], "a Python bool (True, "
                          "False), not its spelling as a string (the command line's "
                          "--env-kwargs reads the spelling; a dict given to the config is "
                          "used as it is, and any non-empty string counts as true)")
        if isinstance(self, D2Config):  # every H-term or D2 config, without it asking
            self._validate_d2()         # (first: an algorithm's checks may use lam and k)
        self._validate_fields()
        self.need(not is_int(self.total_steps) or self.total_steps <= MAX_TOTAL_STEPS,
                  "total_steps", f"an int <= {MAX_TOTAL_STEPS:_} (environment steps per seed)")
        if not env:
            check_env_id(self.env_id)
            return self

        self.need(isinstance(self.env_id, str) and len(self.env_id) > 0, "env_id",
                  "a registered Gymnasium id such as 'Hopper-v5'")
        if ":" in self.env_id:  # gymnasium would import the module before the lookup
            check_env_id(self.env_id)
        try:
            gym.spec(self.env_id)
        except gym.error.Error as exc:
            raise invalid("env_id", self.env_id,
                            f"a registered Gymnasium id such as 'Hopper-v5' ({exc})") from None
        try:
            env = gym.make(self.env_id, disable_env_checker=True, **self.env_kwargs)
        except TypeError as exc:  # an unknown keyword of the env's constructor
            raise invalid("env_kwargs", self.env_kwargs,
                            f"keywords that {self.env_id!r} takes ({exc})") from None
        except Exception as exc:  # missing extras (Box2D, Atari ...), bad kwarg values, ...
            raise ValueError(
                f"env_id: {self.env_id!r} is registered but could not be created "
                f"({type(exc).__name__}: {exc}); accepted: an env that gymnasium.make builds "
                "here"
            ) from None
        try:
            act_space, obs_space = env.action_space, env.observation_space
            self._try_a_step(env)
        finally:
            env.close()
        self._validate_env(obs_space, act_space)
        if isinstance(self, D2Config):
            self._validate_k_fits()
        return self

    def _try_a_step(self, env: gym.Env) -> None:
        """A reset and one step with a fixed action, so that values the env accepts at
        construction but cannot run with (``healthy_reward="abc"``) are refused before the
        run directory is written, not by a traceback mid-run."""
        space = env.action_space
        if isinstance(space, gym.spaces.Box):
            low = np.where(np.isfinite(space.low), space.low, -1.0)
            high = np.where(np.isfinite(space.high), space.high, 1.0)
            action: Any = ((low + high) / 2).astype(space.dtype)
        elif isinstance(space, gym.spaces.Discrete):
            action = int(space.start)
        else:
            return  # refused by _validate_env
        try:
            env.reset(seed=0)
            _, reward, *_ = env.step(action)
            float(reward)
        except Exception as exc:
            name = "env_kwargs" if self.env_kwargs else "env_id"
            raise invalid(name, self.env_kwargs if self.env_kwargs else self.env_id,
                          f"an env that runs: {self.env_id!r} was built but a reset and one "
                          f"step failed ({type(exc).__name__}: {exc})") from None

    def _validate_fields(self) -> None:
        """The algorithm's own field checks (called by :meth:`validate`)."""

    def _validate_learner(self) -> None:
        """Checks of the fields every algorithm here has, under its own defaults:
        ``learning_rate``, ``adam_eps``, ``gamma``, ``hidden_sizes``, ``activation``."""
        need = self.need
        need(is_num(self.learning_rate) and self.learning_rate > 0,  # type: ignore[attr-defined]
             "learning_rate", "a float > 0")
        need(is_num(self.adam_eps) and self.adam_eps > 0,  # type: ignore[attr-defined]
             "adam_eps", "a float > 0")
        need(is_num(self.gamma) and 0 < self.gamma <= 1,  # type: ignore[attr-defined]
             "gamma", "a float in (0, 1]")
        hidden = self.hidden_sizes  # type: ignore[attr-defined]
        need(isinstance(hidden, tuple) and len(hidden) >= 1
             and all(is_int(h) and h >= 1 for h in hidden), "hidden_sizes",
             "a non-empty tuple of ints >= 1")
        need(self.activation in ("tanh", "relu"),  # type: ignore[attr-defined]
             "activation", "'tanh' or 'relu'")

    def _validate_env(self, obs_space: gym.Space, act_space: gym.Space) -> None:
        """Check the env's spaces; the default wants a flat ``Box`` for both."""
        if not isinstance(act_space, gym.spaces.Box):
            raise ValueError(
                f"env_id: {self.env_id!r} has action space {act_space}, accepted: an env "
                "with a continuous gymnasium.spaces.Box action space"
            )
        if not (isinstance(obs_space, gym.spaces.Box) and len(obs_space.shape) == 1):
            raise ValueError(
                f"env_id: {self.env_id!r} has observation space {obs_space}, accepted: an "
                "env with a flat (1-D) gymnasium.spaces.Box observation space"
            )

    # ------------------------------------------------------------------------------ dicts
    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict of all fields (tuples as lists, at any depth) and ``algo``."""
        d = {k: tuples_as_lists(v) for k, v in dataclasses.asdict(self).items()}
        d["algo"] = self.algo
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> RunConfig:
        """Inverse of :meth:`to_dict`; unknown keys are an error (``algo`` must match)."""
        d = dict(d)
        algo = d.pop("algo", cls.algo)
        if algo != cls.algo:
            raise invalid("algo", algo, f"{cls.algo!r} for {cls.__name__}")
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = set(d) - names
        if unknown:
            raise ValueError(f"config: got unknown fields {sorted(unknown)}, accepted: "
                             f"{sorted(names)}")
        tuple_fields = {f.name for f in dataclasses.fields(cls)
                        if "tuple" in str(f.type)}
        for key in tuple_fields:  # JSON lists -> tuples; anything else is left for validate()
            if isinstance(d.get(key), list):  # to reject by name
                d[key] = tuple(d[key])
        return cls(**d)

    def _resolved_fields(self) -> dict[str, Any]:
        """Field -> the value the run uses, for every field whose value means "derived"."""
        out = {"max_episode_steps": self.resolved_max_episode_steps(),
               "torch_threads": self.resolved_torch_threads}
        if isinstance(self, HTermConfig):
            out.update(self._hterm_resolved_fields())
        return out

    def resolved(self, out: str) -> RunConfig:
        """A copy with every value that means "derived" (``None``, ``torch_threads=0``)
        replaced by the value the run uses, and ``out`` the run directory.

        The run behaves the same. A resumed run keeps these values, the thread count
        included. This is what a run writes to ``config.json``. Call on a validated config.
        """
        return dataclasses.replace(self, **self._resolved_fields(), out=out)

    @classmethod
    def preset(cls, name: str | None = None, **overrides: Any) -> RunConfig:
        """A config from one of the class's named presets (``None``: the default) plus
        overrides."""
        name = cls.DEFAULT_PRESET if name is None else name
        if name not in cls.PRESETS:
            raise invalid("preset", name, f"one of {sorted(cls.PRESETS)}")
        return cls(**{**cls.PRESETS[name], **overrides})

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), indent=2, sort_keys=True)


@dataclass
class D2Config(FieldChecks):
    """Buffer D2 of K-step windows (Sec. 4.1; Alg. 1 lines 7-9, Alg. 3 line 6): the windows
    the H-term reads. Mixed into every config whose algorithm fills a D2 (the H-term's, and
    DHN, whose whole loss is H): :meth:`RunConfig.validate` checks these fields, and ``k``
    against the episode time limit, for every such config."""

    k: int = 16
    """Window length K (Tables 6, 7: 16); at most the episode time limit."""
    d2_capacity: int = 1000
    """Windows held by each seed's D2 (Sec. 5.5: 1000); oldest evicted first."""
    keep_fraction: float = 0.8
    """Fraction of each episode's T-K+1 windows kept, best by cumulative reward (Sec. 4.1,
    App. I.1)."""

    def _validate_d2(self) -> None:
        need = self.need
        need(is_int(self.k) and self.k >= 1, "k", "an int >= 1")
        need(is_int(self.d2_capacity) and self.d2_capacity >= 1, "d2_capacity", "an int >= 1")
        need(is_num(self.keep_fraction) and 0 < self.keep_fraction <= 1, "keep_fraction",
             "a float in (0, 1]")

    def _validate_k_fits(self) -> None:
        """``k`` at most the episode time limit (after the env checks)."""
        t_max = self.resolved_max_episode_steps()  # type: ignore[attr-defined]
        if self.k > t_max:
            raise ValueError(
                f"k: got {self.k}, accepted: an int in [1, {t_max}] (an episode of "
                f"{self.env_id} lasts at most {t_max} steps, a window cannot be longer)"  # type: ignore[attr-defined]
            )


@dataclass
class HTermConfig(D2Config):
    """The H-term (Sec. 4.1-4.2, eq. (17); Alg. 1 line 15, Alg. 2 line 14) on D2's windows.

    Mixed into the config of every algorithm that carries the H-term; ``lam = 0`` is the
    plain algorithm exactly (D2 is filled for the H value metric, never sampled).
    :meth:`RunConfig.validate` checks these fields (and ``k`` against the time limit) and
    :meth:`RunConfig.resolved` fills in B' and the H discount for every such config: an
    algorithm adds only its own checks.
    """

    lam: float = 0.125
    """H-term temperature lambda (Tables 6, 7: 2^-3). 0 is the plain algorithm."""
    windows_per_minibatch: int | None = None
    """B', windows per minibatch; ``None`` -> max(1, samples per minibatch // k)."""
    h_gamma: float | None = None
    """Discount inside the H-term; ``None`` uses ``gamma`` (paper). Authors' code: 0.8."""
    h_reward_norm: str = "none"
    """Rewards of the H-term: ``none`` (raw, the paper), ``minmax`` (per-step rewards min-max
    scaled to [0, 1] over D2, the authors' code) or, where the algorithm normalises rewards,
    ``scaled`` (the rewards the learner sees: divided by the reward normaliser's current
    scale and clipped like them)."""

    H_REWARD_NORMS: ClassVar[tuple[str, ...]] = ("none", "minmax")
    """The ``h_reward_norm`` values this algorithm accepts."""

    @property
    def h_minibatch_samples(self) -> int:
        """Samples of one minibatch of the base algorithm (B' is derived from it)."""
        raise NotImplementedError

    @property
    def resolved_windows_per_minibatch(self) -> int:
        """B' (default ``max(1, samples per minibatch // k)``)."""
        if self.windows_per_minibatch is not None:
            return self.windows_per_minibatch
        return max(1, self.h_minibatch_samples // self.k)

    @property
    def resolved_h_gamma(self) -> float:
        """Discount used inside the H-term."""
        return self.gamma if self.h_gamma is None else self.h_gamma  # type: ignore[attr-defined]

    def _validate_d2(self) -> None:
        """The H-term's fields, ``lam`` first (an algorithm's checks may use it), then D2's."""
        need = self.need
        need(is_num(self.lam) and self.lam >= 0, "lam", "a float >= 0 (0 = the plain algorithm)")
        super()._validate_d2()
        need(self.windows_per_minibatch is None
             or (is_int(self.windows_per_minibatch) and self.windows_per_minibatch >= 1),
             "windows_per_minibatch", "None or an int >= 1")
        need(self.h_gamma is None or (is_num(self.h_gamma) and 0 < self.h_gamma <= 1),
             "h_gamma", "None or a float in (0, 1]")
        need(self.h_reward_norm in self.H_REWARD_NORMS, "h_reward_norm",
             " or ".join(repr(x) for x in self.H_REWARD_NORMS))

    def _hterm_resolved_fields(self) -> dict[str, Any]:
        return {"windows_per_minibatch": self.resolved_windows_per_minibatch,
                "h_gamma": self.resolved_h_gamma}


MAX_TOTAL_STEPS = 10**12
"""Largest ``total_steps``: a trillion env steps per seed, far past any run (a mistyped
``1e20`` is refused instead of accepted)."""

MAKE_ONLY_KWARGS: dict[str, str] = {
    "max_episode_steps": "no such key: the time limit is max_episode_steps "
                         "(--max-episode-steps; gymnasium.make's own wrapper is not kept)",
    "autoreset": "no such key: the envs are reset by kspin itself",
    "disable_env_checker": "no such key: kspin creates its envs without the checker",
    "apply_api_compatibility": "no such key: Gymnasium 1.x envs only",
}
"""Arguments of ``gymnasium.make`` itself, not of the env: kspin builds each env and keeps
its unwrapped core, so such a key would have no effect; each is refused with what to do."""

ADDED_FIELDS: dict[str, Any] = {"seed_groups": 1, "precision": "fp32", "gait_episodes": 3,
                                "env_kwargs": {}}
"""Fields added after runs were written (config.json, checkpoints, archives), with the value
a config without them means: a run written before them resumes and pools with newer ones.
(``gait_episodes``: runs finished before the final evaluation labelled gaits were labelled
afterwards by ``python -m kspin.deep.gaits`` with 3 episodes per seed.)"""

PRECISIONS = ("fp32", "bf16")
"""Accepted values of ``precision``."""


def bf16_unsupported(device: str) -> str:
    """Why bfloat16 matmuls would not run natively on ``device`` here ("" if they would)."""
    import torch

    if device.startswith("cuda"):
        index = torch.device(device).index
        with torch.cuda.device(index if index is not None else torch.cuda.current_device()):
            ok = torch.cuda.is_bf16_supported()
        return "" if ok else f"{device} has no bfloat16 support"
    cpu = torch.cpu
    avx = getattr(cpu, "_is_avx512_bf16_supported", lambda: False)()
    amx = getattr(cpu, "_is_amx_tile_supported", lambda: False)()
    if avx or amx:
        return ""
    return ("this CPU has neither AVX512-BF16 nor AMX: bfloat16 matmuls would be emulated, "
            "slower than float32")


def available_cpus() -> int:
    """CPUs this process may run on (its affinity mask where the OS has one)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


def tuples_as_lists(x: Any) -> Any:
    """``x`` with every tuple, at any depth (``env_kwargs``' ranges too), as a list: what
    the config becomes in config.json, so a checkpoint's copy compares equal to it."""
    if isinstance(x, tuple | list):
        return [tuples_as_lists(v) for v in x]
    if isinstance(x, dict):
        return {k: tuples_as_lists(v) for k, v in x.items()}
    return x


def _json_plain(x: Any) -> bool:
    if x is None or isinstance(x, (bool, str)) or (isinstance(x, (int, float)) and is_num(x)):
        return True
    if isinstance(x, (list, tuple)):
        return all(_json_plain(v) for v in x)
    if isinstance(x, dict):
        return all(isinstance(k, str) and _json_plain(v) for k, v in x.items())
    return False


def _device_ok(device: str) -> bool:
    import torch

    try:
        dev = torch.device(device)
    except (RuntimeError, ValueError):
        return False
    if dev.type == "cuda":
        n = torch.cuda.device_count() if torch.cuda.is_available() else 0
        return n > 0 and (dev.index is None or dev.index < n)
    return dev.type == "cpu"


def field_docs(cls: type) -> dict[str, str]:
    """Field name -> its docstring (the string literal under it), over ``cls``'s MRO."""
    docs: dict[str, str] = {}
    for klass in reversed(cls.__mro__):
        if klass is object or not dataclasses.is_dataclass(klass):
            continue
        try:
            tree = ast.parse(inspect.getsource(klass))
        except (OSError, TypeError):
            continue
        body = tree.body[0].body  # type: ignore[attr-defined]
        for node, nxt in zip(body, body[1:], strict=False):
            if (
                isinstance(node, ast.AnnAssign)
                and isinstance(node.target, ast.Name)
                and isinstance(nxt, ast.Expr)
                and isinstance(nxt.value, ast.Constant)
                and isinstance(nxt.value.value, str)
            ):
                docs[node.target.id] = nxt.value.value
    return docs
