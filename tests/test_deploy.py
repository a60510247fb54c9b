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


class _Recording:
    """A transport that keeps, as ROS 2 messages, every input the robot side sent and every message
    the runtime published (``ros2types``, as ``dds.DeployNode`` puts them on the wire)."""

    def __init__(self, inner, map_frame: str):
        from jppd_core.deploy import ros2types as R

        self.inner, self.map_frame, self.R = inner, map_frame, R
        self.lockstep = inner.lockstep
        self.sent: dict[str, list] = {}

    def _keep(self, role, msg):
        self.sent.setdefault(role, []).append(msg)

    def receive(self, timeout_s):
        f = self.inner.receive(timeout_s)
        if f is not None:
            R = self.R
            for role, m, conv in (("scan", f.scan, R.laser_scan), ("odom", f.odom, R.odometry),
                                  ("pose", f.pose, R.pose_with_covariance), ("goal", f.goal, R.pose_stamped)):
                if m is not None:
                    self._keep(role, conv(m))
        return f

    def send(self, twist, heartbeat, result):
        self._keep("cmd_vel", self.R.twist(twist))
        self._keep("heartbeat", self.R.uint64(heartbeat))
        if result is not None:
            for role, msg in self.R.step_messages(result, self.map_frame):
                self._keep(role, msg)
        self.inner.send(twist, heartbeat, result)

    def finished(self):
        return self.inner.finished()

    def close(self):
        self.inner.close()


def _differences(got, want, typename: str, where: str = "") -> list[str]:
    """Field-by-field differences of a decoded message ``got`` from the ``rosbags`` message ``want``."""
    from jppd_core.deploy import ros2types as R

    out = []
    for name, (node, spec) in R.typestore().fielddefs[typename][1]:
        a, b, at = getattr(got, name), getattr(want, name), f"{where}.{name}"
        node = int(node)
        if node == 2:
            out += _differences(a, b, spec, at)
        elif node in (3, 4) and int(spec[0][0]) == 2:
            if len(a) != len(b):
                out.append(f"{at}: {len(a)} elements, sent {len(b)}")
            else:
                for i, (x, y) in enumerate(zip(a, b)):
                    out += _differences(x, y, spec[0][1], f"{at}[{i}]")
        elif node in (3, 4):  # uint8[] may decode as bytes
            a, b = (np.frombuffer(x, np.uint8) if isinstance(x, bytes) else np.asarray(x) for x in (a, b))
            if not np.array_equal(a, b):
                out.append(f"{at}: {a[:4]}..., sent {b[:4]}...")
        elif a != b:
            out.append(f"{at}: {a!r}, sent {b!r}")
    return out


