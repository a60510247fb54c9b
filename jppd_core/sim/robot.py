"""Robot base: actuator limits enforced per sample, and the holonomic / unicycle kinematics.

The actuator takes a world-frame command and returns what the base can execute from its current
velocity within one control period: speed and acceleration (and yaw rate) limits hold for every
sample, and a non-finite command becomes braking at the acceleration limit (SAFETY.md rule 4).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from jppd_core.types import RobotLimits


@dataclass(frozen=True)
class ActuatorOutput:
    velocity: np.ndarray  # (2,) [m/s] world frame
    yaw_rate: float  # [rad/s]
    rejected_non_finite: bool  # the command had NaN/inf and was replaced by braking


def brake_velocity(current: np.ndarray, max_accel: float, dt: float) -> np.ndarray:
    """Velocity after braking at the acceleration limit for ``dt`` [s], never reversing."""
    cur = np.asarray(current, dtype=np.float64)
    if not np.all(np.isfinite(cur)):
        return np.zeros(2)
    speed = _norm(cur)
    if speed <= max_accel * dt:
        return np.zeros(2)
    return cur * (1.0 - max_accel * dt / speed)


def _norm(v: np.ndarray) -> float:
    """Euclidean norm of a finite 2-vector without overflow near 1e308."""
    scale = float(np.max(np.abs(v)))
    if scale == 0.0:
        return 0.0
    return scale * float(np.hypot(v[0] / scale, v[1] / scale))


def _clip_norm(v: np.ndarray, limit: float) -> np.ndarray:
    n = _norm(v)
    return v * (limit / n) if n > limit else v


def apply_actuator_limits(
    current_velocity: np.ndarray,
    heading: float,
    command_velocity: np.ndarray,
    command_yaw_rate: float,
    limits: RobotLimits,
    dt: float,
) -> ActuatorOutput:
    """Clamp a world-frame command to the base's limits from its current state.

    The acceleration limit always holds. The speed limit holds whenever the current speed is
    within it; a base pushed above it (by a contact) slows down at the acceleration limit.

    Args:
        current_velocity: (2,) [m/s] world-frame velocity now (non-finite: taken as standing).
        heading: [rad] current heading (unicycle: the velocity must lie along it).
        command_velocity: (2,) [m/s] requested world-frame velocity.
        command_yaw_rate: [rad/s] requested yaw rate.
        limits: the base's limits.
        dt: [s] control period over which the acceleration limit applies (> 0).
    """
    if not dt > 0:
        raise ValueError(f"apply_actuator_limits: dt must be > 0 [s], got {dt}")
    cur = np.asarray(current_velocity, dtype=np.float64).reshape(2)
    cmd = np.asarray(command_velocity, dtype=np.float64).reshape(2)
    c0, c1 = cur.tolist()
    k0, k1 = cmd.tolist()  # (math.isfinite on the elements: np.isfinite's answer)
    bad_state = not (math.isfinite(c0) and math.isfinite(c1) and np.isfinite(heading))
    if bad_state:
        cur = np.zeros(2)  # a corrupt state estimate: command nothing but standing still
    if bad_state or not (math.isfinite(k0) and math.isfinite(k1) and np.isfinite(command_yaw_rate)):
        return ActuatorOutput(brake_velocity(cur, limits.max_accel, dt), 0.0, True)
    w = float(command_yaw_rate)
    if -limits.max_yaw_rate < w < limits.max_yaw_rate:
        yaw_rate = w  # strictly inside: what np.clip returns
    else:
        yaw_rate = float(np.clip(command_yaw_rate, -limits.max_yaw_rate, limits.max_yaw_rate))
    step = limits.max_accel * dt
    if limits.kinematics == "unicycle":
        # Only the component along the heading is realisable; forward speed in [-v_max, v_max].
        direction = np.array([np.cos(heading), np.sin(heading)])
        v_cur = float(cur @ direction)
        v_cmd = float(np.clip(cmd @ direction, -limits.max_speed, limits.max_speed))
        v = v_cur + float(np.clip(v_cmd - v_cur, -step, step))
        return ActuatorOutput(v * direction, yaw_rate, False)
    # On Python floats: the operations of _clip_norm / _norm on the arrays, element for element.
    cx, cy = c0, c1
    kx, ky = _clip_norm_xy(k0, k1, limits.max_speed)
    dx, dy = _clip_norm_xy(kx - cx, ky - cy, step)
    vx, vy = _clip_norm_xy(cx + dx, cy + dy, max(limits.max_speed, _norm_xy(cx, cy) - step))
    # With the current speed within the limit, v is too (a convex combination); the clip only
    # absorbs rounding and never cuts a pushed base by more than the acceleration limit.
    return ActuatorOutput(np.array([vx, vy]), yaw_rate, False)


def _norm_xy(x: float, y: float) -> float:
    """``_norm`` of (x, y) on Python floats (the same operations; ``np.hypot`` as there)."""
    ax, ay = abs(x), abs(y)
    scale = ax if ax >= ay else ay
    if scale == 0.0:
        return 0.0
    return scale * float(np.hypot(x / scale, y / scale))


def _clip_norm_xy(x: float, y: float, limit: float) -> tuple[float, float]:
    n = _norm_xy(x, y)
    if n > limit:
        f = limit / n
        return x * f, y * f
    return x, y
