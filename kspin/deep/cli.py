"""Command line of ``python -m kspin.deep.train`` (flags mirror :class:`PPOConfig`)."""

from __future__ import annotations

import argparse
import dataclasses
import sys
import types
import typing
from typing import Any

from kspin.deep.config import FIELD_DOCS, PRESETS, PPOConfig

# flag name (the contract first) -> config field
_CONTRACT = {"env": "env_id", "lam": "lam", "k": "k", "seeds": "seeds",
             "total_steps": "total_steps", "eval_episodes": "eval_episodes", "out": "out"}


def _flag(field_name: str) -> str:
    for flag, name in _CONTRACT.items():
        if name == field_name:
            return "--" + flag.replace("_", "-")
    return "--" + field_name.replace("_", "-")


def _base_type(tp: Any) -> tuple[Any, bool]:
    """(element type, optional) of a field annotation."""
    origin = typing.get_origin(tp)
    if origin in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        return args[0], True
    return tp, False


def _optional(tp: Any) -> Any:
    def conv(text: str) -> Any:
        return None if text.lower() == "none" else tp(text)

    conv.__name__ = tp.__name__
    return conv


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m kspin.deep.train",
        description="PPO and PPO+H (the K-spin Hamiltonian H-term, Alg. 1 of the paper) on a "
        "Gymnasium env with a Box action space; all seeds train as one batched computation. "
        "Unset flags take the preset's value (default preset: paper, Table 6).",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    # SUPPRESS: an unset flag leaves no attribute, so --resume can tell it was not given
    p.add_argument("--algo", choices=["ppo"], default=argparse.SUPPRESS,
                   help="base algorithm (PPO + GAE); --lam 0 is plain PPO, --lam > 0 PPO+H "
                   "(default: ppo)")
    p.add_argument("--preset", choices=sorted(PRESETS), default=argparse.SUPPRESS,
                   help="base set of hyperparameters: paper (Table 6) or cleanrl "
                   "(default: paper)")
    p.add_argument("--resume", metavar="RUN_DIR", default=None,
                   help="continue the run in RUN_DIR from its last checkpoint "
                   "(takes its config.json; no other config flags allowed)")
    hints = typing.get_type_hints(PPOConfig)
    defaults = PPOConfig()
    for f in dataclasses.fields(PPOConfig):
        tp, optional = _base_type(hints[f.name])
        doc = FIELD_DOCS.get(f.name, "")
        default = getattr(defaults, f.name)
        help_text = f"{doc} [field {f.name}; paper preset: {default!r}]".replace("%", "%%")
        flag = _flag(f.name)
        if tp is bool:
            p.add_argument(flag, dest=f.name, action=argparse.BooleanOptionalAction,
                           default=argparse.SUPPRESS, help=help_text)
        elif typing.get_origin(tp) is tuple:
            elem = typing.get_args(tp)[0]
            p.add_argument(flag, dest=f.name, type=elem, nargs="+",
                           default=argparse.SUPPRESS, help=help_text)
        else:
            conv = _optional(tp) if optional else tp
            p.add_argument(flag, dest=f.name, type=conv, default=argparse.SUPPRESS,
                           help=help_text + (" ('none' for None)" if optional else ""))
    return p


def config_from_args(args: argparse.Namespace) -> tuple[PPOConfig, dict[str, Any]]:
    """(config, the fields the user set explicitly)."""
    given = {}
    for f in dataclasses.fields(PPOConfig):
        if not hasattr(args, f.name):
            continue
        v = getattr(args, f.name)
        if isinstance(v, list):
            v = tuple(v)
        given[f.name] = v
    return PPOConfig.preset(getattr(args, "preset", "paper"), **given), given


def main(argv: list[str] | None = None) -> int:
    """Entry point; returns the exit status (2 with a one-line message on bad input)."""
    from kspin.deep.trainer import train

    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        if args.resume is not None:
            _, given = config_from_args(args)
            extra = sorted(set(given) - {"quiet"})
            extra += [f"--{k}" for k in ("preset", "algo") if hasattr(args, k)]
            if extra:
                raise ValueError(f"resume: config flags {extra} given with --resume; accepted: "
                                 "only --quiet (the run's config.json is used)")
            run_dir = train(resume=args.resume, quiet=getattr(args, "quiet", None))
        else:
            cfg, _ = config_from_args(args)
            run_dir = train(cfg)
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(f"run directory: {run_dir}")
    return 0
