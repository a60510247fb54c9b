"""jppd sim-serve and jppd deploy as two processes over Cyclone DDS on loopback (issue 23).

Both run in one private network namespace whose only interface is loopback (``unshare``, as
``jppd bench --executor ray`` does): Cyclone DDS binds its receive sockets to every address, so
the namespace is what keeps them off the network (SAFETY.md rule 9).
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("cyclonedds", reason="needs the [ros2] extra (cyclonedds)")
pytest.importorskip("mcap_ros2", reason="needs the [mcap] extra (mcap-ros2-support)")

ROOT = Path(__file__).resolve().parents[1]
SHORT = ROOT / "scenarios" / "deploy" / "ci_short.yaml"
JPPD = [sys.executable, "-m", "jppd_core.cli"]
NETNS = ["unshare", "--user", "--map-root-user", "--net", "--", sys.executable, "-m", "jppd_core.net_isolation"]


def _netns_ok() -> bool:
    if shutil.which("unshare") is None:
        return False
    r = subprocess.run([*NETNS, sys.executable, "-c", "pass"], capture_output=True, timeout=60)
    return r.returncode == 0


pytestmark = [pytest.mark.needs("filterpy", "osqp"),
              pytest.mark.skipif(not _netns_ok(), reason="no private network namespace (unshare) on this machine")]


def _pair(tmp: Path, mode: str, extra_deploy: str = "", timeout: float = 120.0) -> subprocess.Popen:
    q = lambda p: "'" + str(p) + "'"  # noqa: E731
    cmd = (f"{' '.join(JPPD)} sim-serve {q(SHORT)} --mode {mode} --json {q(tmp / 'serve.json')} "
           f"> {q(tmp / 'serve.log')} 2>&1 & echo $! > {q(tmp / 'serve.pid')}; "
           f"{' '.join(JPPD)} deploy {q(SHORT)} --transport ros2 --mode {mode} --log {q(tmp / 'deploy.mcap')} "
           f"--json {q(tmp / 'deploy.json')} {extra_deploy} > {q(tmp / 'deploy.log')} 2>&1; echo $? > {q(tmp / 'deploy.rc')}; "
           f"wait")
    env = {**os.environ, "PYTHONPATH": str(ROOT), "OMP_NUM_THREADS": "1"}
    return subprocess.Popen([*NETNS, "bash", "-c", cmd], cwd=ROOT, env=env)


def test_two_process_lockstep_matches_in_process(tmp_path):
    """Lockstep over DDS: the robot reaches the goal, and every command equals the in-process run's
    (tolerance 0: the same messages reach the same cycle); transport latency per message reported."""
    from jppd_core.deploy.cli import run_deploy
    from jppd_core.deploy.config import load_deploy

    t0 = time.monotonic()
    proc = _pair(tmp_path, "lockstep")
    reference = run_deploy(load_deploy(str(SHORT)))  # in process meanwhile
    assert proc.wait(timeout=180) == 0, (tmp_path / "deploy.log").read_text()
    wall = time.monotonic() - t0
    dep = json.loads((tmp_path / "deploy.json").read_text())
    srv = json.loads((tmp_path / "serve.json").read_text())
    assert srv["outcome"] == "success" and dep["outcome"] == "success", (dep["outcome"], srv["outcome"])
    a = np.array([c[1:5] for c in reference["commands"]], float)
    b = np.array([c[1:5] for c in dep["commands"]], float)
    assert a.shape == b.shape
    assert np.array_equal(a, b), float(np.abs(a - b).max())
    lat = dep["transport_latency"]
    assert lat["/scan"]["n"] == len(dep["commands"]) and lat["/odom"]["n"] >= len(dep["commands"])
    assert srv["latency"]["/cmd_vel"]["n"] == len(dep["commands"])
    print(f"\nlockstep over DDS: {len(b)} cycles in {wall:.1f} s; discovery {srv['discovery_s']:.2f} s; "
          f"robot side -> deploy /scan median {lat['/scan']['median_ms']:.2f} ms (p95 {lat['/scan']['p95_ms']:.2f}), "
          f"deploy -> robot side /cmd_vel median {srv['latency']['/cmd_vel']['median_ms']:.2f} ms "
          f"(p95 {srv['latency']['/cmd_vel']['p95_ms']:.2f}); round trip median {srv['round_trip']['median_ms']:.1f} ms")


def test_killed_sensor_side_brakes_and_log_closes(tmp_path):
    """Real time: SIGKILL the robot side while the robot moves; the deployed side sends a stop
    within one control period plus the watchdog timeout, then stops itself and closes its log."""
    from mcap.reader import make_reader

    from jppd_core.deploy.config import load_deploy
    from jppd_core.deploy.mcap_log import read_log

    ep = load_deploy(str(SHORT)).scenario.episode
    proc = _pair(tmp_path, "realtime", "--input-timeout 1.5")
    log = tmp_path / "deploy.mcap"
    end = time.monotonic() + 120
    moving = 0
    while time.monotonic() < end and proc.poll() is None:  # wait for 15 moving cycles
        time.sleep(0.2)
        if not log.exists():
            continue
        _, msgs, _, _ = read_log(str(log))
        moving = sum(1 for t, _, m in msgs if t == "/jppd/cycle" and m["source"] == "cycle" and abs(m["twist"][0]) > 0.3)
        if moving >= 15:
            break
    assert moving >= 15, (tmp_path / "deploy.log").read_text()
    pid = int((tmp_path / "serve.pid").read_text())
    killed = time.time()
    os.kill(pid, signal.SIGKILL)
    assert proc.wait(timeout=60) == 0
    assert (tmp_path / "deploy.rc").read_text().strip() == "0"
    with open(log, "rb") as f:
        assert make_reader(f).get_summary() is not None  # footer and summary written: closed cleanly
    _, msgs, offset, _ = read_log(str(log))
    assert offset is None
    cycles = [m for t, _, m in msgs if t == "/jppd/cycle"]
    after = [c for c in cycles if c["wall"] > killed]
    stop = next(c for c in after if c["twist"] == [0.0, 0.0, 0.0])
    latency = stop["wall"] - killed
    bound = ep.control_period + ep.stale_timeout
    print(f"\nsensor side killed: first stop sent {latency * 1e3:.0f} ms later ({stop['source']}, "
          f"events {[e['kind'] for e in stop.get('events', [])]}); bound {bound * 1e3:.0f} ms")
    # wall time is printed, not asserted (a loaded machine delays it); the cycles are counted:
    # no more moving cycles after the kill than one period plus the stale timeout holds
    assert after.index(stop) <= round(bound / ep.control_period) + 1
    assert all(c["twist"] == [0.0, 0.0, 0.0] for c in after[after.index(stop):])
    dep = json.loads((tmp_path / "deploy.json").read_text())
    assert dep["outcome"] == "input_timeout"
