#!/usr/bin/env python3
"""Provenance of the Table 2 campaign's archived points: docs/results/table2/provenance.json
and docs/results/table2/README.md, built from the archive, the git history and a
hand-written table of inferred facts (``INFERRED`` below, each with its source).

    python benchmarks/provenance.py            # write provenance.json and README.md
    python benchmarks/provenance.py --check    # rebuild in memory: the two files must be
                                               # the same, every commit named must exist and
                                               # every quoted text must be where it is said

Per point (``docs/results/table2/<stage>/<point>/``) it records the code commit(s) that
trained it, the software stack (torch, numpy, Gymnasium, MuJoCo, Python), the CPU, the
torch threads and seeds, and the dates (started, finished, archived). Every fact is one of

- **recorded**: read from a file of the point's archive (``system.json``,
  ``provenance.json``, ``config.json``); its source names the file and the field, and
  :func:`read_source` reads it again (tests/test_provenance.py does, on every fact);
- **inferred**: from the git history (a commit: when a point was archived, the last commit
  before a segment started) or from the text of a commit message or a document; its source
  names the commit or the document and quotes the text;
- **unknown**: nothing names it; bounds (``not_before``, ``not_after``), where something
  does, are inferred facts of their own.

Reading rules of a recorded source ``{"file", "field", "take"}``: ``field`` is a path of
keys separated by ``/`` (``*`` = every element of a list); ``take`` is ``one`` (the value),
``all`` (the list), ``first``, ``distinct`` (the values in order of first appearance, one
value when they are all equal) or ``contains`` (the fact's value is a substring of the text
there). Building needs the git history (a full clone); the test needs only the files.
"""

from __future__ import annotations

import argparse
import json
import re
import subprocess
import sys
from collections.abc import Iterable
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
ARCHIVE = ROOT / "docs/results/table2"
OUT_JSON = ARCHIVE / "provenance.json"
OUT_README = ARCHIVE / "README.md"
SCHEMA = "kspin-campaign-provenance/1"
COMMAND = "python benchmarks/provenance.py"

# each archive folder and the specs that archive into it (benchmarks/campaign/)
STAGES: dict[str, list[str]] = {
    "stage1_hopper": ["stage1_hopper.toml"],
    "stage3_tasks": ["stage3_tasks.toml", "stage3_ant_pph.toml"],
    "stage3_humanoid": ["stage3_humanoid.toml"],
    "stage4_k_ablation": ["stage4_k_ablation.toml"],
    "stage5a_ddpg": ["stage5a_ddpg.toml"],
    "stage5b_ddpg": ["stage5b_ddpg.toml"],
}
STACK = ("torch", "numpy", "gymnasium", "mujoco", "python")
# the commit from which runs write system.json: a point with one ran that code or later
SYSTEM_JSON_SINCE = "fba5180"

ABOUT = ("Per stage and point of docs/results/table2/: the code commit(s) that trained it, "
         "the software stack, the CPU, the torch threads and seeds, and the dates. Each fact "
         "is recorded (read from the point's system.json, provenance.json or config.json: its "
         "source names file and field), inferred (from a commit of the git history, a commit "
         "message or a document: its source names the commit or quotes the document) or "
         "unknown (with inferred bounds not_before / not_after where something gives them).")
READING_RULES = ("A recorded source {file, field, take}: field is a path of keys separated "
                 "by '/', '*' for every element of a list; take is 'one' (the value), 'all' "
                 "(the list), 'first', 'distinct' (the values in order of first appearance; "
                 "one value when all are equal) or 'contains' (the fact's value is a "
                 "substring of the text there).")
RESULTS = "docs/results.md"
CAMPAIGN = "benchmarks/campaign/README.md"


# ---------------------------------------------------------------------------------------
# facts and sources


def doc(path: str, quote: str) -> dict[str, str]:
    """A document at HEAD and the text in it (whitespace-normalised) that says the fact."""
    return {"doc": path, "quote": quote}


