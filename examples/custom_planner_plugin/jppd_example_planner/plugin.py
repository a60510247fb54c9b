"""Planner ``cautious_straight``: straight to the goal, but stop while anyone is close.

| param | default | unit | meaning |
|---|---|---|---|
| ``speed`` | 0.8 | m/s | cruise speed (capped at the robot's max_speed) |
| ``stop_distance`` | 1.0 | m | stop while any track's centre is closer than this |
"""

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from jppd_core.adapters import trajectory_to_command
from jppd_core.hookspecs import ComponentInfo, hookimpl
from jppd_core.interfaces import Planner
from jppd_core.types import Command, Plan


class CautiousStraightParams(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, strict=True)
    speed: float = Field(0.8, gt=0)  # [m/s]
    stop_distance: float = Field(1.0, ge=0)  # [m]


class CautiousStraightPlanner(Planner):
    uses_predictions = False

    def __init__(self, context, params):
        super().__init__(context)
        self.params = CautiousStraightParams.model_validate(params)

    def _plan(self, observation, tracks, forecast):
        dt, limits, K = self.context.control_period, self.context.robot, self.context.horizon_steps
        goal = observation.goal.position  # planning frame: the robot is at the origin
        distance = float(np.linalg.norm(goal))
        near = np.linalg.norm(tracks.positions, axis=1) < self.params.stop_distance
        if near.any() or distance < 1e-6:
            return Plan(observation.stamp, np.zeros((K, 2)), dt, Command.stop(), diagnostics={"stopped": True})
        step = min(self.params.speed, limits.max_speed) * dt
        s = np.minimum(step * np.arange(1, K + 1), distance)  # (K,) [m] along the line, ends on the goal
        trajectory = s[:, None] * goal / distance
        return Plan(observation.stamp, trajectory, dt, trajectory_to_command(trajectory, dt, limits),
                    diagnostics={"stopped": False})


@hookimpl
def jppd_register_planners():
    return [
        ComponentInfo(
            "cautious_straight", "planner", lambda params, context: CautiousStraightPlanner(context, params),
            "Straight to the goal; stops while any track is within stop_distance.", CautiousStraightParams,
        )
    ]
