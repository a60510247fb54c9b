"""jppd deploy against the in-process simulator (issue 23): deadlines, MCAP log, replay, bad input."""

from __future__ import annotations

import json
import threading
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from jppd_core import cli
from jppd_core.deploy.config import load_deploy

ROOT = Path(__file__).resolve().parents[1]
SHORT = ROOT / "scenarios" / "deploy" / "ci_short.yaml"


def _deploy_file(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "deploy.yaml"
    p.write_text(f"scenario: {ROOT / 'scenarios' / 'jppd_cbf_deployment.yaml'}\n" + text)
    return p


def test_bad_deploy_file_one_line_per_problem(tmp_path, capsys):
    p = _deploy_file(tmp_path, (
        "topics:\n  scan: {name: '', type: sensor_msgs/msg/LaserScan}\n"
        "  odom: {name: /odom, type: nav_msgs/msg/Odometryy}\n"
        "frames: {base: base_link, scan: laser}\n"
        "goal: [40.0, 1.0]\n"))
    rc = cli.main(["deploy", str(p)])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2
    assert len(err) == 4, err
    assert "topics.scan.name" in err[0] and "expected a topic name" in err[0]
    assert "topics.odom.type" in err[1] and "nav_msgs/msg/Odometry " in err[1]
    assert "frames.scan" in err[2] and "base frame" in err[2]
    assert "goal" in err[3] and "inside the map" in err[3]
    assert all(line.startswith(str(p)) for line in err)
    assert "Traceback" not in "".join(err)


@pytest.mark.needs("filterpy", "osqp")
def test_deploy_in_process_reaches_goal(tmp_path):
    from jppd_core.deploy.cli import run_deploy

    s = run_deploy(load_deploy(str(SHORT)))
    assert s["outcome"] == "success"
    sources = {c[5] for c in s["commands"]}
    assert sources <= {"warm_up", "cycle", "deadline_overrun"}
    beats = [c[0] for c in s["commands"]]
    assert beats == list(range(1, len(beats) + 1))  # one heartbeat per command


class _SlowCycle:
    """A ControlCycle whose steps take ``delays[i]`` seconds (the planner overrunning)."""

    def __init__(self, cycle, delays):
        self._cycle, self._delays = cycle, list(delays)

    def __getattr__(self, name):
        return getattr(self._cycle, name)

    def step(self, obs, pose=None):
        r = self._cycle.step(obs, pose)
        delay = self._delays.pop(0) if self._delays else 0.0
        time.sleep(delay)
        lat = replace(r.latencies, planner=r.latencies.planner + delay)
        return replace(r, latencies=lat)


@pytest.mark.needs("filterpy", "osqp")
def test_deadline_holds_once_then_brakes(tmp_path):
    """A step past its deadline is never waited for: the last filtered command once, then stop;
    the overrun is counted with the planner as its stage."""
    from jppd_core.deploy.cli import build
    from jppd_core.deploy.robot_sim import RobotSim
    from jppd_core.deploy.runtime import Runtime, SimTransport

    dc = load_deploy(str(SHORT), mode="realtime")
    ep = dc.scenario.episode
    _, cycle, builder = build(dc)
    # 8 warm-up cycles have no step; steps 0-14 on time, step 15 takes 3.5 periods
    slow = _SlowCycle(cycle, [0.0] * 15 + [3.5 * ep.control_period])
    transport = SimTransport(RobotSim(dc.scenario, dc.seed, dc.frames), lockstep=False,
                             realtime_period=ep.control_period)
    rt = Runtime(slow, builder, transport, ep.control_period, ep.history_steps, dc.seed)
    t0 = time.monotonic()
    rep = rt.run(max_cycles=20, install_sigint=False)
    ticks = rep.ticks
    idx = [i for i, k in enumerate(ticks) if k.source.startswith("deadline")]
    assert idx, [k.source for k in ticks]
    first = ticks[idx[0]]
    assert first.source == "deadline_hold"
    assert first.twist == ticks[idx[0] - 1].twist  # the last filtered command re-sent once
    assert all(ticks[i].source == "deadline_brake" and ticks[i].twist.as_array().tolist() == [0, 0, 0]
               for i in idx[1:])
    assert len(idx) >= 3
    assert rep.overruns.get("planner") == 1
    # the tick rate under a slow step is wall time: printed here, measured in docs/deploy.md
    walls = [k.wall for k in ticks[idx[0]:idx[-1] + 1]]
    print(f"\nlongest gap between ticks while the step overran: {max(np.diff(walls)) * 1e3:.0f} ms "
          f"(period {ep.control_period * 1e3:.0f} ms); run {time.monotonic() - t0:.1f} s")


@pytest.mark.needs("filterpy", "osqp", "mcap", "mcap_ros2", "rosbags")
def test_mcap_round_trip_and_replay(tmp_path, capsys):
    """The log reads back through mcap-ros2-support into the same messages; replay reproduces the
    commands exactly; a truncated copy is reported with its byte offset (exit 2)."""
    from mcap_ros2.reader import read_ros2_messages

    log = tmp_path / "run.mcap"
    out = tmp_path / "run.json"
    assert cli.main(["deploy", str(SHORT), "--log", str(log), "--json", str(out)]) == 0
    summary = json.loads(out.read_text())
    topics = ["/scan", "/odom", "/amcl_pose", "/goal_pose", "/cmd_vel", "/cmd_vel_heartbeat", "/plan",
              "/predicted_futures"]
    got: dict[str, list] = {t: [] for t in topics}
    for m in read_ros2_messages(str(log), topics=topics):
        got[m.channel.topic].append(m.ros_msg)
    cmds = summary["commands"]
    assert len(got["/cmd_vel"]) == len(cmds)
    for ros, c in zip(got["/cmd_vel"], cmds):
        assert (ros.linear.x, ros.linear.y, ros.angular.z) == (c[2], c[3], c[4])
    assert [h.data for h in got["/cmd_vel_heartbeat"]] == [c[0] for c in cmds]
    assert len(got["/scan"]) == len(cmds) and len(got["/scan"][0].ranges) == 450
    assert got["/scan"][0].header.frame_id == "base_link" and got["/odom"][0].child_frame_id == "base_link"
    assert len(got["/plan"]) == summary["steps"] and got["/plan"][0].header.frame_id == "map"
    capsys.readouterr()
    assert cli.main(["replay", str(log)]) == 0
    line = capsys.readouterr().out
    assert f"{summary['steps']} steps, 0 commands differ" in line
    cut = tmp_path / "cut.mcap"
    data = log.read_bytes()
    cut.write_bytes(data[: len(data) * 2 // 3])
    assert cli.main(["replay", str(cut)]) == 2
    io = capsys.readouterr()
    assert f"truncated or malformed at byte {len(data) * 2 // 3}" in io.err
    assert "0 commands differ" in io.out


@pytest.mark.needs("filterpy", "osqp", "mcap", "rosbags")
def test_sigint_closes_the_log(tmp_path):
    """SIGINT (the runtime's stop) ends the run after the cycle in progress; the file has its footer."""
    from mcap.reader import make_reader

    from jppd_core.deploy.cli import run_deploy

    dc = load_deploy(str(SHORT), mode="realtime", log=str(tmp_path / "x.mcap"))
    import signal as _signal

    timer = threading.Timer(4.0, lambda: _signal.raise_signal(_signal.SIGINT))
    timer.start()
    try:
        s = run_deploy(dc)
    finally:
        timer.cancel()
    assert s["outcome"] in ("interrupted", "success")
    with open(tmp_path / "x.mcap", "rb") as f:
        summary = make_reader(f).get_summary()  # needs the footer and summary: a clean close
    assert summary is not None and summary.statistics.message_count > 0


def test_unlisted_plugin_refused(tmp_path, capsys):
    p = _deploy_file(tmp_path, "plugins: [cbf]\n")  # the scenario's tracker kalman is not listed
    assert cli.main(["deploy", str(p)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 2 and "stack.tracker.type: 'kalman'" in err[0] and "stack.planner.type: 'jppd'" in err[1]
