"""Command line of ``python -m kspin.deep.train``: ``--algo`` picks the algorithm, whose
config fields are the flags (``field_name`` -> ``--field-name``; ``env_id`` is ``--env``).

``--help`` lists every algorithm's flags with that algorithm's defaults; ``--algo NAME
--help`` only NAME's.
"""

from __future__ import annotations

import argparse
import ast
import dataclasses
import json
import sys
import types
import typing
from pathlib import Path
from typing import Any

from kspin.deep.checkpoint import EVAL
from kspin.deep.config import RunConfig, field_docs
from kspin.deep.registry import algo_names, algorithm_for, resolve_algo
from kspin.deep.run import train

# flag name -> config field, where they differ
_RENAMED = {"env": "env_id"}


def _flag(field_name: str) -> str:
    for flag, name in _RENAMED.items():
        if name == field_name:
            return "--" + flag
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


_WORDS = {"true": True, "false": False, "none": None, "null": None}


def parse_key_value(text: str) -> tuple[str, Any]:
    """``KEY=VALUE`` -> (key, value): the value read as a Python literal (``0.5``, ``True``,
    ``None``, ``'x'``, ``[1, 2]``), ``true`` / ``false`` / ``none`` in any case as the
    booleans and None (``is_slippery=false``), else kept as a string (as the SB3 zoo's
    ``--env-kwargs``)."""
    key, sep, raw = text.partition("=")
    if not sep or not key.isidentifier():
        raise argparse.ArgumentTypeError(
            f"env_kwargs: got {text!r}, accepted: KEY=VALUE with KEY a keyword name")
    if raw.lower() in _WORDS:
        return key, _WORDS[raw.lower()]
    try:
        value = ast.literal_eval(raw)
    except (ValueError, SyntaxError):
        value = raw
    return key, value


def _first_line(doc: str | None) -> str:
    lines = (doc or "").strip().splitlines()
    return lines[0] if lines else ""


def build_parser(algo: str = "ppo") -> argparse.ArgumentParser:
    """The parser of ``--algo algo``: the shared flags and that algorithm's own."""
    cfg_cls, overrides = resolve_algo(algo)
    algo_cls = algorithm_for(cfg_cls.algo)
    p = argparse.ArgumentParser(
        prog="python -m kspin.deep.train",
        description=f"--algo {algo}: {_first_line(algo_cls.__doc__ or cfg_cls.__doc__)} "
        "All seeds train as one batched computation. Unset flags take the preset's value "
        f"(default preset: {cfg_cls.DEFAULT_PRESET}).",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    # SUPPRESS: an unset flag leaves no attribute, so --resume can tell it was not given
    p.add_argument("--algo", choices=algo_names(), default=argparse.SUPPRESS,
                   help="the algorithm (default: ppo); `--algo NAME --help` lists its flags")
    p.add_argument("--preset", choices=sorted(cfg_cls.PRESETS), default=argparse.SUPPRESS,
                   help=f"base set of hyperparameters of {algo} (default: "
                        f"{cfg_cls.DEFAULT_PRESET})")
    p.add_argument("--resume", metavar="RUN_DIR", default=None,
                   help="continue the run in RUN_DIR from its last checkpoint "
                   "(takes its config.json; no other config flags allowed)")
    hints = typing.get_type_hints(cfg_cls)
    defaults = cfg_cls(**overrides)
    docs = field_docs(cfg_cls)
    for f in dataclasses.fields(cfg_cls):
        tp, optional = _base_type(hints[f.name])
        default = getattr(defaults, f.name)
        help_text = (f"{docs.get(f.name, '')} [field {f.name}; {cfg_cls.DEFAULT_PRESET} "
                     f"preset: {default!r}]".replace("%", "%%"))
        flag = _flag(f.name)
        if f.name == "env_kwargs":
            p.add_argument(flag, dest=f.name, type=parse_key_value, nargs="+",
                           metavar="KEY=VALUE", default=argparse.SUPPRESS, help=help_text)
        elif tp is bool:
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


def config_from_args(args: argparse.Namespace) -> tuple[RunConfig, dict[str, Any]]:
    """(config, the fields the user set explicitly)."""
    cfg_cls, overrides = resolve_algo(getattr(args, "algo", "ppo"))
    given = {}
    for f in dataclasses.fields(cfg_cls):
        if not hasattr(args, f.name):
            continue
        v = getattr(args, f.name)
        if f.name == "env_kwargs":
            v = dict(v)
        elif isinstance(v, list):
            v = tuple(v)
        given[f.name] = v
    preset = getattr(args, "preset", None)
    return cfg_cls.preset(preset, **{**overrides, **given}), given


def algo_flag(argv: list[str]) -> str | None:
    """The value of ``--algo`` in a kspin-train command line, or None where it has none."""
    pre = argparse.ArgumentParser(add_help=False)
    pre.add_argument("--algo", default=None)
    known, _ = pre.parse_known_args(argv)
    return known.algo


def main(argv: list[str] | None = None) -> int:
    """Entry point; returns the exit status (2 with a one-line message on bad input; 3 when
    the run finished but seeds of it diverged, docs/deep.md)."""
    argv = list(sys.argv[1:] if argv is None else argv)
    algo = algo_flag(argv)
    if algo is not None and algo not in algo_names():
        print(f"error: algo: got {algo!r}, accepted: one of {algo_names()}", file=sys.stderr)
        return 2
    if algo is None and any(a in ("-h", "--help") for a in argv):
        for name in algo_names():  # every algorithm's flags, with its own defaults
            print(f"{'=' * 30} --algo {name} {'=' * 30}")
            print(build_parser(name).format_help())
        return 0
    parser = build_parser(algo or "ppo")
    args = parser.parse_args(argv)
    try:
        if args.resume is not None:
            _, given = config_from_args(args)
            extra = sorted(set(given) - {"quiet"})
            extra += [f"--{k}" for k in ("preset", "algo") if hasattr(args, k)]
            if extra:
                raise ValueError(f"resume: got config flags {extra} with --resume, accepted: "
                                 "only --quiet (the run's config.json is used)")
            run_dir = train(resume=args.resume, quiet=getattr(args, "quiet", None))
        else:
            cfg, _ = config_from_args(args)
            run_dir = train(cfg)
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(f"run directory: {run_dir}")
    diverged = _diverged_seeds(run_dir)
    if diverged:  # finished, and the warnings said why; the status says it to scripts
        print(f"error: seeds {diverged} diverged (their training stopped; eval.json records "
              "them): exit status 3", file=sys.stderr)
        return 3
    return 0


def _diverged_seeds(run_dir: Path) -> list[int]:
    """The seeds a finished run's eval.json records as diverged."""
    ev = Path(run_dir) / EVAL
    return list(json.loads(ev.read_text()).get("diverged_seeds", [])) if ev.exists() else []