def commit(sha: str, quote: str | None = None, file: str | None = None,
           what: str | None = None) -> dict[str, str]:
    """A commit; ``quote`` is in its message, or in ``file`` as of that commit."""
    src = {"commit": sha}
    if file is not None:
        src["file"] = file
    if quote is not None:
        src["quote"] = quote
    if what is not None:
        src["what"] = what
    return src


def inferred(value: Any, *sources: dict[str, str], note: str | None = None) -> dict[str, Any]:
    fact: dict[str, Any] = {"value": value, "status": "inferred", "sources": list(sources)}
    if note:
        fact["note"] = note
    return fact


def unknown(note: str, **bounds: dict[str, Any]) -> dict[str, Any]:
    fact: dict[str, Any] = {"value": None, "status": "unknown", "note": note}
    fact.update({k: v for k, v in bounds.items() if v is not None})
    return fact


def recorded_source(file: str, field: str, take: str = "one") -> dict[str, str]:
    return {"file": file, "field": field, "take": take}


def _walk(data: Any, keys: list[str]) -> list[Any]:
    if not keys:
        return [data]
    head, rest = keys[0], keys[1:]
    if head == "*":
        return [v for item in data for v in _walk(item, rest)]
    return _walk(data[head], rest)


def read_source(point_dir: Path, src: dict[str, str]) -> Any:
    """The value a recorded source names, read from the point's file (rules: module doc)."""
    data = json.loads((point_dir / src["file"]).read_text())
    values = _walk(data, src["field"].split("/"))
    take = src["take"]
    if take in ("one", "contains"):
        if len(values) != 1:
            raise ValueError(f"{point_dir / src['file']}: {src['field']} is not one value")
        return values[0]
    if take == "all":
        return values
    if take == "first":
        return values[0]
    if take == "distinct":
        out = list(dict.fromkeys(json.dumps(v, sort_keys=True) for v in values))
        got = [json.loads(v) for v in out]
        return got[0] if len(got) == 1 else got
    raise ValueError(f"unknown take {take!r}")


def recorded(point_dir: Path, file: str, field: str, take: str = "one",
             value: Any = None, note: str | None = None) -> dict[str, Any]:
    """A recorded fact: read now (``contains``: ``value`` is checked to be in the text)."""
    src = recorded_source(file, field, take)
    got = read_source(point_dir, src)
    if take == "contains":
        if not isinstance(value, str) or value not in got:
            raise ValueError(f"{point_dir / file}: {value!r} not in {field}")
        got = value
    fact: dict[str, Any] = {"value": got, "status": "recorded", "sources": [src]}
    if note:
        fact["note"] = note
    return fact


def iter_facts(obj: Any) -> Iterable[dict[str, Any]]:
    """Every fact (a mapping with a ``status``) in a provenance structure, nested ones too."""
    if isinstance(obj, dict):
        if "status" in obj:
            yield obj
        for v in obj.values():
            yield from iter_facts(v)
    elif isinstance(obj, list):
        for v in obj:
            yield from iter_facts(v)


def normalised(text: str) -> str:
    return " ".join(text.split())


# ---------------------------------------------------------------------------------------
# the hand-written table of inferred facts (each with its source)

STACK_DOC = doc(RESULTS, "every point ran under torch 2.13.0+cpu, numpy 2.4.6, Gymnasium "
                "1.4.0 and MuJoCo 4.1.0 (but stage 5a's adopted DDPG point on HalfCheetah, "
                "below, which ran under MuJoCo 4.0.1)")
FIRST_POINT = doc(CAMPAIGN, "the first point, stage 1's PPO, wrote its config.json at 13:10")
INTEL_FIRST = doc(CAMPAIGN, "the points up to stage 3's Ant PPO ran on an Intel CPU with "
                  "AVX-512 and AMX-BF16")
MOVED_AMD = doc(CAMPAIGN, "On 2026-12-17 the campaign moved to a new machine with an AMD EPYC")
FROZEN_STAGE1 = doc(CAMPAIGN, "Its last three points ran from commit `fa1b114` in a separate "
                    "work tree")
STAGE3_SPEC = doc(RESULTS, "Stage 3 (`benchmarks/campaign/stage3_tasks.toml`, committed "
                  "before it runs)")
