"""ROS 2 on the wire without a ROS install: Cyclone DDS with the ROS 2 type and topic naming.

A topic ``/scan`` of ``sensor_msgs/msg/LaserScan`` is the DDS topic ``rt/scan`` of type
``sensor_msgs::msg::dds_::LaserScan_`` (what rmw_cyclonedds uses), so a ROS 2 graph on
rmw_cyclonedds in the same domain sees these endpoints. The IDL classes are built from the same
field definitions (``rosbags``' ROS 2 Jazzy store) as the MCAP schemas (``ros2types``).

Loopback (SAFETY.md rule 9): with ``ros2.interface`` null the participant uses 127.0.0.1 only,
multicast off, unicast discovery to the local peers (``ParticipantIndex auto``). Cyclone DDS binds
its receive sockets to every address whatever the interface setting (upstream issues
eclipse-cyclonedds/cyclonedds#1923 and #2090), so loopback-only is enforced by the network
namespace: a deploy or sim-serve without an interface refuses to start where an interface other
than loopback is up, and says how to run both sides in one private namespace (docs/deploy.md).
Naming an interface (a real robot) uses it, with multicast discovery as ROS 2 does.

QoS, as Nav2 uses them: scans best effort (SensorDataQoS) in realtime mode, reliable in lockstep
mode; odometry, localization, commands, heartbeat, plan and futures reliable keep-last; the
goal reliable keep-last 1.

Needs the extra ``jppd[ros2]``.
"""

from __future__ import annotations

import dataclasses
import os
import time
import types
from functools import lru_cache
from typing import Any

import numpy as np

from jppd_core import errors
from jppd_core.deploy import ros2types as R
from jppd_core.deploy.messages import SensorFrame, TwistMsg

STATUS_TOPIC = "/jppd/sim_status"  # std_msgs/msg/String from sim-serve: "running" / "done:<outcome>"


def dds_topic(name: str) -> str:
    return "rt" + name


def dds_type(typename: str) -> str:
    pkg, kind, name = typename.split("/")
    return f"{pkg}::{kind}::dds_::{name}_"


def cyclone_xml(interface: str | None) -> str:
    if interface is None:
        return ("<CycloneDDS><Domain id=\"any\"><General><Interfaces><NetworkInterface address=\"127.0.0.1\"/>"
                "</Interfaces><AllowMulticast>false</AllowMulticast></General><Discovery>"
                "<ParticipantIndex>auto</ParticipantIndex><MaxAutoParticipantIndex>32</MaxAutoParticipantIndex>"
                "<Peers><Peer address=\"127.0.0.1\"/></Peers></Discovery></Domain></CycloneDDS>")
    attr = "address" if interface[:1].isdigit() else "name"
    return (f"<CycloneDDS><Domain id=\"any\"><General><Interfaces><NetworkInterface {attr}=\"{interface}\"/>"
            "</Interfaces></General></Domain></CycloneDDS>")


def check_loopback(interface: str | None) -> None:
    """Refuse a loopback transport where Cyclone's any-address sockets would face a network."""
    if interface is not None:
        return
    from jppd_core.net_isolation import interfaces_up

    others = sorted(n for n, lo in interfaces_up().items() if not lo)
    if others:
        raise errors.UserError(
            f"ros2.interface: null (loopback only) but interfaces {', '.join(others)} are up, and Cyclone DDS binds its "
            f"receive sockets to every address; expected both sides in one private network namespace "
            f"(unshare --user --map-root-user --net -- python -m jppd_core.net_isolation bash -c 'jppd sim-serve ... & "
            f"jppd deploy ...'), or ros2.interface naming the interface to use (docs/deploy.md)")


# ---------------------------------------------------------------- IDL classes from the type store
def _idl_field(node: int, spec: Any) -> Any:
    from cyclonedds.idl import types as t

    prim = {"float32": t.float32, "float64": t.float64, "int8": t.int8, "uint8": t.uint8, "int16": t.int16,
            "uint16": t.uint16, "int32": t.int32, "uint32": t.uint32, "int64": t.int64, "uint64": t.uint64,
            "bool": bool, "string": str, "byte": t.uint8, "char": t.uint8}
    if node == 1:
        return prim[spec[0]]
    if node == 2:
        return idl_type(spec)
    inner = _idl_field(int(spec[0][0]), spec[0][1])
    if node == 3:
        return t.array[inner, spec[1]]
    return t.sequence[inner, spec[1]] if spec[1] else t.sequence[inner]


