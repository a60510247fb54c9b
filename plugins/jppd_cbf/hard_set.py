"""Hard constraints of the ``cbf_qp`` filter: speed and acceleration limits that always admit braking.

Rows are ``lower <= H u <= upper`` on the decision ``u`` (holonomic: (vx, vy) [m/s]; unicycle:
(v [m/s], omega [rad/s])).

Holonomic base (SAFETY.md rules 2 and 3):

- speed: the 16-gon inscribed in the circle of radius ``max_speed`` (16 half-planes
  ``n_k . u <= max_speed cos(pi / 16)``), so the actuator's norm clip never alters a command in it;
- acceleration: the 16-gon inscribed in the circle of radius ``max_accel dt`` around the current
  velocity, turned so that one vertex lies exactly on the braking direction ``-v / |v|``. Braking
  at the acceleration limit (``v - max_accel dt v / |v|``, or 0 when ``|v| <= max_accel dt``) is
  then a vertex of the polygon (or on the segment from its centre to that vertex), so it is inside;
- when the current velocity is above the speed polygon (pushed, or a faster state before the
  filter took over), the braking command may still lie outside it; each speed row is then relaxed
  to ``max(max_speed cos(pi / 16), n_k . u_brake, n_k . v_now)``, so the hard set always contains
  braking and the problem is always feasible. (Relaxing only to ``u_brake`` would leave a sliver
  or a single point, on which ADMM does not converge; with ``v_now`` too the set keeps an
  interior. Nothing faster than now is ever allowed, and the actuator clips the speed.)

Unicycle base: ``v`` in ``[min(-max_reverse_speed, v_brake), max(max_speed, v_brake)]``,
``|v - v_now| <= max_accel dt`` and ``|omega| <= max_yaw_rate`` (the actuator clips these
components as boxes, so boxes are exact); braking is ``(v_brake, 0)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from jppd_core.types import RobotLimits

SIDES = 16
_COS = math.cos(math.pi / SIDES)


@dataclass(frozen=True)
class HardSet:
    """``lower <= H u <= upper`` plus the braking decision it contains by construction."""

    H: np.ndarray  # (M, 2)
    lower: np.ndarray  # (M,) (-inf where one-sided)
    upper: np.ndarray  # (M,)
    brake: np.ndarray  # (2,) the braking decision (holonomic velocity, or (v, omega))


def brake_velocity(v_now: np.ndarray, max_accel: float, dt: float) -> np.ndarray:
    """(2,) [m/s] velocity after braking at ``max_accel`` for ``dt``, never reversing."""
    speed = float(np.hypot(v_now[0], v_now[1]))
    step = max_accel * dt
    if speed <= step:
        return np.zeros(2)
    return v_now * ((speed - step) / speed)


def polygon_normals(first_vertex_angle: float) -> np.ndarray:
    """(16, 2) outward unit normals of a regular 16-gon with a vertex at ``first_vertex_angle`` [rad]."""
    angles = first_vertex_angle + math.pi / SIDES + 2.0 * math.pi * np.arange(SIDES) / SIDES
    return np.stack([np.cos(angles), np.sin(angles)], axis=1)


_SPEED_NORMALS = polygon_normals(0.0)
_NO_LOWER = np.full(2 * SIDES, -np.inf)  # the holonomic rows are one-sided (shared: read-only)
_NO_LOWER.flags.writeable = False


def holonomic_hard_set(v_now: np.ndarray, limits: RobotLimits, dt: float) -> HardSet:
    """Speed polygon and brake-oriented acceleration polygon for a holonomic base.

    Args:
        v_now: (2,) [m/s] current planning-frame velocity (finite).
        limits: robot limits (``max_speed``, ``max_accel``).
        dt: [s] control period.
    """
    brake = brake_velocity(v_now, limits.max_accel, dt)
    speed = float(np.hypot(v_now[0], v_now[1]))
    toward_stop = math.atan2(-v_now[1], -v_now[0]) if speed > 0 else 0.0
    accel_normals = polygon_normals(toward_stop)
    speed_bound = np.maximum(limits.max_speed * _COS, np.maximum(_SPEED_NORMALS @ brake, _SPEED_NORMALS @ v_now))
    accel_bound = limits.max_accel * dt * _COS + accel_normals @ v_now
    H = np.concatenate([_SPEED_NORMALS, accel_normals])
    upper = np.concatenate([speed_bound, accel_bound])
    return HardSet(H, _NO_LOWER, upper, brake)


def unicycle_hard_set(v_now: float, limits: RobotLimits, dt: float, max_reverse_speed: float) -> HardSet:
    """Speed, acceleration and yaw-rate boxes for a unicycle base; ``v_now`` [m/s] forward speed."""
    step = limits.max_accel * dt
    v_brake = math.copysign(max(abs(v_now) - step, 0.0), v_now)
    H = np.array([[1.0, 0.0], [1.0, 0.0], [0.0, 1.0]])
    lower = np.array([min(-max_reverse_speed, v_brake), v_now - step, -limits.max_yaw_rate])
    upper = np.array([max(limits.max_speed, v_brake), v_now + step, limits.max_yaw_rate])
    return HardSet(H, lower, upper, np.array([v_brake, 0.0]))
