"""Moving an unfinished sweep to another machine (``--pack`` / ``--unpack``): the moved
sweep ends as an uninterrupted one, under the points' locks, and a pack that is not this
spec's, damaged, or made under another stack is refused before anything is written."""

from __future__ import annotations

import csv
import hashlib
import io
import json
import tarfile
from pathlib import Path

import pytest
from sweep_specs import tiny_spec

from kspin.deep import sweep_move
from kspin.deep.run import train
from kspin.deep.sweep import main, parse_spec, run_point
from kspin.deep.sweep_move import MANIFEST, pack, unpack
from kspin.deep.sweep_spec import POINT, held_lock, spec_point_status

TIME_COLUMNS = ("time/elapsed_s", "charts/SPS")
SPEC = tiny_spec("{out}", 512, grid="lam = [0.0, 0.125]\n")


def make_spec(tmp: Path, out: str, name: str = "spec.toml") -> Path:
    path = tmp / name
    path.write_text(SPEC.replace("{out}", out))
    return path


def rows(point_dir: Path) -> list[dict[str, str]]:
    with open(point_dir / "metrics.csv") as f:
        return [{k: v for k, v in r.items() if k not in TIME_COLUMNS} for r in csv.DictReader(f)]


def run_in_process(spec, upto: int | None = None) -> None:
    """Run the spec's points here, as the sweep's workers do (``run_point``); ``upto``:
    only the first ``upto`` points."""
    for p in spec.points[:upto]:
        p.dir.mkdir(parents=True, exist_ok=True)
        if not (p.dir / "config.json").exists():
            (p.dir / POINT).write_text(json.dumps(p.config.to_dict()))
        assert run_point(p.dir) == "done"