SNAPSHOT_COMMIT = commit("84be3c6", "the snapshot records the campaign tree's commit")
STAGE1_MAIN_TREE = (
    "ran in the main checkout, not a frozen work tree (benchmarks/campaign/README.md: only "
    "stage 1's last three points ran from one), so edits not yet committed may have been "
    "in it; HEAD was 7d3143f at 13:10 (git log)")
FIRST_INTEL = "Intel CPU with AVX-512 and AMX-BF16"


def _snapshot(key: str, sha: str, tree: str, saved: str, update: int) -> dict[str, Any]:
    """The snapshot manifest of point ``key`` in commit ``sha`` (its ``commit`` is ``tree``)."""
    return inferred(tree, commit(sha, f'"commit": "{tree}',
                                 file=f"benchmarks/campaign/inflight/{key}.json",
                                 what=f"the snapshot's manifest: saved_utc {saved}, update "
                                      f"{update}"),
                    SNAPSHOT_COMMIT,
                    note=f"the campaign tree's commit when the point was saved at update "
                         f"{update} ({saved}): the code of the segment then training")


def _stage1(code: list[dict[str, Any]] | None, started: dict[str, Any]) -> dict[str, Any]:
    return {"code": code, "started": started, "stack_doc": True, "cpu": "first_intel"}


def _stage3_early(cpu_sources: tuple[dict[str, str], ...] = ()) -> dict[str, Any]:
    return {"code": None, "stack_doc": True, "cpu": "first_intel", "cpu_extra": cpu_sources,
            "started": unknown("no file records it", not_before=inferred(
                "2026-12-16T18:44:30Z", commit("4734e86", what="adds stage3_tasks.toml"),
                STAGE3_SPEC))}


ANT_0_9 = "stage3_tasks/pph-authors-lam2^-9,env_id=Ant-v5,seeds=0-1-2-3-4-5-6-7-8-9"
ANT_10_19 = "stage3_tasks/pph-authors-lam2^-9,env_id=Ant-v5,seeds=10-11-12-13-14-15-16-17-18-19"
FROZEN = [inferred("fa1b114", FROZEN_STAGE1, note="a detached work tree at fa1b114")]
FROZEN_START = unknown("no file records it", not_before=inferred(
    "2026-12-16T15:55:37Z", commit("fa1b114", what="the commit it ran from"), FROZEN_STAGE1))

