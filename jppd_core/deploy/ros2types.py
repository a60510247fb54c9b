"""The ROS 2 message types of a deployment (ROS 2 Jazzy definitions from ``rosbags``' type store).

One source for the MCAP schemas (``ros2msg`` text and CDR payloads) and the DDS types
(``dds.idl_type`` builds Cyclone DDS IDL classes from the same field definitions), so a log and
the wire carry the same layouts. Needs the extra ``jppd[mcap]`` (``rosbags``).
"""

from __future__ import annotations

import math
from functools import lru_cache
from typing import Any

import numpy as np

from jppd_core.deploy.messages import OdomMsg, PoseMsg, ScanMsg, TwistMsg, quaternion_to_yaw, yaw_to_quaternion  # noqa: F401

DISTRO = "ros2_jazzy"


@lru_cache(maxsize=1)
def typestore() -> Any:
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS2_JAZZY)


_BASE_DEFAULT = {"string": "", "bool": False, "float32": 0.0, "float64": 0.0}
_NP = {"float32": np.float32, "float64": np.float64, "uint8": np.uint8, "int8": np.int8, "int16": np.int16,
       "uint16": np.uint16, "int32": np.int32, "uint32": np.uint32, "int64": np.int64, "uint64": np.uint64,
       "bool": np.bool_}


def default(typename: str) -> Any:
    """A message of ``typename`` with every field zero / empty."""
    ts = typestore()
    fields = {}
    for name, (node, spec) in ts.fielddefs[typename][1]:
        fields[name] = _default_field(int(node), spec)
    return ts.types[typename](**fields)


def _default_field(node: int, spec: Any) -> Any:
    if node == 1:  # BASE
        base = spec[0]
        return _BASE_DEFAULT.get(base, 0)
    if node == 2:  # NAME
        return default(spec)
    inner_node, inner = int(spec[0][0]), spec[0][1]
    length = spec[1]
    if node == 3:  # ARRAY of fixed length
        if inner_node == 1 and inner[0] in _NP:
            return np.zeros(length, dtype=_NP[inner[0]])
        return [_default_field(inner_node, inner) for _ in range(length)]
    if inner_node == 1 and inner[0] in _NP:  # SEQUENCE
        return np.zeros(0, dtype=_NP[inner[0]])
    return []


def stamp(t: float) -> Any:
    T = typestore().types["builtin_interfaces/msg/Time"]
    sec = math.floor(t)
    nsec = int(round((t - sec) * 1e9))
    if nsec >= 1_000_000_000:
        sec, nsec = sec + 1, nsec - 1_000_000_000
    return T(sec=int(sec), nanosec=nsec)


def stamp_seconds(s: Any) -> float:
    """As ``messages.ros_time`` builds it (bit-equal round trip)."""
    return float(s.sec) + int(s.nanosec) * 1e-9


def header(t: float, frame_id: str) -> Any:
    return typestore().types["std_msgs/msg/Header"](stamp=stamp(t), frame_id=frame_id)


def _pose(x: float, y: float, yaw: float, q: tuple[float, float, float, float] | None = None) -> Any:
    T = typestore().types
    q = yaw_to_quaternion(yaw) if q is None else q
    return T["geometry_msgs/msg/Pose"](position=T["geometry_msgs/msg/Point"](x=x, y=y, z=0.0),
                                       orientation=T["geometry_msgs/msg/Quaternion"](x=q[0], y=q[1], z=q[2], w=q[3]))


def _yaw(pose: Any) -> float:
    q = pose.orientation
    return quaternion_to_yaw(q.x, q.y, q.z, q.w)


def _f32(x: float) -> float:
    """``x`` at float32 precision: a float32 field holds exactly what the wire (CDR) carries."""
    return float(np.float32(x))


def laser_scan(m: ScanMsg) -> Any:
    T = typestore().types
    n = len(m.ranges)
    return T["sensor_msgs/msg/LaserScan"](
        header=header(m.stamp, m.frame_id), angle_min=_f32(m.angle_min),
        angle_max=_f32(m.angle_min + m.angle_increment * max(n - 1, 0)), angle_increment=_f32(m.angle_increment),
        time_increment=0.0, scan_time=0.0, range_min=_f32(m.range_min), range_max=_f32(m.range_max),
        ranges=np.asarray(m.ranges, np.float32), intensities=np.zeros(0, np.float32))


def scan_from(ros: Any) -> ScanMsg:
    return ScanMsg(stamp_seconds(ros.header.stamp), ros.header.frame_id,
                   float(ros.angle_min), float(ros.angle_increment), float(ros.range_min), float(ros.range_max),
                   np.asarray(ros.ranges, np.float32))


