"""The MuJoCo robot: a differential-drive base (two driven wheels, two ball casters).

A mecanum base needs rollers (or an anisotropic friction model MuJoCo does not have), so the
base is differential: the world's actuator limits (``robot.kinematics: unicycle``) give a forward
speed and a yaw rate, which become wheel-speed targets of two velocity servos with bounded
torque. Wheels grip the floor through MuJoCo's friction cones, so the base tracks its commands
through contact, lag and slip; it is never set to a velocity.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

ROBOT_MASS_KG = 60.0  # as the 2D world's robot body (jppd_core.sim.world.ROBOT_MASS)
WHEEL_RADIUS_M = 0.06
WHEEL_HALF_WIDTH_M = 0.015
WHEEL_MASS_KG = 1.0
CASTER_RADIUS_M = 0.03
CHASSIS_BOTTOM_M = 0.05  # [m] above the floor
CHASSIS_TOP_M = 0.45
# Wheel servo: torque = kv (target - speed), bounded. The bound (15 N m, 250 N at the rim) is
# above what friction can pass (about mu x 150 N per wheel), so a sharp change of target slips.
DRIVE_KV_NMS = 3.0  # [N m s/rad]
DRIVE_TORQUE_NM = 15.0  # [N m]


@dataclass(frozen=True)
class BaseGeometry:
    """Where the wheels and casters sit on a base of ``radius`` [m] (body frame at axle height)."""

    radius: float  # [m] chassis radius = the scenario's robot.radius
    half_track: float  # [m] lateral offset of each wheel's centre
    caster_x: float  # [m] fore / aft offset of the two casters

    @classmethod
    def for_radius(cls, radius: float) -> "BaseGeometry":
        return cls(radius=radius, half_track=0.8 * radius - WHEEL_HALF_WIDTH_M, caster_x=0.7 * radius)

    def wheel_targets(self, forward: float, yaw_rate: float) -> np.ndarray:
        """(2,) [rad/s] left and right wheel speeds for ``forward`` [m/s] and ``yaw_rate`` [rad/s]."""
        return np.array([forward - yaw_rate * self.half_track,
                         forward + yaw_rate * self.half_track]) / WHEEL_RADIUS_M

    def wheel_odometry(self, wheel_speeds: np.ndarray) -> tuple[float, float]:
        """Forward speed [m/s] and yaw rate [rad/s] the encoders' (2,) [rad/s] wheel speeds imply
        when nothing slips (dead reckoning: slip shows up as odometry drift, as on a real base)."""
        left, right = float(wheel_speeds[0]) * WHEEL_RADIUS_M, float(wheel_speeds[1]) * WHEEL_RADIUS_M
        return 0.5 * (left + right), (right - left) / (2.0 * self.half_track)

    def slip(self, wheel_speeds: np.ndarray, forward: float, yaw_rate: float) -> np.ndarray:
        """(2,) [m/s] rim speed minus ground speed of each wheel (0 when rolling without slip).

        Args:
            wheel_speeds: (2,) [rad/s] left, right.
            forward: [m/s] the base's velocity along its heading; yaw_rate: [rad/s] its yaw rate.
        """
        ground = np.array([forward - yaw_rate * self.half_track, forward + yaw_rate * self.half_track])
        return np.asarray(wheel_speeds, float) * WHEEL_RADIUS_M - ground