INFERRED: dict[str, dict[str, Any]] = {
    "stage1_hopper/ppo": _stage1(None, inferred("2026-12-16T13:10Z", FIRST_POINT)),
    "stage1_hopper/pph-authors-lam2^-6": _stage1(None, unknown(
        "no file records it", not_before=inferred("2026-12-16T13:10Z", FIRST_POINT,
                                                  note="the stage's first point started then"))),
    "stage1_hopper/pph-authors-lam2^-9": _stage1(FROZEN, FROZEN_START),
    "stage1_hopper/pph-paper-lam2^-9": _stage1(FROZEN, FROZEN_START),
    "stage1_hopper/pph-scaled-lam2^-3": _stage1(FROZEN, FROZEN_START),
    "stage3_tasks/ppo,env_id=HalfCheetah-v5": _stage3_early(),
    "stage3_tasks/ppo,env_id=Walker2d-v5": _stage3_early(),
    "stage3_tasks/ppo,env_id=Swimmer-v5": _stage3_early(),
    "stage3_tasks/ppo,env_id=Ant-v5": _stage3_early((doc(
        CAMPAIGN, "Ant's PPO (20 seeds in one process, one core, the other busy with another "
        "point) took 9,704 s on the Intel machine"),)),
    "stage3_tasks/pph-authors-lam2^-9,env_id=HalfCheetah-v5": _stage3_early(),
    "stage3_tasks/pph-authors-lam2^-9,env_id=Walker2d-v5": _stage3_early(),
    "stage3_tasks/pph-authors-lam2^-9,env_id=Swimmer-v5": _stage3_early(),
    ANT_0_9: {"code": [
        inferred("2a0de5c", commit("5e979da", "had changed since the campaign tree's 2a0de5c",
                                   file=CAMPAIGN),
                 note="the campaign tree of the live run on 2026-12-17 (its first segment)"),
        _snapshot(ANT_0_9, "1f1396e", "b0c2210", "2026-12-17T23:36:24Z", 361),
        _snapshot(ANT_0_9, "7f200fd", "763ec68", "2026-12-18T02:39:58Z", 411)]},
    ANT_10_19: {
        "code": [_snapshot(ANT_10_19, "1cb059f", "ca913be", "2026-12-18T06:05:18Z", 10)]},
    "stage3_humanoid/ppo": {"code": [
        _snapshot("stage3_humanoid/ppo", "05961e2", "2d2fd51", "2026-12-18T16:42:32Z", 163)]},
    "stage3_humanoid/pph-authors-lam2^-9": {
        "code": [_snapshot("stage3_humanoid/pph-authors-lam2^-9", "edee0c7", "753633f",
                           "2026-12-18T21:06:42Z", 349)],
        "finished": inferred("2026-12-19", doc(CAMPAIGN, "and finished there on 2026-12-19"),
                             note="on the AMD EPYC")},
    "stage4_k_ablation/k=8": {"code": [
        _snapshot("stage4_k_ablation/k=8", "ca5962b", "bb914da", "2026-12-18T09:14:58Z", 22),
        _snapshot("stage4_k_ablation/k=8", "c6652b5", "ab7ca2a", "2026-12-18T09:25:52Z", 159)]},
    "stage4_k_ablation/k=24": {"code": [
        _snapshot("stage4_k_ablation/k=24", "d00978c", "c6652b5", "2026-12-18T12:11:23Z", 19)]},
    "stage5a_ddpg/ddpg,env_id=HalfCheetah-v5": {
        "adopted": True,
        "finished": unknown("no file records it", not_after=inferred(
            "2026-12-15T21:53:05Z", doc("docs/results/quality_ddpg.json",
                                        '"time_utc": "2026-12-15T21:53:05Z"'),
            note="the quality benchmark's report, which has this run's eval.json")),
        "archived_first": inferred("2026-12-15T21:53:40Z", commit(
            "3fe6e39", "results: DDPG on HalfCheetah-v5 (Table 7, 5 seeds x 300k, 100 test "
            "episodes): 7715.1"), note="first archived as docs/results/quality_ddpg/"
                                       "halfcheetah-ddpg; adopted into stage 5a later"),
        "torch": inferred("2.13.0+cpu", doc(RESULTS, "Every number below comes from a run made "
                          "on this project's machines (2 logical CPUs each; training runs "
                          "shared them with other work unless a section says \"nothing else "
                          "running\"; torch 2.13.0+cpu, gymnasium 1.4.0)")),
        "gymnasium": inferred("1.4.0", doc(RESULTS, "torch 2.13.0+cpu, gymnasium 1.4.0)")),
        "numpy": unknown("docs/results.md's stack sentence (numpy 2.4.6) names the environment "
                         "set up on 2026-12-16 (benchmarks/campaign/README.md, \"One stack\"), "
                         "after this run; nothing records this run's"),
    },
    "stage5b_ddpg/ddpgh-authors-lam2^-3,env_id=Hopper-v5": {
        "finished": inferred("2026-12-19", doc(
            CAMPAIGN, "1,000 steps after the warm-up, 2026-12-19 on the AMD EPYC (its "
            "`system.json`)"))},
}


# ---------------------------------------------------------------------------------------
# git


def git(*args: str) -> str:
    return subprocess.run(["git", *args], cwd=ROOT, check=True, capture_output=True,
                          text=True, env={"TZ": "UTC", "PATH": "/usr/bin:/bin"}).stdout


DATE = "--date=format-local:%Y-%m-%dT%H:%M:%SZ"


def file_at(sha: str, path: str) -> str:
    """A file's text at a commit ('' if it has none); ls-tree, as '^' in a path breaks 'sha:path'."""
    entry = git("ls-tree", sha, "--", path).split()
    return git("cat-file", "blob", entry[2]) if entry else ""


