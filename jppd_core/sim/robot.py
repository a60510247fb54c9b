"""Robot base: actuator limits enforced per sample, and the holonomic / unicycle kinematics.

The actuator takes a world-frame command and returns what the base can execute from its current
velocity within one control period: speed and acceleration (and yaw rate) limits hold for every
sample, and a non-finite command becomes braking at the acceleration limit (SAFETY.md rule 4).
"""

from __future__ import annotations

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
    bad_state = not (np.all(np.isfinite(cur)) and np.isfinite(heading))
    if bad_state:
        cur = np.zeros(2)  # a corrupt state estimate: command nothing but standing still
    if bad_state or not (np.all(np.isfinite(cmd)) and np.isfinite(command_yaw_rate)):
        return ActuatorOutput(brake_velocity(cur, limits.max_accel, dt), 0.0, True)
    yaw_rate = float(np.clip(command_yaw_rate, -limits.max_yaw_rate, limits.max_yaw_rate))
    step = limits.max_accel * dt
    if limits.kinematics == "unicycle":
        # Only the component along the heading is realisable; forward speed in [-v_max, v_max].
        direction = np.array([np.cos(heading), np.sin(heading)])
        v_cur = float(cur @ direction)
        v_cmd = float(np.clip(cmd @ direction, -limits.max_speed, limits.max_speed))
        v = v_cur + float(np.clip(v_cmd - v_cur, -step, step))
        return ActuatorOutput(v * direction, yaw_rate, False)
    cmd = _clip_norm(cmd, limits.max_speed)
    v = cur + _clip_norm(cmd - cur, step)
    # With the current speed within the limit, v is too (a convex combination); the clip only
    # absorbs rounding and never cuts a pushed base by more than the acceleration limit.
    return ActuatorOutput(_clip_norm(v, max(limits.max_speed, _norm(cur) - step)), yaw_rate, False)
