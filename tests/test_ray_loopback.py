"""Ray on loopback only (SAFETY.md rule 9): the started cluster's listening sockets, listed."""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
from pathlib import Path

import pytest

from jppd_core.errors import UserError
from jppd_core.net_isolation import (exposed_listeners, interfaces_up, isolated_command, listening_sockets,
                                     loopback_only)

ROOT = Path(__file__).resolve().parents[1]
SMOKE = ROOT / "scenarios" / "suites" / "smoke.yaml"

# Inside the private namespace: a Ray executor runs the smoke plan, then every process of the
# cluster has its listening sockets listed from /proc before shutdown.
_CLUSTER_SCRIPT = """
import json, os, sys
from pathlib import Path
from jppd_core import bench
from jppd_core.bench_exec import make_executor
from jppd_core.net_isolation import interfaces_up, listening_sockets, process_tree
from jppd_core.suite import load_suite
plan = bench.resolve_plan(load_suite(sys.argv[1]), ["straight", "orca"], None, None, None, Path(sys.argv[2]))
ex = make_executor("ray", 2)
bench.run_plan(plan, ex, progress_stream=None)
procs = {pid: (Path(f"/proc/{pid}/comm").read_text().strip(), listening_sockets(pid))
         for pid in process_tree(os.getpid())}
ex.shutdown()
print(json.dumps({"procs": procs, "interfaces": interfaces_up(), "netns": os.readlink("/proc/self/ns/net")}))
"""


def _isolation_available() -> bool:
    try:
        isolated_command(["true"])
    except UserError:
        return False
    return True


def test_listening_sockets_decodes_proc_tables():
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s4, \
            socket.socket(socket.AF_INET6, socket.SOCK_STREAM) as s6:
        s4.bind(("127.0.0.1", 0))
        s4.listen()
        s6.bind(("::1", 0))
        s6.listen()
        mine = listening_sockets(os.getpid())
        assert ("127.0.0.1", s4.getsockname()[1]) in mine
        assert ("::1", s6.getsockname()[1]) in mine
        assert exposed_listeners([os.getpid()]) == []


def test_a_wildcard_socket_is_exposed_exactly_when_another_interface_is_up():
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("0.0.0.0", 0))
        s.listen()
        port = s.getsockname()[1]
        exposed = exposed_listeners([os.getpid()])
    assert any(f"0.0.0.0:{port}" in e for e in exposed) == (not loopback_only())


def test_a_local_ray_instance_is_refused_on_a_shared_network():
    pytest.importorskip("ray")
    if loopback_only():
        pytest.skip("this process already sees loopback only")
    from jppd_core.bench_exec import make_executor

    with pytest.raises(UserError, match="binds its services to every interface"):
        make_executor("ray", 1)
    import ray

    assert not ray.is_initialized()


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="network namespaces are Linux's")
def test_every_socket_of_the_started_cluster_is_on_loopback_and_episodes_match(tmp_path):
    pytest.importorskip("ray")
    if not _isolation_available():
        pytest.skip("unprivileged user and network namespaces are refused on this machine")
    env = {**os.environ, "RAY_USAGE_STATS_ENABLED": "0", "PYTHONPATH": str(ROOT)}
    cmd = isolated_command([sys.executable, "-c", _CLUSTER_SCRIPT, str(SMOKE), str(tmp_path / "ray")])
    out = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    facts = json.loads(out.stdout.strip().splitlines()[-1])
    names = {name for name, _ in facts["procs"].values()}
    assert {"gcs_server", "raylet"} <= names
    sockets = [tuple(sock) for _, socks in facts["procs"].values() for sock in socks]
    assert len(sockets) >= 3  # GCS, raylet, driver and workers listen
    assert all(host.startswith("127.") or host in ("::1", "0.0.0.0", "::") for host, _ in sockets), sockets
    # the only interface up there is loopback, and it is not this namespace
    assert facts["interfaces"] == {"lo": True}
    assert facts["netns"] != os.readlink("/proc/self/ns/net") or loopback_only()
    # the same episodes as the serial run
    from jppd_core import bench
    from jppd_core.bench_exec import SerialExecutor
    from jppd_core.suite import load_suite

    plan = bench.resolve_plan(load_suite(SMOKE), ["straight", "orca"], None, None, None, tmp_path / "serial")
    bench.run_plan(plan, SerialExecutor(), progress_stream=None)
    assert (tmp_path / "ray" / "episodes.jsonl").read_bytes() == (tmp_path / "serial" / "episodes.jsonl").read_bytes()


def test_interfaces_up_lists_loopback():
    assert interfaces_up().get("lo") is True
