"""A sweep on a real multi-node Ray cluster (slow tier, needs the ``kspin[ray]`` extra): a
head and two worker nodes started with ``ray start`` as processes of their own on this
machine (one filesystem, as nodes sharing one), the node running a point killed halfway
through it. Ray runs the point's task again on the other node; kspin's lock and checkpoint
make that a resume, and the results equal a local sweep's."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from sweep_specs import tiny_spec

from kspin.deep.checkpoint import CHECKPOINT, load_checkpoint
from kspin.deep.sweep import parse_spec, run_local, run_ray

ROOT = Path(__file__).resolve().parents[2]
SPEC = tiny_spec("{out}", 64 * 60, extra_base="num_envs = 1\n", grid="lam = [0.0, 0.125]\n")
"""Two points of 60 iterations each, a checkpoint after every one."""


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _ray(args: list[str], block: bool = False, env: dict[str, str] | None = None
         ) -> subprocess.Popen:
    exe = Path(sys.executable).with_name("ray")
    cmd = [str(exe), "start", *args, "--disable-usage-stats"] + (["--block"] if block else [])
    return subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.STDOUT,
                            start_new_session=True)  # its own process group: killed as one


def _rows(run_dir: Path) -> list[dict[str, str]]:
    import csv

    with open(run_dir / "metrics.csv") as f:
        return [{k: v for k, v in r.items() if k not in ("time/elapsed_s", "charts/SPS")}
                for r in csv.DictReader(f)]


@pytest.mark.slow
def test_a_point_survives_its_node_dying(tmp_path: Path,
                                         monkeypatch: pytest.MonkeyPatch) -> None:
    # a cluster on loopback for this test alone: no token (Ray's default for a cluster
    # reached over the network), no runtime env of uv
    monkeypatch.setenv("RAY_AUTH_MODE", "disabled")
    ray = pytest.importorskip("ray")
    port = _free_port()
    address = f"127.0.0.1:{port}"
    env = {**os.environ, "PYTHONPATH": str(ROOT), "RAY_ENABLE_UV_RUN_RUNTIME_ENV": "0"}
    head = _ray(["--head", f"--port={port}", "--num-cpus=0", "--include-dashboard=false",
                 "--node-ip-address=127.0.0.1"], block=True, env=env)
    nodes: list[subprocess.Popen] = []
    try:
        deadline = time.time() + 120
        while True:  # the head's GCS listens
            with socket.socket() as s:
                if s.connect_ex(("127.0.0.1", port)) == 0:
                    break
            assert head.poll() is None and time.time() < deadline, "the head did not start"
            time.sleep(0.5)
        node_a = _ray([f"--address={address}", "--num-cpus=2", "--node-ip-address=127.0.0.1"],
                      block=True, env=env)
        nodes.append(node_a)
        spec = parse_spec(_write(tmp_path, "ray.toml", SPEC.format(out=tmp_path / "ray")))
        ray.init(address=address, log_to_driver=False)
        while ray.cluster_resources().get("CPU", 0) < 2:  # node A has joined
            assert time.time() < deadline, "node A did not join the cluster"
            time.sleep(0.5)
        killed: dict[str, int] = {}

        def kill_node_a_halfway() -> None:
            """Once a point has checkpointed iteration 5, start node B and kill node A (its
            raylet, object store and workers: the whole process group)."""
            while time.time() < deadline + 300:
                for p in spec.points:
                    ck = p.dir / CHECKPOINT
                    if ck.exists():
                        try:
                            update = int(load_checkpoint(p.dir)["update"])
                        except Exception:  # noqa: BLE001 - being replaced: look again
                            continue
                        if update >= 5:
                            nodes.append(_ray([f"--address={address}", "--num-cpus=2",
                                               "--node-ip-address=127.0.0.1"], block=True,
                                              env=env))
                            os.killpg(node_a.pid, signal.SIGKILL)
                            killed[p.name] = update
                            return
                time.sleep(0.05)

        killer = threading.Thread(target=kill_node_a_halfway, daemon=True)
        killer.start()
        run_ray(spec, address=address, quiet=True)
        killer.join(timeout=5)
        assert killed, "node A was not killed during a point"
        index = json.loads((tmp_path / "ray" / "index.json").read_text())
        assert [p["status"] for p in index["points"]] == ["done", "done"]
    finally:
        if ray.is_initialized():
            ray.shutdown()
        for proc in (*nodes, head):
            try:
                os.killpg(proc.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
            proc.wait()
    killed_point = next(p for p in spec.points if p.name in killed)
    first = json.loads((killed_point.dir / "system.json").read_text())
    assert len(first) >= 2, "the killed point was not resumed from its checkpoint"
    local = parse_spec(_write(tmp_path, "local.toml", SPEC.format(out=tmp_path / "local")))
    run_local(local, jobs=2, quiet=True)
    for p, q in zip(spec.points, local.points, strict=True):
        assert _rows(p.dir) == _rows(q.dir), p.name
        assert (json.loads((p.dir / "eval.json").read_text())
                == json.loads((q.dir / "eval.json").read_text())), p.name


def _write(tmp: Path, name: str, text: str) -> Path:
    path = tmp / name
    path.write_text(text)
    return path