def added_by(path: Path) -> tuple[str, str, str]:
    """(commit, author date, subject) of the commit that first added ``path``."""
    rel = str(path.relative_to(ROOT))
    out = git("log", "--diff-filter=A", DATE, "--format=%H%x09%ad%x09%s", "--", rel)
    lines = [ln for ln in out.splitlines() if ln]
    if not lines:
        raise ValueError(f"{rel}: no commit adds it (a shallow clone?)")
    sha, date, subject = lines[-1].split("\t", 2)
    return sha[:7], date, subject


def last_commit_before(utc: str) -> tuple[str, str]:
    """(commit, committer date) of the last commit committed at or before ``utc``."""
    out = git("log", "-1", f"--before={utc}", DATE, "--format=%H%x09%cd").strip()
    sha, date = out.split("\t")
    return sha[:7], date


def _archived(path: Path) -> dict[str, Any]:
    sha, date, subject = added_by(path / "eval.json")
    return inferred(date, commit(sha, what=f"adds {path.name}/eval.json: {subject[:100]}"),
                    note="a point is archived once it has finished")


# ---------------------------------------------------------------------------------------
# building


def point_dirs() -> list[Path]:
    return sorted(p.parent for stage in STAGES for p in (ARCHIVE / stage).glob("*/config.json"))


# CPU kinds by system.json's cpu_flags_sha256 (the model string does not tell the Intel
# machines apart): the same flags hash as the point the document describes
CPU_KINDS: dict[str, dict[str, Any]] = {
    "6f160b6f367b24c29cef5fa7e8245843690061e401ce56f32753440c7f1a060e": inferred(
        "Intel Xeon at 2.00 GHz, AVX-512, no AMX", doc(
            CAMPAIGN, "to an Intel Xeon at 2.00 GHz with AVX-512 but no AMX")),
    "fc7df03f53a7dec482597fb69e874eba3c2ac44fcc43e42f93c6e8c0bde93842": inferred(
        "Intel Xeon with AMX and AVX512-BF16", doc(
            CAMPAIGN, "an Intel Xeon with AMX and AVX512-BF16 (`system.json`: its CPU-flags "
            "hash differs from the earlier points')"),
        note="the flags hash of stage 5a's ddpg-per,env_id=Hopper-v5, which that sentence "
             "describes"),
}
MAIN_TREE = {"stage1_hopper/ppo", "stage1_hopper/pph-authors-lam2^-6"}
STACK_VALUES = {"torch": "2.13.0+cpu", "numpy": "2.4.6", "gymnasium": "1.4.0",
                "mujoco": "4.1.0"}


def _stack(path: Path, hand: dict[str, Any], has_sys: bool, adopted: bool) -> dict[str, Any]:
    stack: dict[str, Any] = {}
    for name in STACK:
        if has_sys:
            stack[name] = recorded(path, "system.json", f"*/{name}", "distinct")
        elif adopted and name == "mujoco":
            stack[name] = recorded(path, "provenance.json", "why", "contains", "4.0.1")
        elif name in hand:
            stack[name] = hand[name]
        elif hand.get("stack_doc") and name in STACK_VALUES:
            stack[name] = inferred(STACK_VALUES[name], STACK_DOC)
        else:
            stack[name] = unknown("no file records it")
    return stack


def _machine(path: Path, hand: dict[str, Any], has_sys: bool, adopted: bool,
             archived: dict[str, Any]) -> dict[str, Any]:
    if has_sys:
        flags = read_source(path, recorded_source("system.json", "*/cpu_flags_sha256", "all"))
        kinds = [CPU_KINDS[f] for f in dict.fromkeys(flags) if f in CPU_KINDS]
        out = {"cpu": recorded(path, "system.json", "*/cpu", "distinct"),
               "cpu_flags_sha256": recorded(path, "system.json", "*/cpu_flags_sha256",
                                            "distinct"),
               "platform": recorded(path, "system.json", "*/platform", "distinct")}
        if kinds:
            out["cpu_kind"] = kinds
        return out
    if adopted:
        return {"cpu": recorded(path, "provenance.json", "why", "contains",
                                "Intel CPU with AVX-512")}
    if hand.get("cpu") == "first_intel":
        return {"cpu": inferred(FIRST_INTEL, INTEL_FIRST, MOVED_AMD, *hand.get("cpu_extra", ()),
                                note=f"archived {archived['value']}, before the move to the "
                                     "AMD machine; the CPU's model string is not recorded")}
    return {"cpu": unknown("no file records it")}