@pytest.fixture(scope="module")
def machine_a(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """(the spec of a sweep on machine "A" whose first point finished and whose second
    stopped after iteration 3 of 8, as a killed one, resumable from its checkpoint; its
    pack)."""
    tmp = tmp_path_factory.mktemp("machine_a")
    spec = parse_spec(make_spec(tmp, str(tmp / "a")), jobs=1)
    first, second = spec.points
    run_in_process(spec, upto=1)
    second.dir.mkdir(parents=True)
    train(second.config.resolved(str(second.dir)), callback=lambda p: p.update < 3)
    assert [spec_point_status(spec, p)[0] for p in spec.points] == ["done", "interrupted"]
    out = pack(spec, tmp / "move.tar.xz")
    assert [ln.split()[0] for ln in out] == ["packed", "packed", "wrote"]
    assert "(done," in out[0] and "(interrupted," in out[1]
    return spec.path, tmp / "move.tar.xz"


def test_a_moved_sweep_ends_as_an_uninterrupted_one(machine_a: tuple[Path, Path],
                                                     tmp_path: Path) -> None:
    ref = parse_spec(make_spec(tmp_path, str(tmp_path / "ref"), "ref.toml"), jobs=1)
    run_in_process(ref)
    # machine "B": the same spec with another out (its config.json keep A's paths)
    b = parse_spec(make_spec(tmp_path, str(tmp_path / "b"), "b.toml"), jobs=1)
    lines = unpack(b, machine_a[1])
    assert [ln.split()[:3] for ln in lines if ln.startswith("unpacked")] == [
        ["unpacked", "lam=0.0", "(done,"], ["unpacked", "lam=0.125", "(interrupted,"]]
    assert not (b.out / ".unpack").exists()
    assert [spec_point_status(b, p)[0] for p in b.points] == ["done", "interrupted"]
    assert json.loads((b.out / "index.json").read_text())["points"][1]["status"] == "interrupted"
    run_in_process(b)
    for p_ref, p_b in zip(ref.points, b.points, strict=True):
        assert rows(p_b.dir) == rows(p_ref.dir), p_b.name
        assert (json.loads((p_b.dir / "eval.json").read_text())["seeds"]
                == json.loads((p_ref.dir / "eval.json").read_text())["seeds"])
    with tarfile.open(machine_a[1]) as tar:
        names = tar.getnames()
    assert names[0] == MANIFEST and not any(n.endswith("sweep.lock") for n in names)


def test_pack_refuses_a_point_that_a_sweep_is_running(machine_a: tuple[Path, Path],
                                                      tmp_path: Path) -> None:
    spec = parse_spec(machine_a[0])
    with held_lock(spec.points[1].dir) as mine:  # a sweep of another process holds it
        assert mine
        with pytest.raises(ValueError, match=r"point lam=0.125: .*accepted: a point no sweep is "
                           r"running: stop its sweep first"):
            pack(spec, tmp_path / "move.tar")
    assert not (tmp_path / "move.tar").exists()


def test_pack_refuses_nothing_to_move_a_bad_name_and_a_size_over_max_mb(
        machine_a: tuple[Path, Path], tmp_path: Path) -> None:
    fresh = parse_spec(make_spec(tmp_path, str(tmp_path / "fresh"), "fresh.toml"))
    with pytest.raises(ValueError, match="there is nothing to pack"):
        pack(fresh, tmp_path / "x.tar")
    spec = parse_spec(machine_a[0])
    with pytest.raises(ValueError, match=r"pack: got .*x\.zip', accepted: a file name ending"):
        pack(spec, tmp_path / "x.zip")
    with pytest.raises(ValueError, match=r"max-mb: got 0\.001, accepted: at least"):
        pack(spec, tmp_path / "x.tar", max_mb=0.001)
    assert not list(tmp_path.glob("x.tar*"))


@pytest.fixture()
def packed(machine_a: tuple[Path, Path], tmp_path: Path) -> tuple[Path, Path]:
    """(machine A's pack, as an uncompressed tar; the spec of machine B)."""
    with tarfile.open(machine_a[1]) as tin, tarfile.open(tmp_path / "move.tar", "w") as tout:
        for m in tin.getmembers():
            tout.addfile(m, tin.extractfile(m))
    return tmp_path / "move.tar", make_spec(tmp_path, str(tmp_path / "b"), "b.toml")


def rewrite(src: Path, dst: Path, edit) -> None:
    """Copy the tar ``src`` to ``dst`` with ``edit(info, data) -> [(info, data), ...]``."""
    with tarfile.open(src) as tin, tarfile.open(dst, "w") as tout:
        for m in tin.getmembers():
            data = tin.extractfile(m).read() if m.isreg() else b""
            for info, blob in edit(m, data):
                tout.addfile(info, io.BytesIO(blob) if info.isreg() else None)


def _link(info: tarfile.TarInfo, data: bytes):
    out = [(info, data)]
    if info.name.endswith("lam=0.0/config.json"):
        link = tarfile.TarInfo("lam=0.0/evil")
        link.type, link.linkname = tarfile.SYMTYPE, "/etc/passwd"
        out.append((link, b""))
    return out


def _escape(info: tarfile.TarInfo, data: bytes):
    if info.name.endswith("lam=0.0/config.json"):
        other = tarfile.TarInfo("lam=0.0/../../outside.json")
        other.size = len(data)
        return [(info, data), (other, data)]
    return [(info, data)]


def _flip(info: tarfile.TarInfo, data: bytes):
    if info.name.endswith("lam=0.125/metrics.csv"):
        data = data.replace(b"1", b"2", 1)
    return [(info, data)]


def _foreign(info: tarfile.TarInfo, data: bytes):
    if info.name == MANIFEST:
        m = json.loads(data)
        m["points"]["lam=9.0"] = m["points"].pop("lam=0.0")
        data = json.dumps(m).encode()
        info.size = len(data)
    return [(info, data)]


def _lock(info: tarfile.TarInfo, data: bytes):
    """A hand-made pack that lists a point's sweep.lock in its manifest and carries one."""
    if info.name == MANIFEST:
        m = json.loads(data)
        m["points"]["lam=0.0"]["files"]["sweep.lock"] = {
            "bytes": 0, "sha256": hashlib.sha256(b"").hexdigest()}
        data = json.dumps(m).encode()
        info.size = len(data)
        lock = tarfile.TarInfo("lam=0.0/sweep.lock")
        return [(info, data), (lock, b"")]
    return [(info, data)]


@pytest.mark.parametrize(("edit", "message"), [
    (_link, r"'lam=0.0/evil' \(not a regular file\) is not"),
    (_lock, r"'lam=0.0/sweep.lock' \(a regular file\) is not"),
    (_escape, r"'lam=0.0/../../outside.json' \(a regular file\) is not"),
    (_flip, r"lam=0.125/metrics.csv has \d+ bytes and another SHA-256 than listed"),
    (_foreign, r"'lam=9.0' is not one of them"),
])
def test_unpack_refuses_a_damaged_or_foreign_pack_and_writes_nothing(
        packed: tuple[Path, Path], tmp_path: Path, edit, message: str) -> None:
    src, spec_path = packed
    rewrite(src, tmp_path / "bad.tar", edit)
    spec = parse_spec(spec_path)
    with pytest.raises(ValueError, match=message):
        unpack(spec, tmp_path / "bad.tar")
    assert [spec_point_status(spec, p)[0] for p in spec.points] == ["pending", "pending"]
    assert not (tmp_path / "outside.json").exists() and not (spec.out / ".unpack").exists()


@pytest.mark.parametrize("keep", [0.3, 0.9])
def test_unpack_refuses_a_cut_off_pack_naming_it_and_writes_nothing(
        machine_a: tuple[Path, Path], packed: tuple[Path, Path], tmp_path: Path,
        keep: float) -> None:
    """A compressed pack cut off part-way (a copy that stopped) is refused by name, not with
    the decompressor's EOFError, and leaves nothing behind."""
    data = machine_a[1].read_bytes()
    cut = tmp_path / "cut.tar.xz"
    cut.write_bytes(data[: int(len(data) * keep)])
    spec = parse_spec(packed[1])
    with pytest.raises(ValueError, match=rf"^unpack: got '{cut}', accepted: a complete sweep "
                       r"pack written by --pack \(this one is cut off or damaged: "):
        unpack(spec, cut)
    assert [spec_point_status(spec, p)[0] for p in spec.points] == ["pending", "pending"]
    assert not (spec.out / ".unpack").exists()


def test_unpack_refuses_a_point_with_other_seeds(packed: tuple[Path, Path],
                                                 tmp_path: Path) -> None:
    src, spec_path = packed
    with tarfile.open(src) as tin:  # the config and its manifest entry changed together
        m = json.loads(tin.extractfile(MANIFEST).read())
        members = {x.name: tin.extractfile(x).read() for x in tin.getmembers()}
    cfg = json.loads(members["lam=0.125/config.json"])
    cfg["seeds"] = [0, 7]
    blob = json.dumps(cfg).encode()
    members["lam=0.125/config.json"] = blob
    m["points"]["lam=0.125"]["files"]["config.json"] = {
        "bytes": len(blob), "sha256": hashlib.sha256(blob).hexdigest()}
    members[MANIFEST] = json.dumps(m).encode()
    with tarfile.open(tmp_path / "bad.tar", "w") as tout:
        for name, data in members.items():
            info = tarfile.TarInfo(name)
            info.size = len(data)
            tout.addfile(info, io.BytesIO(data))
    spec = parse_spec(spec_path)
    with pytest.raises(ValueError, match=r"point lam=0.125 with the spec's setup and seeds; "
                       r"it differs in seeds=\[0, 7\]"):
        unpack(spec, tmp_path / "bad.tar")
    assert [spec_point_status(spec, p)[0] for p in spec.points] == ["pending", "pending"]


def test_unpack_refuses_another_stack_unless_accepted(packed: tuple[Path, Path],
                                                      monkeypatch: pytest.MonkeyPatch) -> None:
    src, spec_path = packed
    real = sweep_move.system_info
    monkeypatch.setattr(sweep_move, "system_info", lambda: {**real(), "torch": "9.9.9",
                                                            "cpu": "Another CPU"})
    spec = parse_spec(spec_path)
    with pytest.raises(ValueError, match=r"it differs in torch: .* -> 9\.9\.9 \(a resume would "
                       r"not continue the same computation; --accept-stack-change"):
        unpack(spec, src)
    lines = unpack(spec, src, accept_stack_change=True)
    assert any("the stack differs: torch" in ln for ln in lines)
    assert any("here 'Another CPU'" in ln for ln in lines)


def test_unpack_keeps_local_progress_unless_replace(packed: tuple[Path, Path]) -> None:
    src, spec_path = packed
    spec = parse_spec(spec_path, jobs=1)
    run_in_process(spec, upto=1)  # B trained lam=0.0 itself
    mine = rows(spec.points[0].dir)
    with pytest.raises(ValueError, match=r"point lam=0.0: .*accepted: a point with no "
                       r"progress of its own here \(--replace discards it"):
        unpack(spec, src)
    assert rows(spec.points[0].dir) == mine
    unpack(spec, src, replace=True)
    assert [spec_point_status(spec, p)[0] for p in spec.points] == ["done", "interrupted"]


def test_the_cli_packs_and_unpacks_and_refuses_misused_flags(
        packed: tuple[Path, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    src, spec_path = packed
    assert main([str(spec_path), "--unpack", str(src)]) == 0
    assert "unpacked lam=0.125 (interrupted" in capsys.readouterr().out
    assert main([str(spec_path), "--pack", str(tmp_path / "again.tar.gz")]) == 0
    assert "wrote" in capsys.readouterr().out
    for argv, message in [
        (["--pack", "x.tar", "--unpack", "x.tar"], "mode: got ['--pack', '--unpack'], "
         "accepted: at most one of"),
        (["--replace"], "replace: got True, accepted: --replace only with --unpack"),
        (["--max-mb", "3"], "max-mb: got True, accepted: --max-mb only with --pack"),
        (["--unpack", str(tmp_path / "none.tar")], "accepted: a sweep pack file that exists"),
    ]:
        assert main([str(spec_path), *argv]) == 2
        assert message in capsys.readouterr().err


def test_a_finished_point_in_the_specs_archive_is_not_packed(tmp_path: Path) -> None:
    from kspin.deep.sweep import archive_points

    path = tmp_path / "spec.toml"
    path.write_text(SPEC.replace("{out}", str(tmp_path / "a")).replace(
        "seeds = [0, 1]", f'archive = "{tmp_path / "kept"}"\nseeds = [0, 1]'))
    spec = parse_spec(path, jobs=1)
    run_in_process(spec, upto=1)
    archive_points(spec)
    spec.points[1].dir.mkdir(parents=True)
    train(spec.points[1].config.resolved(str(spec.points[1].dir)), callback=lambda p: False)
    out = pack(spec, tmp_path / "m.tar")
    assert [ln.split()[:2] for ln in out[:-1]] == [["packed", "lam=0.125"]]