@lru_cache(maxsize=None)
def idl_type(typename: str) -> type:
    """The Cyclone DDS IDL class of a ROS 2 message type (``pkg::msg::dds_::Name_``)."""
    from cyclonedds.idl import IdlStruct

    fields = R.typestore().fielddefs[typename][1]
    annotations = {name: _idl_field(int(node), spec) for name, (node, spec) in fields}
    if not annotations:  # empty ROS messages carry one uint8 on the wire
        from cyclonedds.idl import types as t

        annotations = {"structure_needs_at_least_one_member": t.uint8}
    name = typename.split("/")[-1] + "_"
    cls = types.new_class(name, (IdlStruct,), {"typename": dds_type(typename)},
                          lambda ns: ns.update({"__annotations__": annotations}))
    return dataclasses.dataclass(cls)


def to_idl(msg: Any) -> Any:
    """A ``rosbags`` message as its IDL class instance."""
    cls = idl_type(msg.__msgtype__)
    values = {}
    for f in dataclasses.fields(cls):
        v = getattr(msg, f.name)
        if hasattr(v, "__msgtype__"):
            v = to_idl(v)
        elif isinstance(v, np.ndarray):
            v = v.tolist()
        elif isinstance(v, list):
            v = [to_idl(x) if hasattr(x, "__msgtype__") else x for x in v]
        values[f.name] = v
    return cls(**values)


def from_idl(obj: Any, typename: str) -> Any:
    """An IDL instance as the ``rosbags`` message of ``typename``."""
    ts = R.typestore()
    values = {}
    for name, (node, spec) in ts.fielddefs[typename][1]:
        v = getattr(obj, name)
        node = int(node)
        if node == 2:
            v = from_idl(v, spec)
        elif node in (3, 4):
            inner_node, inner = int(spec[0][0]), spec[0][1]
            if inner_node == 2:
                v = [from_idl(x, inner) for x in v]
            elif inner[0] in R._NP:
                v = np.asarray(v, dtype=R._NP[inner[0]])
        values[name] = v
    return ts.types[typename](**values)


# ---------------------------------------------------------------- one node
class Node:
    """A DDS participant with ROS 2 named readers and writers; latencies from source timestamps."""

    def __init__(self, domain_id: int, interface: str | None):
        check_loopback(interface)
        os.environ["CYCLONEDDS_URI"] = cyclone_xml(interface)
        from cyclonedds.domain import DomainParticipant

        self.dp = DomainParticipant(domain_id)
        self.readers: dict[str, Any] = {}
        self.writers: dict[str, Any] = {}
        self.types: dict[str, str] = {}
        self.latency: dict[str, list[float]] = {}

    def _qos(self, reliable: bool, depth: int) -> Any:
        from cyclonedds.core import Policy, Qos
        from cyclonedds.util import duration

        rel = Policy.Reliability.Reliable(duration(seconds=1)) if reliable else Policy.Reliability.BestEffort
        return Qos(rel, Policy.History.KeepLast(depth), Policy.Durability.Volatile)

    def _topic(self, name: str, typename: str) -> Any:
        from cyclonedds.topic import Topic

        self.types[name] = typename
        return Topic(self.dp, dds_topic(name), idl_type(typename))

    def reader(self, name: str, typename: str, reliable: bool = True, depth: int = 10) -> None:
        from cyclonedds.sub import DataReader

        self.readers[name] = DataReader(self.dp, self._topic(name, typename), self._qos(reliable, depth))

    def writer(self, name: str, typename: str, reliable: bool = True, depth: int = 10) -> None:
        from cyclonedds.pub import DataWriter

        self.writers[name] = DataWriter(self.dp, self._topic(name, typename), self._qos(reliable, depth))

    def publish(self, name: str, ros_msg: Any) -> None:
        self.writers[name].write(to_idl(ros_msg))

    def take(self, name: str) -> list[Any]:
        """The ``rosbags`` messages that arrived on ``name`` since the last take, oldest first."""
        samples = self.readers[name].take(N=256)
        now = time.time_ns()
        out = []
        lat = self.latency.setdefault(name, [])
        for s in samples:
            info = getattr(s, "sample_info", None)
            if info is not None and not getattr(info, "valid_data", True):
                continue
            if info is not None and getattr(info, "source_timestamp", None):
                lat.append((now - int(info.source_timestamp)) * 1e-9)
            out.append(from_idl(s, self.types[name]))
        return out

    def matched(self) -> bool:
        ok = all(len(w.get_matched_subscriptions()) > 0 for w in self.writers.values())
        return ok and all(len(r.get_matched_publications()) > 0 for r in self.readers.values())

    def wait_matched(self, timeout_s: float) -> float:
        t0 = time.monotonic()
        while not self.matched():
            if time.monotonic() - t0 > timeout_s:
                raise errors.UserError(f"ros2: no peer matched every topic within {timeout_s:.0f} s; expected the other "
                                       f"side running in the same domain and network namespace")
            time.sleep(0.01)
        return time.monotonic() - t0

    def latency_report(self) -> dict[str, dict[str, float]]:
        from jppd_core.deploy.runtime import latency_summary

        return {k: latency_summary(v) for k, v in sorted(self.latency.items()) if v}

    def close(self) -> None:
        self.readers.clear()
        self.writers.clear()
        self.dp = None


