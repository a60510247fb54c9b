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
SHORT_JPPD = ROOT / "scenarios" / "deploy" / "ci_short_jppd.yaml"  # the same episode, the JPPD planner, realtime
JPPD = [sys.executable, "-m", "jppd_core.cli"]
NETNS = ["unshare", "--user", "--map-root-user", "--net", "--", sys.executable, "-m", "jppd_core.net_isolation"]


def _netns_ok() -> bool:
    if shutil.which("unshare") is None:
        return False
    r = subprocess.run([*NETNS, sys.executable, "-c", "pass"], capture_output=True, timeout=60)
    return r.returncode == 0


pytestmark = [pytest.mark.needs("filterpy", "osqp"),
              pytest.mark.skipif(not _netns_ok(), reason="no private network namespace (unshare) on this machine")]


def _pair(tmp: Path, mode: str, extra_deploy: str = "", config: Path = SHORT,
          extra_serve: str = "") -> subprocess.Popen:
    q = lambda p: "'" + str(p) + "'"  # noqa: E731
    cmd = (f"{' '.join(JPPD)} sim-serve {q(config)} --mode {mode} --json {q(tmp / 'serve.json')} {extra_serve} "
           f"> {q(tmp / 'serve.log')} 2>&1 & echo $! > {q(tmp / 'serve.pid')}; "
           f"{' '.join(JPPD)} deploy {q(config)} --transport ros2 --mode {mode} --log {q(tmp / 'deploy.mcap')} "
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


def _closed_log(path: Path) -> list[tuple[str, str | None, dict]]:
    """The log's messages, after checking it was closed cleanly (footer, summary, no cut)."""
    from mcap.reader import make_reader

    from jppd_core.deploy.mcap_log import read_log

    with open(path, "rb") as f:
        assert make_reader(f).get_summary() is not None  # footer and summary written
    _, msgs, offset, _ = read_log(str(path))
    assert offset is None
    return msgs


def test_dropped_sensors_brake_then_resume(tmp_path):
    """Real time: sim-serve stops publishing sensors (``--drop-sensors``) for 1 s while the robot
    moves, the process alive; the deployed side sends a stop within one control period plus the
    watchdog timeout (counted in cycles; the wall time printed), holds it while nothing arrives and
    drives again once the sensors are back."""
    from jppd_core.deploy.config import load_deploy

    ep = load_deploy(str(SHORT)).scenario.episode
    start, count = ep.history_steps + 22, 10
    proc = _pair(tmp_path, "realtime", extra_serve=f"--drop-sensors {start}:{count}")
    assert proc.wait(timeout=180) == 0
    assert (tmp_path / "deploy.rc").read_text().strip() == "0", (tmp_path / "deploy.log").read_text()
    srv = json.loads((tmp_path / "serve.json").read_text())
    dep = json.loads((tmp_path / "deploy.json").read_text())
    fault = srv["fault"]
    assert fault["start_cycle"] == start and fault["wall"] is not None and fault["end_wall"] is not None
    cycles = [m for t, _, m in _closed_log(tmp_path / "deploy.mcap") if t == "/jppd/cycle"]
    before = [c for c in cycles if c["wall"] <= fault["wall"]]
    after = [c for c in cycles if c["wall"] > fault["wall"]]
    assert before and abs(before[-1]["twist"][0]) > 0.1, before[-1:]  # moving when the sensors went quiet
    stop = next(c for c in after if c["twist"] == [0.0, 0.0, 0.0])
    bound = ep.control_period + ep.stale_timeout
    during = [c for c in after if c["wall"] < fault["end_wall"]]
    print(f"\nsensors dropped at robot cycle {start} for {count}: first stop sent "
          f"{(stop['wall'] - fault['wall']) * 1e3:.0f} ms later ({stop['source']}); bound {bound * 1e3:.0f} ms; "
          f"{len(during)} cycles without input; outcome {srv['outcome']}; load {os.getloadavg()[0]:.1f}")
    assert after.index(stop) <= round(bound / ep.control_period) + 1
    assert all(c["twist"] == [0.0, 0.0, 0.0] for c in during[during.index(stop):])
    assert any(c["source"] == "cycle" and c["twist"] != [0.0, 0.0, 0.0]
               for c in cycles if c["wall"] > fault["end_wall"])  # drives again
    assert srv["outcome"] != "collision" and dep["outcome"] == srv["outcome"]


@pytest.mark.slow
@pytest.mark.needs("torch")
def test_two_process_realtime_jppd_overruns_reported(tmp_path):
    """The product's planner in real time over DDS: the run completes, the log closes cleanly and
    every overrun the report counts is in the log (late steps, fallbacks). The overruns and the
    cycle-time distribution are printed, not asserted (they are this machine's, see docs/deploy.md)."""
    from collections import Counter

    proc = _pair(tmp_path, "realtime", config=SHORT_JPPD)
    assert proc.wait(timeout=600) == 0
    assert (tmp_path / "deploy.rc").read_text().strip() == "0", (tmp_path / "deploy.log").read_text()
    dep = json.loads((tmp_path / "deploy.json").read_text())
    srv = json.loads((tmp_path / "serve.json").read_text())
    assert srv["outcome"] in ("success", "timeout") and dep["outcome"] == srv["outcome"], (dep["outcome"], srv)
    msgs = _closed_log(tmp_path / "deploy.mcap")
    cycles = [m for t, _, m in msgs if t == "/jppd/cycle"]
    late = [m for t, _, m in msgs if t == "/jppd/late_step"]
    assert [c["heartbeat"] for c in cycles] == list(range(1, len(cycles) + 1)) and len(cycles) == dep["cycles"]
    sources = Counter(c["source"] for c in cycles)
    assert dict(Counter(m["stage"] for m in late)) == dep["overruns_by_stage"]  # realtime: late steps are never sent
    assert all(c["overrun_stage"] is None for c in cycles)
    for kind in ("deadline_hold", "deadline_brake"):
        assert dep["counts"].get(kind, 0) == sources[kind]
    assert dep["counts"].get("deadline_overrun", 0) == sources["deadline_hold"] + sources["deadline_brake"]
    assert dep["steps"] == sum(c["started"] for c in cycles) == sources["cycle"] + len(late)
    times = np.array([c["cycle_s"] for c in cycles if c["source"] == "cycle"] + [m["cycle_s"] for m in late]) * 1e3
    q = [round(float(x)) for x in np.percentile(times, [10, 50, 90])] if times.size else []
    print(f"\nrealtime JPPD over DDS ({dep['planner_latency'] or dep['late_planner_latency']}): "
          f"outcome {dep['outcome']}, {dep['cycles']} cycles, {dep['steps']} steps, "
          f"{len(late)} overran ({dep['overruns_by_stage']}), commands by source {dict(sources)}; "
          f"step time p10/p50/p90 {q} ms, max {times.max() if times.size else float('nan'):.0f} ms "
          f"(period 100 ms); transport {dep['transport_latency']}; load {os.getloadavg()}")