def _code(path: Path, key: str, hand: dict[str, Any], has_sys: bool, adopted: bool,
          carried: bool) -> dict[str, Any]:
    known: list[dict[str, Any]] = []
    if carried:
        known.append(recorded(path, "provenance.json", "carried_across_machines/*/saved_commit",
                              "all", note="the campaign tree's commit when the point was "
                                          "saved to be carried (commit 84be3c6)"))
    if adopted:
        known.append(recorded(path, "provenance.json", "why", "contains", "c98ddd3",
                              note="the code of commit c98ddd3"))
    known += hand.get("code") or []
    if known:
        code: dict[str, Any] = {"segments_known": known}
    elif key in MAIN_TREE:
        code = unknown(STAGE1_MAIN_TREE, not_before=inferred("7d3143f", commit(
            "7d3143f", what="the last commit before 2026-12-16 13:10, when the stage's first "
                            "point started"), FIRST_POINT))
    else:
        code = unknown("no file or commit names it")
    if has_sys:
        last = read_source(path, recorded_source("system.json", "*/time_utc", "all"))[-1]
        sha, date = last_commit_before(last)
        code["range"] = {
            "not_before": inferred(SYSTEM_JSON_SINCE, commit(
                SYSTEM_JSON_SINCE, "runs record where they computed: system.json"),
                note="the point has a system.json, which runs write from this commit on"),
            "not_after": inferred(sha, commit(sha, what=f"the last commit before {last}, when "
                                                        "its last segment started (system.json)"),
                                  note=f"committed {date}"),
        }
    return code


def build_point(path: Path) -> dict[str, Any]:
    key = f"{path.parent.name}/{path.name}"
    hand = INFERRED.get(key, {})
    has_sys = (path / "system.json").is_file()
    prov = json.loads((path / "provenance.json").read_text()) \
        if (path / "provenance.json").is_file() else {}
    carried = "carried_across_machines" in prov
    adopted = bool(hand.get("adopted"))
    archived = _archived(path)
    if has_sys:
        started = recorded(path, "system.json", "*/time_utc", "first",
                           note="the first segment's entry, written once the run was set up")
    elif adopted:
        started = recorded(path, "provenance.json", "why", "contains", "2026-12-15",
                           note="the day it trained; no time recorded")
    else:
        started = hand.get("started") or unknown("no file records it")
    dates: dict[str, Any] = {
        "started": started,
        "finished": hand.get("finished") or unknown("no file records it", not_after=archived),
        "archived": archived,
    }
    if has_sys:
        dates["segments_utc"] = recorded(path, "system.json", "*/time_utc", "all",
                                         note="when each training segment started")
    if adopted:
        dates["archived_first"] = hand["archived_first"]
    out: dict[str, Any] = {
        "dir": str(path.relative_to(ROOT)),
        "files": sorted(p.name for p in path.iterdir() if p.is_file()),
        "has_system_json": has_sys,
        "code": _code(path, key, hand, has_sys, adopted, carried),
        "stack": _stack(path, hand, has_sys, adopted),
        "machine": _machine(path, hand, has_sys, adopted, archived),
        "run": {
            "torch_threads": recorded(path, "config.json", "torch_threads"),
            "seeds": recorded(path, "config.json", "seeds"),
            "trained_in": recorded(path, "config.json", "out",
                                   note="the run directory it trained in"),
        },
        "dates": dates,
    }
    if carried:
        out["carried"] = recorded(path, "provenance.json", "carried_across_machines",
                                  note="each carry: saved and restored where, when, at "
                                       "which commit")
    if adopted:
        out["adopted_from"] = recorded(path, "provenance.json", "copied_from")
    return out