def _poll_sleep() -> None:
    time.sleep(0.0005)


# ---------------------------------------------------------------- the runtime's side
class DeployNode:
    """``runtime.Transport`` over DDS: scan, odometry, localization, goal in; Twist, heartbeat, plan,
    futures out."""

    def __init__(self, dc: Any, match_timeout_s: float = 30.0):
        self.dc = dc
        self.lockstep = dc.lockstep
        tp = dc.topics
        n = self.node = Node(dc.domain_id, dc.interface)
        n.reader(tp["scan"], "sensor_msgs/msg/LaserScan", reliable=dc.lockstep, depth=5)
        n.reader(tp["odom"], "nav_msgs/msg/Odometry")
        n.reader(tp["pose"], "geometry_msgs/msg/PoseWithCovarianceStamped")
        n.reader(tp["goal"], "geometry_msgs/msg/PoseStamped", depth=1)
        n.reader(STATUS_TOPIC, "std_msgs/msg/String")
        n.writer(tp["cmd_vel"], "geometry_msgs/msg/Twist")
        n.writer(tp["heartbeat"], "std_msgs/msg/UInt64")
        self._viz = {tp["plan"]: "nav_msgs/msg/Path", tp["futures"]: "visualization_msgs/msg/MarkerArray"}
        for name, typ in self._viz.items():
            n.writer(name, typ)
        self._status: str | None = None
        self._pending: dict[str, Any] = {}
        self.discovery_s: float | None = None
        self.match_timeout_s = match_timeout_s
        self._has_pose = False

    def _drain(self) -> None:
        tp, n = self.dc.topics, self.node
        for role, conv in (("scan", R.scan_from), ("odom", R.odom_from), ("pose", R.pose_from), ("goal", R.pose_from)):
            msgs = n.take(tp[role])
            if msgs:
                self._pending[role] = conv(msgs[-1])
                self._has_pose |= role == "pose"
        for m in n.take(STATUS_TOPIC):
            if m.data.startswith("done:"):
                self._status = m.data[5:]

    def receive(self, timeout_s: float) -> SensorFrame | None:
        if self.discovery_s is None:  # the robot side publishes after it matched us
            self.discovery_s = 0.0
        end = time.monotonic() + timeout_s
        while True:
            self._drain()
            scan = self._pending.get("scan")
            if scan is not None:
                # the same cycle's odometry and pose: wait for them briefly (several writers, no order)
                settle = time.monotonic() + (timeout_s if self.lockstep else 0.2 * self.dc.scenario.episode.control_period)
                while True:
                    odom, pose = self._pending.get("odom"), self._pending.get("pose")
                    have_odom = odom is not None and odom.stamp >= scan.stamp
                    have_pose = not self._has_pose or (pose is not None and pose.stamp >= scan.stamp)
                    if (have_odom and have_pose) or time.monotonic() > settle:
                        break
                    _poll_sleep()
                    self._drain()
                break
            if self._status is not None or time.monotonic() > end:
                break
            _poll_sleep()
        if not self._pending:
            return None
        p, self._pending = self._pending, {}
        return SensorFrame(p.get("scan"), p.get("odom"), p.get("pose"), p.get("goal"))

    def send(self, twist: TwistMsg, heartbeat: int, result: Any) -> None:
        tp, n = self.dc.topics, self.node
        n.publish(tp["cmd_vel"], R.twist(twist))
        n.publish(tp["heartbeat"], R.uint64(heartbeat))
        if result is not None:
            for role, msg in R.step_messages(result, self.dc.frames.map):
                n.publish(tp[role], msg)

    def finished(self) -> str | None:
        return self._status

    def latency_report(self) -> dict[str, Any]:
        return self.node.latency_report()

    def close(self) -> None:
        self.node.close()