@pytest.mark.needs("filterpy", "osqp", "mcap", "mcap_ros2", "rosbags")
def test_every_ros2_channel_reads_back_as_sent(tmp_path):
    """Every ROS 2 channel of a log decodes (mcap-ros2-support on the log; rosbags' AnyReader on its
    ROS 2-only copy) into messages equal field by field to those sent; /jppd/cycle is JSON."""
    from mcap.reader import make_reader
    from mcap_ros2.reader import read_ros2_messages
    from rosbags.highlevel import AnyReader

    from jppd_core.deploy.cli import build
    from jppd_core.deploy.config import TOPICS
    from jppd_core.deploy.mcap_log import McapLog, ros2_only
    from jppd_core.deploy.robot_sim import RobotSim
    from jppd_core.deploy.runtime import Runtime, SimTransport

    dc = load_deploy(str(SHORT), log=str(tmp_path / "run.mcap"))
    ep = dc.scenario.episode
    _, cycle, builder = build(dc)
    rec = _Recording(SimTransport(RobotSim(dc.scenario, dc.seed, dc.frames)), dc.frames.map)
    rt = Runtime(cycle, builder, rec, ep.control_period, ep.history_steps, dc.seed, log=McapLog(dc.log, dc))
    rep = rt.run(max_cycles=12, install_sigint=False)
    assert rep.steps == 12 and set(rec.sent) == set(TOPICS)  # every role, plans included
    typ = {dc.topics[role]: (role, t) for role, (_, t) in TOPICS.items()}

    decoded: dict[str, list] = {}
    for m in read_ros2_messages(dc.log, topics=list(typ)):  # the JSON channels have no ROS 2 decoder
        decoded.setdefault(m.channel.topic, []).append(m.ros_msg)
    copy = tmp_path / "run_ros2.mcap"
    n_copied = ros2_only(dc.log, str(copy))
    by_rosbags: dict[str, list] = {}
    with AnyReader([copy]) as reader:
        for conn, _, raw in reader.messages():
            by_rosbags.setdefault(conn.topic, []).append(reader.deserialize(raw, conn.msgtype))
    assert set(decoded) == set(by_rosbags) == set(typ)
    assert n_copied == sum(len(v) for v in decoded.values())
    for topic, (role, typename) in typ.items():
        want = rec.sent[role]
        for name, got in (("mcap-ros2-support", decoded[topic]), ("rosbags", by_rosbags[topic])):
            assert len(got) == len(want), (name, topic, len(got), len(want))
            for i, (g, w) in enumerate(zip(got, want)):
                assert not _differences(g, w, typename), (name, topic, i, _differences(g, w, typename)[:3])
    with open(dc.log, "rb") as f:  # the JSON channels: JSON text, not CDR
        reader = make_reader(f)
        cycles = [json.loads(m.data) for _, ch, m in reader.iter_messages(topics=["/jppd/cycle"])]
        enc = {ch.topic: ch.message_encoding for ch in reader.get_summary().channels.values()}
    assert enc["/jppd/cycle"] == "json" and all(enc[t] == "cdr" for t in typ)
    assert [c["heartbeat"] for c in cycles] == [h.data for h in rec.sent["heartbeat"]]


def test_drop_sensors_bad_input_one_line_each(capsys):
    rc = cli.main(["sim-serve", str(SHORT), "--drop-sensors", "5:0"])  # ci_short.yaml is lockstep
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 2, err
    assert "found '5:0'" in err[0] and "START[:CYCLES]" in err[0]
    assert "--mode realtime" in err[1]


@pytest.mark.needs("filterpy", "osqp", "mcap", "rosbags")
def test_sim_transport_opens_no_network_socket(tmp_path):
    """SAFETY.md rule 9: a deployment with transport sim (log included) opens no network socket at
    all: this process's inet sockets, listed with psutil every 20 ms while the cycles run, are the
    ones it had before. Skipped where the platform does not list a process's sockets."""
    import socket

    from jppd_core.deploy.cli import run_deploy

    psutil = pytest.importorskip("psutil")
    me = psutil.Process()

    def sockets() -> set:
        return {(c.fd, c.type, c.laddr, c.status) for c in me.net_connections(kind="inet")}

    probe = socket.socket(socket.AF_INET, socket.SOCK_STREAM)  # can psutil see this process's sockets here?
    try:
        probe.bind(("127.0.0.1", 0))
        probe.listen(1)
        try:
            listed = any(c.laddr == probe.getsockname() and c.status == psutil.CONN_LISTEN
                         for c in me.net_connections(kind="inet"))
        except (psutil.AccessDenied, NotImplementedError, OSError) as exc:
            pytest.skip(f"cannot list sockets here ({exc})")
        if not listed:
            pytest.skip("psutil does not list this process's listening sockets here")
    finally:
        probe.close()
    before = sockets()
    seen: set = set()
    samples = 0
    done = threading.Event()

    def sample() -> None:
        nonlocal samples
        while not done.is_set():
            seen.update(sockets() - before)
            samples += 1
            time.sleep(0.02)

    sampler = threading.Thread(target=sample, daemon=True)
    sampler.start()
    try:
        s = run_deploy(load_deploy(str(SHORT), mode="realtime", max_cycles=10, log=str(tmp_path / "run.mcap")))
    finally:
        done.set()
        sampler.join(timeout=5)
    assert s["steps"] == 10 and samples >= 10, (s["steps"], samples)  # 18 realtime cycles: sampled throughout
    assert not seen, seen