def build() -> dict[str, Any]:
    stages: dict[str, Any] = {}
    for stage, specs in STAGES.items():
        spec_facts = []
        for spec in specs:
            sha, date, _ = added_by(ROOT / "benchmarks/campaign" / spec)
            spec_facts.append({"spec": f"benchmarks/campaign/{spec}", "committed": inferred(
                date, commit(sha, what=f"adds benchmarks/campaign/{spec}"))})
        points = {p.name: build_point(p) for p in point_dirs() if p.parent.name == stage}
        stages[stage] = {"specs": spec_facts, "points": points}
    missing = [p for p in INFERRED if p.split("/", 1)[1] not in stages[p.split("/")[0]]["points"]]
    if missing:
        raise ValueError(f"INFERRED names points the archive does not have: {missing}")
    return {
        "schema": SCHEMA,
        "written_by": COMMAND,
        "about": ABOUT,
        "reading_rules": READING_RULES,
        "stages": stages,
    }


# ---------------------------------------------------------------------------------------
# the README


def _short(fact: dict[str, Any]) -> str:
    v = fact.get("value")
    if v is None:
        nb, na = fact.get("not_before"), fact.get("not_after")
        bits = ([f"after {nb['value']}"] if nb else []) + ([f"by {na['value']}"] if na else [])
        return "unknown" + (f" ({', '.join(bits)})" if bits else "")
    if isinstance(v, list):
        v = ", ".join(str(x)[:7] if re.fullmatch(r"[0-9a-f]{40}", str(x)) else str(x)
                      for x in v)
    mark = {"recorded": "R", "inferred": "I"}[fact["status"]]
    return f"{v} ({mark})"


def _code_cell(code: dict[str, Any]) -> str:
    if "segments_known" in code:
        seen: dict[str, str] = {}
        for f in code["segments_known"]:
            cell = _short(f)
            seen.setdefault(cell.rsplit(" (", 1)[0], cell)
        cell = "; ".join(seen.values())
    else:
        cell = _short(code)
    if "range" in code:
        r = code["range"]
        cell += f"; range {r['not_before']['value']}..{r['not_after']['value']} (I)"
    return cell


def _threads_cell(run: dict[str, Any]) -> str:
    seeds = run["seeds"]["value"]
    return f"{seeds[0]}-{seeds[-1]}, {run['torch_threads']['value']}"