# ---------------------------------------------------------------- the robot side: jppd sim-serve
def serve(dc: Any, match_timeout_s: float = 60.0, command_timeout_s: float = 30.0,
          drop_sensors: tuple[int, int | None] | None = None) -> dict[str, Any]:
    """Play the scenario's world as the robot: publish sensors each cycle, step with /cmd_vel.

    Lockstep: after publishing cycle k, wait for heartbeat k + 1 and its Twist, then step.
    Realtime: step every control period with the newest Twist (none yet: stop).
    ``drop_sensors`` (start cycle, cycles or None for the rest): a sensor-side fault, realtime
    only: from that cycle on no scan, odometry, localization or goal is published while the world
    keeps stepping with the newest command (the sensor side dying without the process ending).
    """
    from jppd_core.deploy.robot_sim import RobotSim
    from jppd_core.deploy.runtime import latency_summary

    tp, ep = dc.topics, dc.scenario.episode
    n = Node(dc.domain_id, dc.interface)
    n.writer(tp["scan"], "sensor_msgs/msg/LaserScan", reliable=True, depth=5)
    n.writer(tp["odom"], "nav_msgs/msg/Odometry")
    n.writer(tp["pose"], "geometry_msgs/msg/PoseWithCovarianceStamped")
    n.writer(tp["goal"], "geometry_msgs/msg/PoseStamped", depth=1)
    n.writer(STATUS_TOPIC, "std_msgs/msg/String")
    n.reader(tp["cmd_vel"], "geometry_msgs/msg/Twist", depth=100)
    n.reader(tp["heartbeat"], "std_msgs/msg/UInt64", depth=100)
    sim = RobotSim(dc.scenario, dc.seed, dc.frames)
    String = R.typestore().types["std_msgs/msg/String"]
    t0 = time.monotonic()
    discovery_s = n.wait_matched(match_timeout_s)
    time.sleep(0.2)  # the peer's own matching of our writers settles
    twist = TwistMsg.stop()
    heartbeat = 0
    round_trip: list[float] = []
    cycles = 0
    due = time.monotonic()
    outcome = None
    fault: dict[str, Any] | None = None
    if drop_sensors is not None:
        fault = {"kind": "drop_sensors", "start_cycle": drop_sensors[0], "cycles": drop_sensors[1],
                 "wall": None, "end_wall": None}
    try:
        while outcome is None:
            frame = sim.sense()
            sent = time.monotonic()
            if fault is not None and _dropped(cycles, drop_sensors):
                if fault["wall"] is None:  # the first frame withheld: when it would have gone out
                    fault["wall"] = time.time()
            else:
                if fault is not None and fault["wall"] is not None and fault["end_wall"] is None:
                    fault["end_wall"] = time.time()
                n.publish(tp["odom"], R.odometry(frame.odom))
                n.publish(tp["pose"], R.pose_with_covariance(frame.pose))
                n.publish(tp["goal"], R.pose_stamped(frame.goal))
                if frame.scan is not None:
                    n.publish(tp["scan"], R.laser_scan(frame.scan))
            if dc.lockstep:
                want = heartbeat + 1
                got = 0
                deadline = time.monotonic() + command_timeout_s
                while heartbeat < want or got < 1:
                    for m in n.take(tp["cmd_vel"]):
                        twist, got = R.twist_from(m), got + 1
                    for m in n.take(tp["heartbeat"]):
                        heartbeat = max(heartbeat, int(m.data))
                    if time.monotonic() > deadline:
                        outcome = "no_command"
                        break
                    if heartbeat < want or got < 1:
                        _poll_sleep()
                if outcome is not None:
                    break
                round_trip.append(time.monotonic() - sent)
            else:
                due += ep.control_period
                while time.monotonic() < due:
                    _poll_sleep()
                for m in n.take(tp["cmd_vel"]):
                    twist = R.twist_from(m)
                for m in n.take(tp["heartbeat"]):
                    heartbeat = max(heartbeat, int(m.data))
            outcome = sim.actuate(twist)
            cycles += 1
    finally:
        n.publish(STATUS_TOPIC, String(data=f"done:{outcome}"))
        time.sleep(0.3)  # let the last message reach the deploy side
        report = {"outcome": outcome, "cycles": cycles, "discovery_s": discovery_s,
                  "wall_s": time.monotonic() - t0, "latency": n.latency_report(),
                  "round_trip": latency_summary(round_trip),
                  "min_clearance_m": None if not np.isfinite(sim.min_clearance) else sim.min_clearance,
                  "final_position": sim.world.robot_position.tolist(), "goal": sim.goal.tolist()}
        if fault is not None:
            report["fault"] = fault
        n.close()
    return report


def _dropped(cycle: int, drop: tuple[int, int | None]) -> bool:
    start, count = drop
    return cycle >= start and (count is None or cycle < start + count)
