"""Every training command that README.md and docs/ show still parses and validates: each
``python -m kspin.deep.train ...`` line (continuations joined) is read by kspin-train's own
parser and its config validated (without making the env or training; placeholders such as
``...``, ``--resume`` and ``--help`` lines are skipped). A renamed flag, a removed algorithm
or a value the config now refuses fails here, naming the file and line."""

from __future__ import annotations

import re
import shlex
from pathlib import Path

import pytest

from kspin.deep.cli import algo_flag, build_parser, config_from_args

ROOT = Path(__file__).resolve().parents[1]
DOCS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md")),
        *sorted((ROOT / "benchmarks").rglob("README.md"))]
START = re.compile(r"(?:^|`|\$ )\s*(python -m kspin\.deep\.train|kspin-train) ")


def documented_commands() -> list[tuple[str, str]]:
    """``(where, command)`` for every training command in the docs."""
    out = []
    for path in DOCS:
        lines = path.read_text().splitlines()
        i = 0
        while i < len(lines):
            m = START.search(lines[i])
            if not m:
                i += 1
                continue
            where = f"{path.relative_to(ROOT)}:{i + 1}"
            cmd = lines[i][m.start(1):]
            while cmd.rstrip().endswith("\\") and i + 1 < len(lines):
                i += 1
                cmd = cmd.rstrip()[:-1] + " " + lines[i].strip()
            cmd = cmd.split("`", 1)[0].split(" #", 1)[0].strip()
            out.append((where, cmd))
            i += 1
    return out


def _checkable(cmd: str) -> bool:
    return not any(x in cmd for x in ("...", "<", "--resume", "--help", "RUN_DIR", "$"))


COMMANDS = [c for c in documented_commands() if _checkable(c[1])]


def test_the_docs_show_training_commands() -> None:
    assert len(COMMANDS) >= 20
    algos = {algo_flag(shlex.split(c)) or "ppo" for _, c in COMMANDS}
    assert {"ppo", "ddpg", "ddpg-per", "sac", "dqn", "dhn"} <= algos


@pytest.mark.parametrize(("where", "cmd"), COMMANDS, ids=[w for w, _ in COMMANDS])
def test_a_documented_training_command_parses_and_validates(where: str, cmd: str) -> None:
    argv = shlex.split(cmd)
    argv = argv[3:] if argv[0] == "python" else argv[1:]
    parser = build_parser(algo_flag(argv) or "ppo")
    try:
        args = parser.parse_args(argv)
    except SystemExit:
        pytest.fail(f"{where}: kspin-train refuses its flags: {cmd}")
    cfg, _ = config_from_args(args)
    try:
        cfg.validate(env=False)
    except ValueError as exc:
        pytest.fail(f"{where}: {exc}: {cmd}")


SWEEP = re.compile(r"(?:kspin-sweep|python -m kspin\.deep\.sweep) ((?:examples|benchmarks)/\S+\.toml)")


def documented_specs() -> list[tuple[str, str]]:
    """``(where, spec)`` for every sweep spec of the repository that README.md or docs/ run."""
    out = {}
    for path in DOCS:
        for i, line in enumerate(path.read_text().splitlines()):
            for m in SWEEP.finditer(line):
                out.setdefault(m.group(1), f"{path.relative_to(ROOT)}:{i + 1}")
    return [(w, s) for s, w in sorted(out.items())]


SPECS = documented_specs()


@pytest.mark.parametrize(("where", "spec"), SPECS, ids=[s for _, s in SPECS])
def test_a_documented_sweep_spec_parses(where: str, spec: str) -> None:
    """The spec exists and every point's config validates (kspin.deep.sweep_spec)."""
    from kspin.deep.sweep_spec import parse_spec

    assert (ROOT / spec).is_file(), f"{where}: {spec} does not exist"
    assert parse_spec(ROOT / spec).points, f"{where}: {spec} has no points"


def test_the_readme_sweep_is_documented() -> None:
    assert "examples/sweep_hopper.toml" in {s for _, s in SPECS}