def render_readme(data: dict[str, Any]) -> str:
    lines = [
        "# Provenance of the archived Table 2 campaign", "",
        f"Written by `{COMMAND}` from the archive, the git history and the script's table of "
        f"inferred facts; `{COMMAND} --check` rebuilds it and checks every commit and quote "
        "it names; `tests/test_provenance.py` checks the data against the archive's files. "
        "The data, with every fact's source: `provenance.json` here.", "",
        "Each fact is **recorded** (R: read from the point's `system.json`, `provenance.json` "
        "or `config.json`; the JSON names the file and field), **inferred** (I: from a commit "
        "of the git history, a commit message or a document, quoted in the JSON) or "
        "**unknown**. Code: the commits known to have trained a segment of the point (the "
        "campaign tree when a snapshot was saved, `provenance.json`'s `saved_commit`, or a "
        "document), and for points with a `system.json` the range its code must lie in (from "
        f"{SYSTEM_JSON_SINCE}, the first code that writes `system.json`, to the last commit "
        "before its last segment started). Started: `system.json`'s first entry; finished: "
        "no file records it (at the latest, the archive commit); archived: the commit that "
        "added its `eval.json`.", "",
        "Points without a `system.json` (13): stage 1's five and stage 3's seven started "
        "before runs recorded their stack (the code of commit fba5180, 2026-12-16 23:00 "
        "UTC); stage 5a's "
        "`ddpg,env_id=HalfCheetah-v5` is the DDPG quality benchmark's run of 2026-12-15, "
        "adopted (its `provenance.json`). Their stack and CPU are inferred from "
        "docs/results.md and benchmarks/campaign/README.md (quoted in `provenance.json`), except the adopted run's MuJoCo (4.0.1), CPU and commit (c98ddd3), "
        "which its `provenance.json` records. Pooled HalfCheetah DDPG (seeds 0-9) mixes two "
        "setups: seeds 0-4 under MuJoCo 4.0.1 and 1 torch thread, seeds 5-9 under 4.1.0 and "
        "2 threads.", "",
        "| stage / point | sys | code | torch / numpy / gymnasium / mujoco | CPU | seeds, "
        "threads | started | archived |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for stage, s in data["stages"].items():
        for name, p in s["points"].items():
            st = p["stack"]
            stack = " / ".join(_short(st[k]) for k in ("torch", "numpy", "gymnasium", "mujoco"))
            lines.append(
                f"| {stage}/`{name}` | {'yes' if p['has_system_json'] else '**no**'} "
                f"| {_code_cell(p['code'])} | {stack} | {_short(p['machine']['cpu'])} "
                f"| {_threads_cell(p['run'])} | {_short(p['dates']['started'])} "
                f"| {_short(p['dates']['archived'])} |")
    return "\n".join(lines) + "\n"


# ---------------------------------------------------------------------------------------
# checks against git and the documents


def check_sources(data: dict[str, Any]) -> list[str]:
    """Problems with the sources: a commit that does not exist, a quote not where it is said."""
    problems: list[str] = []
    for fact in iter_facts(data):
        for src in fact.get("sources", []):
            if "doc" in src:
                text = normalised((ROOT / src["doc"]).read_text())
                if normalised(src["quote"]) not in text:
                    problems.append(f"{src['doc']}: no {src['quote']!r}")
            elif "commit" in src:
                sha = src["commit"]
                try:
                    git("cat-file", "-e", f"{sha}^{{commit}}")
                except subprocess.CalledProcessError:
                    problems.append(f"commit {sha} does not exist")
                    continue
                if "quote" in src:
                    text = file_at(sha, src["file"]) if "file" in src \
                        else git("log", "-1", "--format=%B", sha)
                    if normalised(src["quote"]) not in normalised(text):
                        problems.append(f"{sha} {src.get('file', 'message')}: "
                                        f"no {src['quote']!r}")
    return problems


def _dump(obj: Any, depth: int) -> str:
    pad, inner = " " * depth, " " * (depth + 1)
    if isinstance(obj, dict) and any(isinstance(v, dict | list) for v in obj.values()):
        items = [f"{inner}{json.dumps(k)}: {_dump(v, depth + 1)}" for k, v in obj.items()]
        return "{\n" + ",\n".join(items) + f"\n{pad}}}"
    if isinstance(obj, list) and any(isinstance(v, dict | list) for v in obj):
        return "[\n" + ",\n".join(inner + _dump(v, depth + 1) for v in obj) + f"\n{pad}]"
    return json.dumps(obj, ensure_ascii=False)


def dumps(data: dict[str, Any]) -> str:
    """JSON, one key a line; a list or mapping of plain values on one line."""
    return _dump(data, 0) + "\n"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--check", action="store_true",
                    help="rebuild in memory and compare; check every commit and quote")
    args = ap.parse_args(argv)
    data = build()
    text, readme = dumps(data), render_readme(data)
    if args.check:
        problems = check_sources(data)
        for path, want in ((OUT_JSON, text), (OUT_README, readme)):
            if not path.is_file() or path.read_text() != want:
                problems.append(f"{path.relative_to(ROOT)} is not what {COMMAND} writes")
        for p in problems:
            print(p, file=sys.stderr)
        print("ok" if not problems else f"{len(problems)} problem(s)")
        return 1 if problems else 0
    OUT_JSON.write_text(text)
    OUT_README.write_text(readme)
    n = sum(len(s["points"]) for s in data["stages"].values())
    print(f"wrote {OUT_JSON.relative_to(ROOT)} and {OUT_README.relative_to(ROOT)} ({n} points)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
