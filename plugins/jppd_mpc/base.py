"""What both MPC planners share: build once, warm start in the world frame, forced failures, fallback.

Cycle: (1) ask ``context.faults.force_failure("planner", stamp)`` once; (2) the initial
guess is the previous solution shifted by the number of control periods since it was computed,
stored frame-free (holonomic velocities in the world frame, unicycle speeds and yaw rates as
they are) because the planning frame moves every cycle; without one (first cycle, after a
failure) a braking guess; (3) solve with the iteration cap; a warm start that ends unusable is
retried from the braking guess, and so is
one that needs clearance slack above ``RETRY_SLACK`` (the better objective wins); (4) a usable result gives the plan and is stored.

Declared fallback: every failure (forced, ipopt failure, non-finite iterate, iteration cap without
a usable point) raises ``jppd_core.errors.SolverFailure``; the closed loop then brakes (nominal
command zero, decelerated at ``max_accel`` by the actuator stage) and counts it under
``solver_failure``. The planner also counts its failures by reason in ``fallbacks``.
"""

from __future__ import annotations

from abc import abstractmethod
from typing import Any

import numpy as np

from jppd_core.adapters import velocity_to_command
from jppd_core.errors import SolverFailure
from jppd_core.interfaces import ComponentContext, Planner, context_value
from jppd_core.types import Command, Forecast, Observation, Plan, Tracks
from jppd_mpc.robot_model import braking_guess, rollout, shifted_guess, to_world
from jppd_mpc.solver import NlpSolver, SolveResult


def goal_reference(goal: np.ndarray, steps: int, dt: float, speed: float, decel: float) -> np.ndarray:
    """(steps, 2) [m] points along the straight line to ``goal`` at ``min(speed, sqrt(2 decel d), d / dt)``."""
    distance = float(np.hypot(goal[0], goal[1]))
    direction = goal / distance if distance > 1e-9 else np.zeros(2)
    s, travelled = np.zeros(steps), 0.0
    for k in range(steps):
        remaining = max(distance - travelled, 0.0)
        travelled = min(distance, travelled + min(speed, np.sqrt(2.0 * decel * remaining), remaining / dt) * dt)
        s[k] = travelled
    return s[:, None] * direction[None]


RETRY_SLACK = 0.02  # [m] a warm-started solution needing more slack than this is checked against a cold start


class MpcPlannerBase(Planner):
    """Template of a CasADi MPC planner; subclasses build the NLP and fill its parameters."""

    name = "mpc"

    def __init__(self, context: ComponentContext, steps: int):
        super().__init__(context)
        self.steps = int(steps)  # K of the NLP
        self.solver: NlpSolver = self._build()
        self._stored: tuple[float, np.ndarray] | None = None  # (stamp, frame-free controls)
        self.fallbacks: dict[str, int] = {}
        self.last_result: SolveResult | None = None

    # ------------------------------------------------------------------ subclass interface
    @abstractmethod
    def _build(self) -> NlpSolver:
        """Build the NLP once (horizon ``self.steps``)."""

    @abstractmethod
    def _values(self, observation: Observation, tracks: Tracks, forecast: Forecast | None,
                guess_positions: np.ndarray) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        """Parameter blocks for this cycle and diagnostics about them."""

    @abstractmethod
    def _full_guess(self, w0: np.ndarray, values: dict[str, np.ndarray]) -> np.ndarray:
        """The NLP's whole initial guess from the robot controls ``w0`` (2K,)."""

    # ------------------------------------------------------------------ lifecycle
    def reset(self, seed: int) -> None:
        self._stored = None
        self.fallbacks = {}
        self.last_result = None

    def _fail(self, reason: str, detail: str) -> None:
        self.fallbacks[reason] = self.fallbacks.get(reason, 0) + 1
        raise SolverFailure(f"{self.name}: {detail} (fallback: brake)")

    @staticmethod
    def _max_slack(result: SolveResult) -> float:
        return float(np.max(result.extras.get("slack", np.zeros(0)), initial=0.0))

    def _warm_guess(self, observation: Observation) -> np.ndarray | None:
        if self._stored is None:
            return None
        stamp, stored = self._stored
        shift = int(round((observation.stamp - stamp) / self.context.control_period))
        if not 1 <= shift < self.steps:
            return None
        return shifted_guess(self.context.robot, stored, observation.frame, shift)

    def _attempt(self, observation: Observation, tracks: Tracks, forecast: Forecast | None,
                 w0: np.ndarray) -> tuple[SolveResult, dict[str, Any]]:
        guess_positions = rollout(self.context.robot, w0, self.context.control_period, observation.robot.heading)
        values, info = self._values(observation, tracks, forecast, guess_positions)
        return self.solver.solve(self._full_guess(w0, values), values), info

    def _plan(self, observation: Observation, tracks: Tracks, forecast: Forecast | None) -> Plan:
        limits, dt = self.context.robot, self.context.control_period
        faults = context_value(self.context, "faults")
        if faults is not None and faults.force_failure("planner", observation.stamp):
            self._fail("forced", "forced solver failure")
        robot = observation.robot
        cold = braking_guess(limits, robot.velocity, robot.heading, dt, self.steps)
        warm = self._warm_guess(observation)
        result, info = self._attempt(observation, tracks, forecast, cold if warm is None else warm)
        retried = False
        # A warm start may sit in a local minimum that cuts through someone (a non-convex problem
        # remembers the side it chose); when it fails or needs slack, try braking too, keep the better.
        if warm is not None and (not result.accepted or self._max_slack(result) > RETRY_SLACK):
            retried = True
            other, other_info = self._attempt(observation, tracks, forecast, cold)
            if other.accepted and (not result.accepted or other.objective < result.objective):
                result, info = other, other_info
        self.last_result = result
        if not result.accepted:
            self._stored = None
            reason = "non_finite" if not np.isfinite(result.hard_violation) else result.status
            self._fail(reason, f"ipopt {result.status} after {result.iterations} iterations, "
                               f"hard violation {result.hard_violation:.2e}")
        K = self.steps
        w = result.x[: 2 * K]
        self._stored = (observation.stamp, to_world(limits, w, observation.frame))
        trajectory = self._trajectory(w, robot.heading)
        if limits.kinematics == "holonomic":
            command = velocity_to_command(w[0:2], limits)
        else:
            command = Command(float(np.clip(w[0], 0.0, limits.max_speed)), 0.0,
                              float(np.clip(w[K], -limits.max_yaw_rate, limits.max_yaw_rate)))
        diagnostics = {"status": result.status, "iterations": result.iterations, "warm_start": warm is not None,
                       "retried": retried, "objective": result.objective, **info}
        diagnostics["max_slack"] = self._max_slack(result)
        return Plan(observation.stamp, trajectory, dt, command, diagnostics=diagnostics)

    def _trajectory(self, w: np.ndarray, heading: float) -> np.ndarray:
        """(K_ctx, 2) [m] the planned positions, the last control held beyond the NLP's horizon."""
        K, K_ctx = self.steps, self.context.horizon_steps
        if K_ctx > K:
            if self.context.robot.kinematics == "holonomic":
                u = w.reshape(K, 2)
                w = np.concatenate([u, np.repeat(u[-1:], K_ctx - K, axis=0)]).reshape(-1)
            else:
                w = np.concatenate([w[:K], np.repeat(w[K - 1], K_ctx - K), w[K:], np.repeat(w[-1], K_ctx - K)])
        traj = rollout(self.context.robot, w, self.context.control_period, heading)
        return traj[:K_ctx]
