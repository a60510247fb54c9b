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
    speed = float(np.linalg.norm(current))
    if speed <= max_accel * dt:
        return np.zeros(2)
    return current * (1.0 - max_accel * dt / speed)


def apply_actuator_limits(
    current_velocity: np.ndarray,
    heading: float,
    command_velocity: np.ndarray,
    command_yaw_rate: float,
    limits: RobotLimits,
    dt: float,
) -> ActuatorOutput:
    """Clamp a world-frame command to the base's limits from its current state.

    Args:
        current_velocity: (2,) [m/s] world-frame velocity now.
        heading: [rad] current heading (unicycle: the velocity must lie along it).
        command_velocity: (2,) [m/s] requested world-frame velocity.
        command_yaw_rate: [rad/s] requested yaw rate.
        limits: the base's limits.
        dt: [s] control period over which the acceleration limit applies.
    """
    cur = np.asarray(current_velocity, dtype=np.float64)
    cmd = np.asarray(command_velocity, dtype=np.float64)
    if not (np.all(np.isfinite(cmd)) and np.isfinite(command_yaw_rate)):
        return ActuatorOutput(brake_velocity(cur, limits.max_accel, dt), 0.0, True)
    yaw_rate = float(np.clip(command_yaw_rate, -limits.max_yaw_rate, limits.max_yaw_rate))
    if limits.kinematics == "unicycle":
        # Only the component along the heading is realisable; forward speed in [-v_max, v_max].
        direction = np.array([np.cos(heading), np.sin(heading)])
        v_cur = float(cur @ direction)
        v_cmd = float(np.clip(cmd @ direction, -limits.max_speed, limits.max_speed))
        dv = float(np.clip(v_cmd - v_cur, -limits.max_accel * dt, limits.max_accel * dt))
        v = float(np.clip(v_cur + dv, -limits.max_speed, limits.max_speed))
        return ActuatorOutput(v * direction, yaw_rate, False)
    speed = float(np.hypot(cmd[0], cmd[1]))
    if speed > limits.max_speed:
        cmd = cmd * (limits.max_speed / speed)
    delta = cmd - cur
    dnorm = float(np.hypot(delta[0], delta[1]))
    if dnorm > limits.max_accel * dt:
        delta = delta * (limits.max_accel * dt / dnorm)
    v = cur + delta
    vnorm = float(np.hypot(v[0], v[1]))
    if vnorm > limits.max_speed:  # rounding only: cur and cmd are both within the limit
        v = v * (limits.max_speed / vnorm)
    return ActuatorOutput(v, yaw_rate, False)
