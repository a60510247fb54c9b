"""The messages a deployment exchanges, as plain dataclasses with the fields of their ROS 2 types.

Robot side -> runtime: ``sensor_msgs/msg/LaserScan`` (``ScanMsg``), ``nav_msgs/msg/Odometry``
(``OdomMsg``), ``geometry_msgs/msg/PoseWithCovarianceStamped`` on the localization topic and
``geometry_msgs/msg/PoseStamped`` on the goal topic (``PoseMsg``, planar). Runtime -> robot:
``geometry_msgs/msg/Twist`` (``TwistMsg``, body frame as ROS does) and a heartbeat counter
(``std_msgs/msg/UInt64``). The in-process simulator transport passes these same objects, so
the in-process deployment and the one over the wire give the cycle the same observation (the
scan's ranges are float32 in both, as in LaserScan).

``ObservationBuilder`` turns the newest messages into the ``Observation`` of one cycle: the
planning frame from the localization pose and the goal (docs/frames.md, as the simulator builds
it), the scan's beams in that frame, the odometry as measured, no detections (a robot has no
ground-truth association; trackers that need detections see nobody), the map of the config.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from jppd_core.types import (Command, Detections, Frame2D, Goal, LidarScan, Observation, Odometry, RobotState,
                             StaticMap)


def ros_time(t: float) -> float:
    """``t`` as a ROS 2 stamp (sec, nanosec) gives it back: every stamp of these messages is one,
    so the wire (which carries sec / nanosec) returns it bit-equal."""
    sec = math.floor(t)
    nsec = int(round((t - sec) * 1e9))
    if nsec >= 1_000_000_000:
        sec, nsec = sec + 1, nsec - 1_000_000_000
    return float(sec) + nsec * 1e-9


def f32(x: float) -> float:
    """``x`` as a float32 field carries it (LaserScan's angles and limits)."""
    return float(np.float32(x))


@dataclass(frozen=True)
class ScanMsg:
    stamp: float  # [s]
    frame_id: str
    angle_min: float  # [rad] body frame
    angle_increment: float  # [rad]
    range_min: float  # [m]
    range_max: float  # [m]
    ranges: np.ndarray  # (B,) float32 [m]

    def angles(self) -> np.ndarray:
        return self.angle_min + self.angle_increment * np.arange(len(self.ranges), dtype=float)

    # LaserScan carries angle_min, angle_increment, range_min, range_max as float32 and the stamp
    # as (sec, nanosec): ``scan_message`` rounds them so, and the wire gives them back unchanged.


@dataclass(frozen=True)
class OdomMsg:
    stamp: float  # [s]
    frame_id: str  # the odometry frame ("odom")
    child_frame_id: str  # the body frame ("base_link")
    x: float  # [m] integrated pose in frame_id
    y: float
    qz: float  # orientation quaternion (0, 0, qz, qw): the wire carries it, not the yaw
    qw: float
    vx: float  # [m/s] body frame (ROS: twist in child_frame_id)
    vy: float
    wz: float  # [rad/s]

    @staticmethod
    def of(stamp: float, frame_id: str, child: str, x: float, y: float, yaw: float, vx: float, vy: float,
           wz: float) -> OdomMsg:
        q = yaw_to_quaternion(yaw)
        return OdomMsg(ros_time(stamp), frame_id, child, x, y, q[2], q[3], vx, vy, wz)

    @property
    def yaw(self) -> float:
        return quaternion_to_yaw(0.0, 0.0, self.qz, self.qw)

    def world_velocity(self) -> np.ndarray:
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        return np.array([c * self.vx - s * self.vy, s * self.vx + c * self.vy])


@dataclass(frozen=True)
class PoseMsg:
    stamp: float  # [s]
    frame_id: str  # the map frame
    x: float  # [m]
    y: float
    qz: float  # orientation quaternion (0, 0, qz, qw)
    qw: float

    @staticmethod
    def of(stamp: float, frame_id: str, x: float, y: float, yaw: float) -> PoseMsg:
        q = yaw_to_quaternion(yaw)
        return PoseMsg(ros_time(stamp), frame_id, x, y, q[2], q[3])

    @property
    def yaw(self) -> float:
        return quaternion_to_yaw(0.0, 0.0, self.qz, self.qw)


@dataclass(frozen=True)
class TwistMsg:
    vx: float  # [m/s] body frame
    vy: float
    wz: float  # [rad/s]

    @staticmethod
    def stop() -> TwistMsg:
        return TwistMsg(0.0, 0.0, 0.0)

    def as_array(self) -> np.ndarray:
        return np.array([self.vx, self.vy, self.wz])


@dataclass(frozen=True)
class SensorFrame:
    """What arrived for one cycle: each the newest message of its topic, None if none is new."""

    scan: ScanMsg | None
    odom: OdomMsg | None
    pose: PoseMsg | None
    goal: PoseMsg | None
    seq: int = -1  # the robot side's cycle counter where it sends one (lockstep), else -1


def yaw_to_quaternion(yaw: float) -> tuple[float, float, float, float]:
    """(x, y, z, w) of a rotation by ``yaw`` about z."""
    return (0.0, 0.0, math.sin(0.5 * yaw), math.cos(0.5 * yaw))


def quaternion_to_yaw(x: float, y: float, z: float, w: float) -> float:
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def scan_message(scan: LidarScan, heading_offset: float, frame_id: str) -> ScanMsg:
    """A simulated scan as LaserScan: ``scan.angles`` minus ``heading_offset`` (planning -> body)."""
    angles = np.asarray(scan.angles, float) - heading_offset
    n = len(angles)
    inc = float((angles[-1] - angles[0]) / (n - 1)) if n > 1 else 0.0
    return ScanMsg(ros_time(float(scan.stamp)), frame_id, f32(angles[0]) if n else 0.0, f32(inc), f32(scan.range_min),
                   f32(scan.range_max), np.asarray(scan.ranges, dtype=np.float32))


def body_twist(command: Command, frame: Frame2D, heading: float) -> TwistMsg:
    """A planning-frame command as the body-frame Twist for a robot at world heading ``heading``."""
    v = frame.vectors_to_world(np.array([command.vx, command.vy]))
    c, s = math.cos(heading), math.sin(heading)
    return TwistMsg(float(c * v[0] + s * v[1]), float(-s * v[0] + c * v[1]), float(command.yaw_rate))


def world_velocity(twist: TwistMsg, heading: float) -> np.ndarray:
    """(2,) the body-frame Twist's planar velocity in the world frame."""
    c, s = math.cos(heading), math.sin(heading)
    return np.array([c * twist.vx - s * twist.vy, s * twist.vx + c * twist.vy])


class ObservationBuilder:
    """The newest messages -> one cycle's ``Observation`` (and the pose the watchdog checks).

    Args:
        static_map: the known map (world frame).
        kinematics: "holonomic" (planning frame toward the goal) or "unicycle" (the heading).
        goal_tolerance: [m] the scenario's.
        stale_timeout: [s] an odometry message older than this brakes (``odometry_timeout``).
    """

    def __init__(self, static_map: StaticMap, kinematics: str, goal_tolerance: float, stale_timeout: float):
        self.static_map = static_map
        self.kinematics = kinematics
        self.goal_tolerance = goal_tolerance
        self.stale_timeout = stale_timeout
        self.reset()

    def reset(self) -> None:
        self.scan: ScanMsg | None = None
        self.odom: OdomMsg | None = None
        self.pose: PoseMsg | None = None
        self.goal: PoseMsg | None = None
        self.previous_yaw: float | None = None

    def update(self, frame: SensorFrame) -> ScanMsg | None:
        """Keep the newest of each; the scan that is new this cycle (or None)."""
        new_scan = None
        if frame.scan is not None and (self.scan is None or frame.scan.stamp > self.scan.stamp):
            self.scan = new_scan = frame.scan
        if frame.odom is not None and (self.odom is None or frame.odom.stamp >= self.odom.stamp):
            self.odom = frame.odom
        if frame.pose is not None and (self.pose is None or frame.pose.stamp >= self.pose.stamp):
            self.pose = frame.pose
        if frame.goal is not None:
            self.goal = frame.goal
        return new_scan

    def missing(self, t: float) -> str | None:
        """Why no observation can be built at ``t`` (then the runtime brakes), or None."""
        if self.odom is None:
            return "no_odometry"
        if self.goal is None:
            return "no_goal"
        if t - self.odom.stamp > self.stale_timeout + 1e-9:
            return "odometry_timeout"
        return None

    def localization(self) -> tuple[np.ndarray, float]:
        """The localization pose (world = map frame): the localization topic's, else odometry's."""
        src = self.pose if self.pose is not None else self.odom
        assert src is not None
        return np.array([src.x, src.y]), float(src.yaw)

    def odometry_pose(self) -> np.ndarray:
        assert self.odom is not None
        return np.array([self.odom.x, self.odom.y, self.odom.yaw])

    def planning_frame(self, position: np.ndarray, heading: float) -> Frame2D:
        """As ``World.planning_frame``: holonomic toward the goal, unicycle along the heading."""
        if self.kinematics == "unicycle":
            return Frame2D(position, heading)
        assert self.goal is not None
        to_goal = np.array([self.goal.x, self.goal.y]) - position
        if np.linalg.norm(to_goal) < 1e-3 and self.previous_yaw is not None:
            return Frame2D(position, self.previous_yaw)
        return Frame2D(position, float(math.atan2(to_goal[1], to_goal[0])))

    def build(self, t: float, scan: ScanMsg | None, position: np.ndarray, heading: float) -> Observation:
        """The observation at ``t`` from the checked pose; ``scan``: this cycle's new scan or None."""
        odom = self.odom
        assert odom is not None and self.goal is not None
        frame = self.planning_frame(np.asarray(position, float), float(heading))
        self.previous_yaw = frame.yaw
        lidar = None
        if scan is not None:
            lidar = LidarScan(stamp=scan.stamp, angles=scan.angles() + (heading - frame.yaw),
                              ranges=scan.ranges.astype(float), range_min=scan.range_min, range_max=scan.range_max)
        v_world = odom.world_velocity()
        odometry = Odometry(stamp=odom.stamp, velocity=v_world, yaw_rate=odom.wz,
                            pose=np.array([odom.x, odom.y, odom.yaw]))
        robot = RobotState(stamp=t, position=np.zeros(2), velocity=frame.vectors_to_frame(v_world),
                           heading=float(heading - frame.yaw), yaw_rate=float(odom.wz))
        goal = Goal(position=frame.points_to_frame(np.array([self.goal.x, self.goal.y])), tolerance=self.goal_tolerance)
        detections = Detections(stamp=t, ids=np.zeros(0, np.int64), positions=np.zeros((0, 2)),
                                velocities=np.zeros((0, 2)), radii=np.zeros(0), classes=())
        return Observation(stamp=t, frame=frame, robot=robot, goal=goal, scan=lidar, odometry=odometry,
                           detections=detections, static_map=self.static_map.transformed(frame))
