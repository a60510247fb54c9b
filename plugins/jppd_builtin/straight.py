"""Planner ``straight``: drive at the goal, ignoring everyone, and stop on it.

Parameters (``stack.planner.params``):

| name | type | default | unit | meaning |
|---|---|---|---|---|
| ``speed`` | float > 0 or null | null | m/s | cruise speed; null: the robot's ``max_speed`` (never above it) |
| ``decel`` | float > 0 or null | null | m/s^2 | deceleration used to stop on the goal; null: ``max_accel`` |

The trajectory (K = ``context.horizon_steps`` steps at the control period) runs along the straight
line to the goal with speed ``min(speed, sqrt(2 decel d), d / dt)``, ``d`` the remaining distance,
so it comes to rest on the goal. The command comes from ``jppd_core.adapters.trajectory_to_command``
(pure pursuit for a unicycle base). A baseline and a sanity check, not a safe planner.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from jppd_core.adapters import trajectory_to_command
from jppd_core.interfaces import ComponentContext, Planner
from jppd_core.types import Forecast, Observation, Plan, Tracks


class StraightParams(BaseModel):
    """Parameters of ``straight`` (see the module table)."""

    model_config = ConfigDict(extra="forbid", frozen=True, strict=True)

    speed: float | None = Field(None, gt=0, allow_inf_nan=False)  # [m/s]
    decel: float | None = Field(None, gt=0, allow_inf_nan=False)  # [m/s^2]


def straight_line_profile(distance: float, steps: int, dt: float, speed: float, decel: float) -> np.ndarray:
    """(steps,) [m] arc length along a straight line that cruises at ``speed`` and stops at ``distance``."""
    s = np.zeros(steps)
    travelled = 0.0
    for k in range(steps):
        remaining = max(distance - travelled, 0.0)
        v = min(speed, float(np.sqrt(2.0 * decel * remaining)), remaining / dt)
        travelled = min(distance, travelled + v * dt)
        s[k] = travelled
    return s


class StraightPlanner(Planner):
    """Straight at the goal at cruise speed, decelerating to stop on it."""

    uses_predictions = False

    def __init__(self, context: ComponentContext, params: StraightParams | Mapping[str, Any] | None = None):
        super().__init__(context)
        self.params = StraightParams.model_validate(params if params is not None else {})

    @classmethod
    def from_params(cls, params: Mapping[str, Any], context: ComponentContext) -> "StraightPlanner":
        return cls(context, params)

    def _plan(self, observation: Observation, tracks: Tracks, forecast: Forecast | None) -> Plan:
        limits, dt = self.context.robot, self.context.control_period
        goal = observation.goal.position - observation.robot.position  # (2,) [m]
        distance = float(np.hypot(goal[0], goal[1]))
        speed = min(self.params.speed or limits.max_speed, limits.max_speed)
        decel = self.params.decel or limits.max_accel
        direction = goal / distance if distance > 1e-9 else np.zeros(2)
        s = straight_line_profile(distance, self.context.horizon_steps, dt, speed, decel)
        trajectory = observation.robot.position + s[:, None] * direction  # (K, 2) [m]
        return Plan(
            stamp=observation.stamp,
            trajectory=trajectory,
            dt=dt,
            command=trajectory_to_command(trajectory - observation.robot.position, dt, limits),
            diagnostics={"distance_to_goal": distance},
        )
