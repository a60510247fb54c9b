"""``jppd_hybrid``: JPPD's joint samples plus deterministic candidates, scored by the same selector.

Beside the M learned samples the selector sees, every cycle:

* ``previous``: the last selected plan shifted by one step (the plan the robot is already on);
* ``route``: the static shortest path to the goal (computed once per episode in the world frame,
  again when the robot strays ``reroute_m`` from it) driven at full speed from the robot's
  closest point on it;
* ``mpc_cv``: the plan of the ``mpc_cv`` planner (jppd_mpc) against constant-velocity forecasts.

Each candidate's participant rows are the samples' mean (the selector's risk is taken against
every sample's rows, ``risk_over = "all"``). What it adds over JPPD is what the learned sampler
cannot propose; what JPPD adds over it is the share of cycles a sample wins
(``counts["chosen_<kind>"]``).
"""

from __future__ import annotations

from typing import Any, Mapping

import numpy as np
from jppd_core.errors import PlannerFailure
from jppd_core.interfaces import ComponentContext
from jppd_core.shortest_path import closest_on_polyline, points_along, shortest_path
from jppd_core.types import Forecast, Observation, Tracks

from .planner import JointPlanner, fit_length
from .planner_params import HYBRID_KINDS as KINDS
from .planner_params import HybridParams



class HybridPlanner(JointPlanner):
    """JointPlanner whose candidate set also holds the shifted plan, the route and mpc_cv's plan."""

    params_model = HybridParams

    def __init__(self, context: ComponentContext, params: Mapping[str, Any] | HybridParams | None = None):
        super().__init__(context, params)
        self.mpc = None
        if "mpc_cv" in self.params.candidates:
            from jppd_mpc.mpc_cv import MpcCvPlanner

            self.mpc = MpcCvPlanner(context)
        self._route_world: np.ndarray | None = None

    def reset(self, seed: int) -> None:
        super().reset(seed)
        if self.mpc is not None:
            self.mpc.reset(seed)
        self._route_world = None
        self.counts.update({f"chosen_{k}": 0 for k in ("sample", *KINDS)})

    def extra_candidates(self, observation: Observation, tracks: Tracks, rot: np.ndarray) -> tuple[list[str], np.ndarray]:
        """The candidate kinds and their robot paths (E, K, 2) [m] in the canonical frame."""
        k, dt = self.cfg.horizon, self.cfg.dt
        kinds, paths = [], []
        frame = observation.frame
        shifted = self.shifted_previous(observation) if "previous" in self.params.candidates else None
        if shifted is not None:
            kinds.append("previous")
            paths.append(shifted)
        if "route" in self.params.candidates:
            route = self._route(observation)
            if route is not None:
                kinds.append("route")
                paths.append(points_along(frame.points_to_frame(route), observation.robot.position,
                                        self.context.robot.max_speed * dt, k))
        if self.mpc is not None:
            try:
                plan = self.mpc.plan(observation, tracks, self._cv_forecast(observation, tracks))
            except PlannerFailure:
                plan = None
            if plan is not None and len(plan.trajectory):
                kinds.append("mpc_cv")
                paths.append(fit_length(np.asarray(plan.trajectory, float), k))
        if not paths:
            return [], np.zeros((0, k, 2))
        return kinds, np.stack(paths) @ rot.T

    def _route(self, observation: Observation) -> np.ndarray | None:
        """(P, 2) [m] world-frame route to the goal, recomputed when the robot strays from it."""
        frame = observation.frame
        here = frame.points_to_world(observation.robot.position[None])[0]
        if self._route_world is not None and closest_on_polyline(self._route_world, here)[2] <= self.params.reroute_m:
            return self._route_world
        pos, goal = observation.robot.position, observation.goal.position
        reach = float(np.linalg.norm(goal - pos)) + 10.0
        bounds = (float(pos[0] - reach), float(pos[1] - reach), float(pos[0] + reach), float(pos[1] + reach))
        path = shortest_path(observation.static_map, pos, goal, self.context.robot.radius + 0.05, bounds)
        self._route_world = None if path is None or len(path) < 2 else frame.points_to_world(path)
        return self._route_world

    def _cv_forecast(self, observation: Observation, tracks: Tracks) -> Forecast:
        steps = np.arange(1, self.context.horizon_steps + 1) * self.context.control_period
        traj = tracks.positions[:, None] + tracks.velocities[:, None] * steps[None, :, None]
        return Forecast(observation.stamp, tracks.ids, traj[None], np.ones(1), self.context.control_period)


route_path = points_along  # the name the tests and older callers use

__all__ = ["HybridParams", "HybridPlanner", "KINDS", "route_path"]