def odometry(m: OdomMsg) -> Any:
    T = typestore().types
    msg = default("nav_msgs/msg/Odometry")
    msg.header = header(m.stamp, m.frame_id)
    msg.child_frame_id = m.child_frame_id
    msg.pose.pose = _pose(m.x, m.y, 0.0, (0.0, 0.0, m.qz, m.qw))
    msg.twist.twist = T["geometry_msgs/msg/Twist"](linear=T["geometry_msgs/msg/Vector3"](x=m.vx, y=m.vy, z=0.0),
                                                   angular=T["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=m.wz))
    return msg


def odom_from(ros: Any) -> OdomMsg:
    p, tw = ros.pose.pose, ros.twist.twist
    return OdomMsg(stamp_seconds(ros.header.stamp), ros.header.frame_id, ros.child_frame_id, float(p.position.x),
                   float(p.position.y), float(p.orientation.z), float(p.orientation.w), float(tw.linear.x),
                   float(tw.linear.y), float(tw.angular.z))


def pose_with_covariance(m: PoseMsg) -> Any:
    msg = default("geometry_msgs/msg/PoseWithCovarianceStamped")
    msg.header = header(m.stamp, m.frame_id)
    msg.pose.pose = _pose(m.x, m.y, 0.0, (0.0, 0.0, m.qz, m.qw))
    return msg


def pose_stamped(m: PoseMsg) -> Any:
    return typestore().types["geometry_msgs/msg/PoseStamped"](header=header(m.stamp, m.frame_id),
                                                             pose=_pose(m.x, m.y, 0.0, (0.0, 0.0, m.qz, m.qw)))


def pose_from(ros: Any) -> PoseMsg:
    p = ros.pose.pose if hasattr(ros.pose, "pose") else ros.pose
    return PoseMsg(stamp_seconds(ros.header.stamp), ros.header.frame_id, float(p.position.x), float(p.position.y),
                   float(p.orientation.z), float(p.orientation.w))


def twist(m: TwistMsg) -> Any:
    T = typestore().types
    return T["geometry_msgs/msg/Twist"](linear=T["geometry_msgs/msg/Vector3"](x=m.vx, y=m.vy, z=0.0),
                                        angular=T["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=m.wz))


def twist_from(ros: Any) -> TwistMsg:
    return TwistMsg(float(ros.linear.x), float(ros.linear.y), float(ros.angular.z))


def uint64(value: int) -> Any:
    return typestore().types["std_msgs/msg/UInt64"](data=int(value))


def path(t: float, frame_id: str, points: np.ndarray) -> Any:
    """nav_msgs/Path of (K, 2) map-frame points (heading along the path)."""
    T = typestore().types
    poses = []
    pts = np.asarray(points, float).reshape(-1, 2)
    for k, p in enumerate(pts):
        d = pts[min(k + 1, len(pts) - 1)] - pts[max(k - 1, 0)] if len(pts) > 1 else np.zeros(2)
        yaw = math.atan2(d[1], d[0]) if np.any(d) else 0.0
        poses.append(T["geometry_msgs/msg/PoseStamped"](header=header(t, frame_id), pose=_pose(float(p[0]), float(p[1]), yaw)))
    return T["nav_msgs/msg/Path"](header=header(t, frame_id), poses=poses)


def marker_array(t: float, frame_id: str, futures: np.ndarray | None, weights: np.ndarray | None,
                 max_lines: int = 64) -> Any:
    """visualization_msgs/MarkerArray: one LINE_STRIP per (sample, participant) future (map frame),
    alpha by the sample's weight; a DELETEALL first so old futures disappear."""
    T = typestore().types
    clear = default("visualization_msgs/msg/Marker")
    clear.header = header(t, frame_id)
    clear.ns = "jppd_futures"
    clear.action = 3  # DELETEALL
    markers = [clear]
    if futures is not None and futures.size:
        m_count, n_count = futures.shape[:2]
        w = np.asarray(weights, float) if weights is not None else np.full(m_count, 1.0 / m_count)
        for m in range(m_count):
            for n in range(n_count):
                if len(markers) > max_lines:
                    break
                mk = default("visualization_msgs/msg/Marker")
                mk.header = header(t, frame_id)
                mk.ns, mk.id, mk.type, mk.action = "jppd_futures", m * n_count + n, 4, 0  # LINE_STRIP, ADD
                mk.pose = _pose(0.0, 0.0, 0.0)
                mk.scale = T["geometry_msgs/msg/Vector3"](x=0.04, y=0.0, z=0.0)
                a = min(1.0, 0.2 + w[m] * m_count * 0.5)
                mk.color = T["std_msgs/msg/ColorRGBA"](r=_f32(0.9), g=_f32(0.3), b=_f32(0.1), a=_f32(a))
                mk.points = [T["geometry_msgs/msg/Point"](x=float(p[0]), y=float(p[1]), z=0.0) for p in futures[m, n]]
                markers.append(mk)
    return T["visualization_msgs/msg/MarkerArray"](markers=markers)


def step_messages(result: Any, frame_id: str) -> list[tuple[str, Any]]:
    """[(role, message)] a step publishes besides its command: the plan as a Path (when there is
    one) and the predicted futures as a MarkerArray, both in the map frame ``frame_id``. The one
    source of what the wire (``dds.DeployNode``) and the log (``mcap_log.McapLog``) carry."""
    frame, t = result.observation.frame, result.stamp
    out = []
    if result.plan is not None and len(result.plan.trajectory):
        out.append(("plan", path(t, frame_id, frame.points_to_world(result.plan.trajectory))))
    fut = result.futures
    traj = frame.points_to_world(fut.trajectories) if fut is not None and fut.trajectories.size else None
    out.append(("futures", marker_array(t, frame_id, traj, fut.weights if fut is not None else None)))
    return out


def msgdef(typename: str) -> str:
    return typestore().generate_msgdef(typename, ros_version=2)[0]


def serialize(msg: Any) -> bytes:
    ts = typestore()
    return bytes(ts.serialize_cdr(msg, msg.__msgtype__))


def deserialize(data: bytes, typename: str) -> Any:
    return typestore().deserialize_cdr(data, typename)
