"""Frozen dataclasses that cross every component boundary.

Frames: the simulator works in the world frame. Components receive everything in the
robot-centric *planning frame* of the current control cycle (see ``docs/frames.md``): origin at
the robot's position, x-axis along the heading (unicycle) or the goal direction (holonomic).
``Frame2D`` converts between the two. Arrays carry their shape and unit in a comment; every
message carries ``stamp`` [s], simulation time at which it was produced.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

Kinematics = Literal["holonomic", "unicycle"]


def _frozen_array(a: Any, dtype: Any = np.float64) -> np.ndarray:
    arr = np.array(a, dtype=dtype, copy=True)
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True)
class Frame2D:
    """A rigid 2D frame: ``origin`` [m] and ``yaw`` [rad] of its x-axis in the world frame."""

    origin: np.ndarray  # (2,) [m] world
    yaw: float  # [rad]

    def __post_init__(self) -> None:
        object.__setattr__(self, "origin", _frozen_array(self.origin))

    @functools.cached_property
    def rotation(self) -> np.ndarray:
        """(2, 2) rotation from frame coordinates to world coordinates (read-only; computed once)."""
        c, s = np.cos(self.yaw), np.sin(self.yaw)
        return _frozen_array([[c, -s], [s, c]])

    def points_to_frame(self, p: np.ndarray) -> np.ndarray:
        """World points (..., 2) [m] -> frame points (..., 2) [m]."""
        return (np.asarray(p, dtype=np.float64) - self.origin) @ self.rotation

    def points_to_world(self, p: np.ndarray) -> np.ndarray:
        """Frame points (..., 2) [m] -> world points (..., 2) [m]."""
        return np.asarray(p, dtype=np.float64) @ self.rotation.T + self.origin

    def vectors_to_frame(self, v: np.ndarray) -> np.ndarray:
        """World free vectors (..., 2) -> frame free vectors (..., 2) (velocities, offsets)."""
        return np.asarray(v, dtype=np.float64) @ self.rotation

    def vectors_to_world(self, v: np.ndarray) -> np.ndarray:
        """Frame free vectors (..., 2) -> world free vectors (..., 2)."""
        return np.asarray(v, dtype=np.float64) @ self.rotation.T


@dataclass(frozen=True)
class RobotLimits:
    """Actuator limits of the robot base."""

    kinematics: Kinematics
    radius: float  # [m]
    max_speed: float  # [m/s] norm of the planar velocity
    max_accel: float  # [m/s^2] norm of the planar acceleration
    max_yaw_rate: float  # [rad/s]


@dataclass(frozen=True)
class RobotState:
    """The robot's estimated state (from localization), in the planning frame.

    In the planning frame the position is the origin by construction; ``heading`` is the robot's
    heading relative to the frame's x-axis (0 for a unicycle base).
    """

    stamp: float  # [s]
    position: np.ndarray  # (2,) [m]
    velocity: np.ndarray  # (2,) [m/s]
    heading: float  # [rad]
    yaw_rate: float  # [rad/s]

    def __post_init__(self) -> None:
        object.__setattr__(self, "position", _frozen_array(self.position))
        object.__setattr__(self, "velocity", _frozen_array(self.velocity))


@dataclass(frozen=True)
class Goal:
    """Navigation goal."""

    position: np.ndarray  # (2,) [m]
    tolerance: float  # [m]

    def __post_init__(self) -> None:
        object.__setattr__(self, "position", _frozen_array(self.position))


@dataclass(frozen=True)
class Odometry:
    """Wheel odometry: measured body velocity and its integral, a channel separate from ground truth.

    The pose is integrated from the measured velocities since the episode start, in the world
    frame (odometry has no access to ground truth after t = 0, so it drifts).
    """

    stamp: float  # [s]
    velocity: np.ndarray  # (2,) [m/s] world-frame velocity as measured
    yaw_rate: float  # [rad/s]
    pose: np.ndarray  # (3,) [m, m, rad] integrated x, y, yaw

    def __post_init__(self) -> None:
        object.__setattr__(self, "velocity", _frozen_array(self.velocity))
        object.__setattr__(self, "pose", _frozen_array(self.pose))


@dataclass(frozen=True)
class LidarScan:
    """A planar LiDAR scan in the planning frame.

    ``ranges`` is ``inf`` where a beam returned nothing (beyond range or dropped out).
    """

    stamp: float  # [s]
    angles: np.ndarray  # (B,) [rad] beam directions in the planning frame
    ranges: np.ndarray  # (B,) [m]
    range_min: float  # [m]
    range_max: float  # [m]

    def __post_init__(self) -> None:
        object.__setattr__(self, "angles", _frozen_array(self.angles))
        object.__setattr__(self, "ranges", _frozen_array(self.ranges))

    def points(self) -> np.ndarray:
        """(B_valid, 2) [m] the finite returns as points in the planning frame."""
        ok = np.isfinite(self.ranges)
        r, a = self.ranges[ok], self.angles[ok]
        return np.stack([r * np.cos(a), r * np.sin(a)], axis=-1)


@dataclass(frozen=True)
class Detections:
    """Participants detected in one sensor cycle (what a perfect detector would report)."""

    stamp: float  # [s]
    ids: np.ndarray  # (N,) int, stable ids (ground-truth association)
    positions: np.ndarray  # (N, 2) [m]
    velocities: np.ndarray  # (N, 2) [m/s]
    radii: np.ndarray  # (N,) [m]
    classes: tuple[str, ...]  # (N,) participant class names

    def __post_init__(self) -> None:
        object.__setattr__(self, "ids", _frozen_array(self.ids, np.int64))
        object.__setattr__(self, "positions", _frozen_array(self.positions).reshape(-1, 2))
        object.__setattr__(self, "velocities", _frozen_array(self.velocities).reshape(-1, 2))
        object.__setattr__(self, "radii", _frozen_array(self.radii))


@dataclass(frozen=True)
class StaticMap:
    """Static geometry (walls and props) in the planning frame.

    ``segments`` are wall segments, ``discs`` circular props, ``polygons`` convex or simple
    polygon props (each an (V, 2) array).
    """

    segments: np.ndarray  # (S, 2, 2) [m]
    discs: np.ndarray  # (D, 3) [m] centre x, y and radius
    polygons: tuple[np.ndarray, ...]  # each (V, 2) [m]

    def __post_init__(self) -> None:
        object.__setattr__(self, "segments", _frozen_array(self.segments).reshape(-1, 2, 2))
        object.__setattr__(self, "discs", _frozen_array(self.discs).reshape(-1, 3))
        object.__setattr__(self, "polygons", tuple(_frozen_array(p).reshape(-1, 2) for p in self.polygons))

    def transformed(self, frame: Frame2D) -> "StaticMap":
        """This map (in world coordinates) expressed in ``frame``."""
        discs = self.discs.copy()
        if len(discs):
            discs[:, :2] = frame.points_to_frame(discs[:, :2])
        return StaticMap(
            segments=frame.points_to_frame(self.segments),
            discs=discs,
            polygons=tuple(frame.points_to_frame(p) for p in self.polygons),
        )

    @functools.cached_property
    def edges(self) -> np.ndarray:
        """(S', 2, 2) [m] wall segments plus every polygon edge (computed once, read-only)."""
        parts = [self.segments]
        for p in self.polygons:
            parts.append(np.stack([p, np.roll(p, -1, axis=0)], axis=1))
        out = np.concatenate(parts, axis=0)
        out.setflags(write=False)
        return out

    def all_segments(self) -> np.ndarray:
        """(S', 2, 2) [m] wall segments plus every polygon edge."""
        return self.edges


@dataclass(frozen=True)
class Tracks:
    """Tracked participants with fixed-length histories.

    History index ``-1`` is the current step; ``history_valid[i, h]`` is False where participant
    ``i`` was not observed ``H - 1 - h`` steps ago (short histories of late arrivals).
    """

    stamp: float  # [s]
    ids: np.ndarray  # (N,) int
    positions: np.ndarray  # (N, 2) [m]
    velocities: np.ndarray  # (N, 2) [m/s]
    radii: np.ndarray  # (N,) [m]
    covariances: np.ndarray  # (N, 4, 4) state covariance of (x, y, vx, vy)
    history: np.ndarray  # (N, H, 2) [m] past positions, oldest first, last = current
    history_valid: np.ndarray  # (N, H) bool
    history_dt: float  # [s] spacing of history samples
    classes: tuple[str, ...] = ()  # (N,) class names where known

    def __post_init__(self) -> None:
        n = len(np.atleast_1d(self.ids))
        object.__setattr__(self, "ids", _frozen_array(self.ids, np.int64).reshape(n))
        object.__setattr__(self, "positions", _frozen_array(self.positions).reshape(n, 2))
        object.__setattr__(self, "velocities", _frozen_array(self.velocities).reshape(n, 2))
        object.__setattr__(self, "radii", _frozen_array(self.radii).reshape(n))
        object.__setattr__(self, "covariances", _frozen_array(self.covariances).reshape(n, 4, 4))
        hist, valid = np.asarray(self.history), np.asarray(self.history_valid)
        h = hist.shape[1] if hist.ndim == 3 else (valid.shape[1] if valid.ndim == 2 else 0)
        object.__setattr__(self, "history", _frozen_array(self.history).reshape(n, h, 2))
        object.__setattr__(self, "history_valid", _frozen_array(self.history_valid, bool).reshape(n, h))

    @property
    def count(self) -> int:
        return int(self.ids.shape[0])

    @staticmethod
    def empty(stamp: float, history_steps: int, history_dt: float) -> "Tracks":
        return Tracks(
            stamp=stamp,
            ids=np.zeros(0, np.int64),
            positions=np.zeros((0, 2)),
            velocities=np.zeros((0, 2)),
            radii=np.zeros(0),
            covariances=np.zeros((0, 4, 4)),
            history=np.zeros((0, history_steps, 2)),
            history_valid=np.zeros((0, history_steps), bool),
            history_dt=history_dt,
        )


@dataclass(frozen=True)
class Forecast:
    """M weighted samples of the future of N tracked participants, in the planning frame.

    Row ``j`` of ``trajectories[m]`` belongs to ``ids[j]``; step ``k`` is at time
    ``stamp + (k + 1) * dt``.
    """

    stamp: float  # [s]
    ids: np.ndarray  # (N,) int
    trajectories: np.ndarray  # (M, N, K, 2) [m]
    weights: np.ndarray  # (M,) summing to 1
    dt: float  # [s]

    def __post_init__(self) -> None:
        object.__setattr__(self, "ids", _frozen_array(self.ids, np.int64))
        object.__setattr__(self, "trajectories", _frozen_array(self.trajectories))
        object.__setattr__(self, "weights", _frozen_array(self.weights))
        m, n, _, _ = self.trajectories.shape
        if self.weights.shape != (m,) or self.ids.shape != (n,):
            raise ValueError(
                f"Forecast: weights {self.weights.shape} and ids {self.ids.shape} do not match "
                f"trajectories {self.trajectories.shape}"
            )


@dataclass(frozen=True)
class Command:
    """A velocity command in the planning frame of the cycle that produced it.

    Holonomic base: planar velocity (vx, vy) and yaw rate. Unicycle base: the planning frame's
    x-axis is the heading, so ``vx`` is the forward speed, ``vy`` must be 0, ``yaw_rate`` is omega.
    """

    vx: float  # [m/s]
    vy: float  # [m/s]
    yaw_rate: float  # [rad/s]

    def as_array(self) -> np.ndarray:
        return np.array([self.vx, self.vy, self.yaw_rate])

    @staticmethod
    def stop() -> "Command":
        return Command(0.0, 0.0, 0.0)

    def is_finite(self) -> bool:
        return bool(np.all(np.isfinite(self.as_array())))


@dataclass(frozen=True)
class Plan:
    """A planner's output for one cycle, in the planning frame.

    ``participant_futures`` lets a joint planner return its M participant futures beside the robot
    trajectory, so closed-loop prediction error can be scored. ``fallback``, when set, says the
    planner used its own declared fallback this cycle, and why; the control cycle counts it as
    ``planner_fallback``. ``robot_samples`` (M, K, 2) [m] are the robot futures a sampling planner
    drew (recorded per cycle). The cycle reads both through ``declared_fallback()`` and
    ``sampled_robot_paths()``, which fall back on the older ``diagnostics["fallback"]`` (any
    truthy value) and ``diagnostics["robot_samples"]`` keys, so plugins that set those keep
    working. ``diagnostics`` is otherwise free-form (never read by the core but for
    ``dropped_agents``).
    """

    stamp: float  # [s]
    trajectory: np.ndarray  # (K, 2) [m] robot positions at stamp + (k + 1) * dt
    dt: float  # [s]
    command: Command
    participant_futures: Forecast | None = None
    diagnostics: dict[str, Any] = field(default_factory=dict)
    fallback: str | None = None  # the planner's own declared fallback this cycle (why), or None
    robot_samples: np.ndarray | None = None  # (M, K, 2) [m] sampled robot futures, planning frame

    def __post_init__(self) -> None:
        object.__setattr__(self, "trajectory", _frozen_array(self.trajectory).reshape(-1, 2))

    def declared_fallback(self) -> str | None:
        """Why the planner fell back on its own declared fallback this cycle, or None: ``fallback``,
        else a truthy ``diagnostics["fallback"]`` (as text)."""
        if self.fallback:
            return str(self.fallback)
        legacy = self.diagnostics.get("fallback")
        return str(legacy) if legacy else None

    def sampled_robot_paths(self) -> np.ndarray | None:
        """``robot_samples``, else ``diagnostics["robot_samples"]``, as an array; None without."""
        samples = self.robot_samples if self.robot_samples is not None else self.diagnostics.get("robot_samples")
        return None if samples is None else np.asarray(samples)


FilterStatus = Literal["pass", "corrected", "released", "brake"]
FILTER_STATUSES: tuple[str, ...] = ("pass", "corrected", "released", "brake")


@dataclass(frozen=True)
class FilterResult:
    """A safety filter's decision for one cycle.

    ``status`` (``FilterStatus``) is one of ``"pass"`` (nominal unchanged), ``"corrected"``,
    ``"released"`` (barriers could not all hold: least-violating command), ``"brake"``
    (fallback). It is checked at run time only by the conformance kit (a plain ``str`` from an
    older plugin still flows through the loop unchanged).
    """

    stamp: float  # [s]
    command: Command
    nominal: Command
    status: FilterStatus
    slack: float = 0.0  # largest barrier slack
    diagnostics: dict[str, Any] = field(default_factory=dict)

    @property
    def correction_norm(self) -> float:
        return float(np.linalg.norm(self.command.as_array()[:2] - self.nominal.as_array()[:2]))


@dataclass(frozen=True)
class Observation:
    """Everything a stack sees in one control cycle, in the planning frame ``frame``."""

    stamp: float  # [s]
    frame: Frame2D  # planning frame in world coordinates (from localization, not ground truth)
    robot: RobotState
    goal: Goal
    scan: LidarScan | None
    odometry: Odometry
    detections: Detections  # what the sensor can see (line of sight), ground-truth association
    static_map: StaticMap  # known static geometry
