"""Every deployed cycle to MCAP with ROS 2 schemas, flushed per cycle, closed on exit or SIGINT.

Channels (``ros2msg`` schemas from ``ros2types``, CDR payloads; ``json`` for JPPD's own records):

    /scan /odom /amcl_pose /goal_pose   the inputs of the cycle (scan only when new)
    /cmd_vel (geometry_msgs/msg/Twist)  the command sent, body frame
    /cmd_vel_heartbeat (std_msgs/msg/UInt64)
    /plan (nav_msgs/msg/Path)           the selected plan, map frame
    /predicted_futures (visualization_msgs/msg/MarkerArray)
    /jppd/cycle (json)                  heartbeat, stamp, source, overrun stage, filter status, slack,
                                        braked_by, events, stage timings, tracks (map frame), the step's
                                        own command (planning frame)
    /jppd/late_step (json)              a step that finished past its deadline (never sent)

The two JSON channels are JSON text (schema encoding ``jsonschema``), not ROS 2 CDR: read them with
``mcap``'s reader (``json.loads(message.data)``) or ``read_log``; ``ros2_only`` copies the ROS 2
channels alone for ``rosbags``' ``AnyReader``, which does not open a file with JSON channels.

Topic names are the config's. The file starts with a ``jppd_deploy`` metadata record (the deploy
file, the scenario text, the overrides, the seed) so ``jppd replay`` rebuilds the stack. The
writer writes no chunks (records go straight to the file) and flushes after each cycle: a
killed process leaves every finished cycle readable (``jppd replay`` reports where it stops).
Needs ``jppd[mcap]``.

``EpisodeMcapLog`` writes one ``jppd run --mcap`` episode in the same format (metadata ``writer``:
``jppd run``).
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any

import numpy as np

from jppd_core.deploy import ros2types as R

JSON_SCHEMA = json.dumps({"type": "object"}).encode()


class McapLog:
    """The log of one deployment ``dc``; ``scenario_text`` (default: the scenario file's text) and
    ``writer`` (the program that wrote it) go into the ``jppd_deploy`` metadata record."""

    def __init__(self, path: str, dc: Any, scenario_text: str | None = None, writer: str = "jppd deploy"):
        from mcap.writer import CompressionType, Writer

        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.dc = dc
        self._f = open(self.path, "wb")
        self._w = Writer(self._f, use_chunking=False, compression=CompressionType.NONE)
        self._w.start(profile="ros2", library=writer)
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self._seq = 0
        self._closed = False
        topics = dc.topics
        self.topic = dict(topics)
        scen_text = Path(dc.scenario_path).read_text() if scenario_text is None else scenario_text
        self._w.add_metadata("jppd_deploy", {
            "writer": writer, "config": str(dc.path), "scenario_path": str(dc.scenario_path),
            "scenario_text": scen_text, "overrides": json.dumps(list(dc.overrides)), "seed": str(dc.seed), "transport": dc.transport,
            "mode": dc.mode, "topics": json.dumps(topics), "frames": json.dumps(dc.frames.__dict__),
            "goal": json.dumps(dc.goal), "ros2_distro": R.DISTRO})
        self._f.flush()

    def _channel(self, topic: str, typename: str | None) -> int:
        if topic in self._channels:
            return self._channels[topic]
        if typename is None:  # json
            sid = self._schemas.get("json") or self._w.register_schema("jppd", "jsonschema", JSON_SCHEMA)
            self._schemas["json"] = sid
            cid = self._w.register_channel(topic, "json", sid)
        else:
            if typename not in self._schemas:
                self._schemas[typename] = self._w.register_schema(typename, "ros2msg", R.msgdef(typename).encode())
            cid = self._w.register_channel(topic, "cdr", self._schemas[typename])
        self._channels[topic] = cid
        return cid

    def _put(self, topic: str, typename: str | None, data: bytes, log_ns: int, pub_ns: int) -> None:
        self._seq += 1
        self._w.add_message(self._channel(topic, typename), log_time=log_ns, data=data, publish_time=pub_ns,
                            sequence=self._seq)

    def _ros(self, role: str, msg: Any, log_ns: int, pub_ns: int) -> None:
        self._put(self.topic[role], msg.__msgtype__, R.serialize(msg), log_ns, pub_ns)

    def tick(self, tick: Any, builder: Any) -> None:
        if self._closed:
            return
        log_ns = int(tick.wall * 1e9)
        pub_ns = max(int(round(tick.stamp * 1e9)), 0)
        mp = self.dc.frames.map
        if tick.new_scan and builder.scan is not None:
            self._ros("scan", R.laser_scan(builder.scan), log_ns, pub_ns)
        if builder.odom is not None:
            self._ros("odom", R.odometry(builder.odom), log_ns, pub_ns)
        if builder.pose is not None:
            self._ros("pose", R.pose_with_covariance(builder.pose), log_ns, pub_ns)
        if builder.goal is not None:
            self._ros("goal", R.pose_stamped(builder.goal), log_ns, pub_ns)
        self._ros("cmd_vel", R.twist(tick.twist), log_ns, pub_ns)
        self._ros("heartbeat", R.uint64(tick.heartbeat), log_ns, pub_ns)
        record: dict[str, Any] = {"heartbeat": tick.heartbeat, "stamp": tick.stamp, "wall": tick.wall,
                                  "source": tick.source, "started": tick.started, "new_scan": tick.new_scan,
                                  "overrun_stage": tick.overrun_stage, "cycle_s": tick.cycle_s,
                                  "twist": [tick.twist.vx, tick.twist.vy, tick.twist.wz]}
        r = tick.step
        if r is not None:
            frame = r.observation.frame
            for role, msg in R.step_messages(r, mp):
                self._ros(role, msg, log_ns, pub_ns)
            tr = r.tracks
            record.update({
                "command": [r.command.vx, r.command.vy, r.command.yaw_rate],
                "nominal": [r.nominal.vx, r.nominal.vy, r.nominal.yaw_rate],
                "filter_status": r.filter.status, "slack": float(r.filter.slack), "braked_by": list(r.braked_by),
                "events": [e.as_dict() for e in r.events], "timings": r.latencies.as_dict(),
                "tracks": {"ids": tr.ids.tolist(), "positions": frame.points_to_world(tr.positions).tolist()
                           if tr.count else [], "velocities": frame.vectors_to_world(tr.velocities).tolist()
                           if tr.count else []},
            })
        self._put("/jppd/cycle", None, json.dumps(record).encode(), log_ns, pub_ns)
        self._f.flush()

    def late_step(self, stamp: float, result: Any, stage: str, cycle_s: float) -> None:
        if self._closed:
            return
        rec = {"stamp": stamp, "stage": stage, "cycle_s": cycle_s,
               "command": [result.command.vx, result.command.vy, result.command.yaw_rate],
               "timings": result.latencies.as_dict()}
        ns = max(int(round(stamp * 1e9)), 0)
        self._put("/jppd/late_step", None, json.dumps(rec).encode(), ns, ns)
        self._f.flush()

    def close(self, report: Any = None) -> None:
        if self._closed:
            return
        self._closed = True
        if report is not None:
            self._w.add_metadata("jppd_report", {
                "outcome": str(report.outcome), "counts": json.dumps(report.counts),
                "overruns": json.dumps(report.overruns), "steps": str(report.steps)})
        self._w.finish()
        self._f.close()


class EpisodeMcapLog:
    """One ``jppd run --mcap`` episode in ``jppd deploy --log``'s format, one record set per cycle.

    Each closed-loop cycle is logged as a lockstep deployment logs its cycle: the observation as the
    wire carries it (``robot_sim.sensor_messages``: float32 scan in the base frame, odometry,
    localization, goal), the command as the body-frame Twist with its heartbeat, the plan, the
    futures and ``/jppd/cycle``. The metadata holds the scenario as it ran (every key resolved, the
    overrides applied) and the episode seed. The robot-free warm-up is not logged, and the
    simulator's cycle saw the float64 scan and the detections, so ``jppd replay`` refuses these
    logs (``writer: jppd run``).

    Args:
        path: the ``.mcap`` file (its folder is created).
        scenario: the validated scenario the episode plays.
        scenario_file: the scenario file it was read from (recorded as given).
        episode_seed: the episode's seed (world and component streams).
    """

    def __init__(self, path: str | Path, scenario: Any, scenario_file: str, episode_seed: int):
        import yaml

        from jppd_core.deploy.config import DeployConfig

        dc = DeployConfig(path=str(scenario_file), scenario_path=str(scenario_file), scenario=scenario,
                          seed=int(episode_seed), mode="lockstep", log=str(path))
        text = yaml.safe_dump(scenario.model_dump(mode="json"), sort_keys=False)
        self.frames = dc.frames
        self.log = McapLog(str(path), dc, scenario_text=text, writer="jppd run")
        self.steps = 0
        self.outcome: str | None = None

    def step(self, result: Any) -> None:
        """Log one ``ClosedLoop.step`` result (its observation, command, plan, futures, filter)."""
        from jppd_core.deploy.messages import body_twist
        from jppd_core.deploy.robot_sim import sensor_messages
        from jppd_core.deploy.runtime import Tick

        obs = result.observation
        self.steps += 1
        stamp = float(obs.stamp)
        goal = obs.frame.points_to_world(obs.goal.position)
        inputs = sensor_messages(obs, stamp, goal, self.frames, self.steps)
        twist = body_twist(result.command, obs.frame, obs.robot.heading + obs.frame.yaw)
        self.log.tick(Tick(self.steps, time.time(), stamp, twist, "cycle", result, cycle_s=result.latencies.cycle,
                           started=True, new_scan=obs.scan is not None), inputs)
        self.outcome = result.outcome or self.outcome

    def close(self) -> None:
        """Write the ``jppd_report`` record (outcome, steps) and the footer."""
        from jppd_core.deploy.runtime import Report

        self.log.close(Report(outcome=self.outcome or "stopped", steps=self.steps))


def read_log(path: str) -> tuple[dict[str, str], list[tuple[str, str | None, Any]], int | None, str | None]:
    """(the jppd_deploy metadata, [(topic, ros type or None for json, decoded message)] in file
    order, the byte offset where reading stopped on a malformed or truncated file (else None), why).

    Reads the records one by one (``mcap.stream_reader``) so that a file without its footer (a
    killed writer) gives every complete record before the cut.
    """
    from mcap.records import Channel, Message, Metadata, Schema
    from mcap.stream_reader import StreamReader

    meta: dict[str, str] = {}
    schemas: dict[int, Any] = {}
    channels: dict[int, Any] = {}
    out: list[tuple[str, str | None, Any]] = []
    with open(path, "rb") as f:
        reader = StreamReader(f, skip_magic=False)
        offset = None
        why = None
        try:
            for rec in reader.records:
                if isinstance(rec, Schema):
                    schemas[rec.id] = rec
                elif isinstance(rec, Channel):
                    channels[rec.id] = rec
                elif isinstance(rec, Metadata) and rec.name == "jppd_deploy":
                    meta = dict(rec.metadata)
                elif isinstance(rec, Message):
                    ch = channels[rec.channel_id]
                    if ch.message_encoding == "json":
                        out.append((ch.topic, None, json.loads(rec.data)))
                    else:
                        name = schemas[ch.schema_id].name
                        out.append((ch.topic, name, R.deserialize(rec.data, name)))
        except Exception as exc:  # truncated or malformed: keep what was read, say where
            offset = f.tell()
            why = f"{type(exc).__name__}: {exc}"
    return meta, out, offset, why


def ros2_only(src: str, dst: str) -> int:
    """Copy the ROS 2 (CDR) channels of log ``src`` to ``dst``, without the JSON ones; returns the
    messages copied. ``rosbags``' ``AnyReader`` stops at the JSON channels' ``jsonschema`` schema
    encoding; it opens the copy (records, times and payloads unchanged)."""
    from mcap.reader import make_reader
    from mcap.writer import CompressionType, Writer

    Path(dst).parent.mkdir(parents=True, exist_ok=True)
    schemas: dict[int, int] = {}
    channels: dict[int, int] = {}
    n = 0
    with open(src, "rb") as f, open(dst, "wb") as g:
        w = Writer(g, compression=CompressionType.NONE)
        w.start(profile="ros2", library="jppd ros2_only")
        for schema, ch, m in make_reader(f).iter_messages(log_time_order=False):
            if ch.message_encoding != "cdr":
                continue
            if schema.id not in schemas:
                schemas[schema.id] = w.register_schema(schema.name, schema.encoding, schema.data)
            if ch.id not in channels:
                channels[ch.id] = w.register_channel(ch.topic, ch.message_encoding, schemas[schema.id], ch.metadata)
            w.add_message(channels[ch.id], log_time=m.log_time, data=m.data, publish_time=m.publish_time,
                          sequence=m.sequence)
            n += 1
        w.finish()
    return n


def to_array(x: Any) -> np.ndarray:
    return np.asarray(x, float)
