"""Trajectory or desired velocity -> velocity command: the one shared adapter.

Every planner that outputs positions uses ``trajectory_to_command``; every planner that outputs a
desired planar velocity uses ``velocity_to_command``. Both work in the planning frame, where the
robot is at the origin and, for a unicycle base, the x-axis is the heading.

- Holonomic base: the command is the velocity toward the first waypoint (``trajectory[0] / dt``),
  its norm clipped to ``max_speed``; ``yaw_rate`` is 0.
- Unicycle base: pure pursuit. The look-ahead point is the first trajectory point at least
  ``L = max(min_lookahead, speed * lookahead_time)`` from the robot (else the last point). With
  ``alpha`` its bearing and ``l`` its distance, the arc through it has curvature
  ``kappa = 2 sin(alpha) / l``; the forward speed is ``speed * max(cos(alpha), 0)`` (slower as the
  heading error grows, zero beyond 90 degrees), ``omega = v * kappa``. When ``|omega|`` would exceed
  ``max_yaw_rate`` it is clipped and ``v`` is reduced to stay on the arc; beyond 90 degrees the
  robot turns in place at ``max_yaw_rate``. ``vy`` is always 0.

Acceleration limits are not applied here: the actuator-limit stage owns them. Non-finite input
raises ``NonFiniteOutput``, never a non-finite command; the control cycle treats it as the
planner glitch it is, with the one fallback of a non-finite planner output, raised or returned
(``jppd_core.watchdogs``: the last valid plan's command for ``episode.planner_hold``, else brake).
"""

from __future__ import annotations

import math

import numpy as np

from jppd_core.errors import NonFiniteOutput
from jppd_core.types import Command, RobotLimits

DEFAULT_LOOKAHEAD_TIME = 1.0  # [s]
DEFAULT_MIN_LOOKAHEAD = 0.3  # [m]
_EPS = 1e-9


def _clip_norm(v: np.ndarray, limit: float) -> np.ndarray:
    n = float(np.linalg.norm(v))
    return v * (limit / n) if n > limit else v


def _pursue(target: np.ndarray, speed: float, limits: RobotLimits) -> Command:
    """Unicycle command that follows the arc from the origin (heading +x) through ``target``."""
    distance = float(np.hypot(target[0], target[1]))
    if distance < _EPS:
        return Command.stop()
    alpha = math.atan2(float(target[1]), float(target[0]))
    if abs(alpha) >= math.pi / 2:
        return Command(0.0, 0.0, math.copysign(limits.max_yaw_rate, alpha if alpha != 0 else 1.0))
    kappa = 2.0 * math.sin(alpha) / distance  # [1/m]
    v = min(speed, limits.max_speed) * math.cos(alpha)
    omega = v * kappa
    if abs(omega) > limits.max_yaw_rate:
        omega = math.copysign(limits.max_yaw_rate, omega)
        v = limits.max_yaw_rate / abs(kappa)
    return Command(float(v), 0.0, float(omega))


def trajectory_to_command(
    trajectory: np.ndarray,
    dt: float,
    limits: RobotLimits,
    lookahead_time: float = DEFAULT_LOOKAHEAD_TIME,
    min_lookahead: float = DEFAULT_MIN_LOOKAHEAD,
) -> Command:
    """The command that follows a planned trajectory for one control period.

    Args:
        trajectory: (K, 2) [m] planning-frame robot positions at ``(k + 1) * dt``; the robot is at
            the origin now.
        dt: [s] spacing of the trajectory steps (> 0).
        limits: the robot's kinematics and limits (``max_speed``, ``max_yaw_rate``).
        lookahead_time: [s] unicycle look-ahead distance per unit of speed.
        min_lookahead: [m] unicycle minimum look-ahead distance.
    Returns:
        ``Command`` in the planning frame (``vy == 0`` for a unicycle base); ``Command.stop()``
        for an empty trajectory.
    Raises:
        NonFiniteOutput: the trajectory holds NaN or inf.
        ValueError: ``dt <= 0`` or a trajectory that is not (K, 2).
    """
    if not dt > 0:
        raise ValueError(f"trajectory_to_command: dt must be > 0, got {dt}")
    traj = np.asarray(trajectory, dtype=np.float64)
    if traj.ndim != 2 or traj.shape[1] != 2:
        raise ValueError(f"trajectory_to_command: expected a (K, 2) trajectory, got shape {traj.shape}")
    if not np.all(np.isfinite(traj)):
        raise NonFiniteOutput("trajectory_to_command: the planned trajectory is not finite")
    if len(traj) == 0:
        return Command.stop()
    first = traj[0] / dt  # [m/s] velocity of the first segment
    if limits.kinematics == "holonomic":
        v = _clip_norm(first, limits.max_speed)
        return Command(float(v[0]), float(v[1]), 0.0)
    speed = min(float(np.linalg.norm(first)), limits.max_speed)
    lookahead = max(min_lookahead, speed * lookahead_time)
    dist = np.hypot(traj[:, 0], traj[:, 1])
    beyond = np.nonzero(dist >= lookahead)[0]
    target = traj[beyond[0]] if len(beyond) else traj[-1]
    return _pursue(target, speed, limits)


def velocity_to_command(
    v_des: np.ndarray,
    limits: RobotLimits,
    lookahead_time: float = DEFAULT_LOOKAHEAD_TIME,
) -> Command:
    """The command for a desired planar velocity (planning frame).

    Holonomic: ``v_des`` with its norm clipped to ``max_speed``. Unicycle: pure pursuit of the point
    ``v_des * lookahead_time`` ahead, i.e. turn toward ``v_des`` (``omega = 2 |v| sin(alpha) / l``)
    while slowing with the heading error, as in ``trajectory_to_command``.

    Args:
        v_des: (2,) [m/s] desired velocity in the planning frame.
        limits: the robot's kinematics and limits.
        lookahead_time: [s] unicycle look-ahead time.
    Raises:
        NonFiniteOutput: ``v_des`` holds NaN or inf.
    """
    v = np.asarray(v_des, dtype=np.float64).reshape(2)
    if not np.all(np.isfinite(v)):
        raise NonFiniteOutput("velocity_to_command: the desired velocity is not finite")
    v = _clip_norm(v, limits.max_speed)
    if limits.kinematics == "holonomic":
        return Command(float(v[0]), float(v[1]), 0.0)
    return _pursue(v * lookahead_time, float(np.linalg.norm(v)), limits)


def brake_command(velocity: np.ndarray, limits: RobotLimits, dt: float) -> Command:
    """The braking command: decelerate at ``max_accel`` for one period ``dt``, never reverse.

    Args:
        velocity: (2,) [m/s] current planning-frame velocity (unicycle: x is the forward speed).
        limits: the robot's limits.
        dt: [s] control period.
    Returns:
        a finite command; ``Command.stop()`` if ``velocity`` is not finite.
    """
    v = np.asarray(velocity, dtype=np.float64).reshape(2)
    if not np.all(np.isfinite(v)) or not math.isfinite(dt) or dt <= 0:
        return Command.stop()
    if limits.kinematics == "unicycle":
        v = np.array([v[0], 0.0])
    speed = float(np.linalg.norm(v))
    if speed < _EPS:
        return Command.stop()
    scale = max(speed - limits.max_accel * dt, 0.0) / speed
    return Command(float(v[0] * scale), float(v[1] * scale), 0.0)


__all__ = ["brake_command", "trajectory_to_command", "velocity_to_command"]
