"""Planner ``vo``: velocity obstacles (Fiorini and Shiller 1998), truncated by a time horizon.

Parameters (``stack.planner.params``):

| name | type | default | unit | meaning |
|---|---|---|---|---|
| ``time_horizon`` | float > 0 | 2.0 | s | truncation of the participants' velocity obstacles |
| ``static_time_horizon`` | float > 0 | 1.0 | s | truncation of the obstacles of walls, polygon edges and disc props |
| ``reach_time`` | float > 0 | 0.5 | s | the candidate set is what ``max_accel`` reaches in this time |
| ``velocity_resolution`` | float > 0 | 0.05 | m/s | grid step of the candidate velocities |
| ``angle_resolution`` | float > 0 | 0.05 | rad | grid step of the candidate directions (unicycle) |
| ``margin`` | float >= 0 | 0.05 | m | added to the combined radius of each participant's cone |
| ``static_margin`` | float >= 0 | 0.03 | m | added to the robot radius against static geometry |
| ``neighbour_distance`` | float > 0 | 6.0 | m | participants and static edges farther away are ignored |

Each cycle:

1. **Preferred velocity** toward the goal at ``min(max_speed, sqrt(2 max_accel d), d / dt)``.
2. **Candidates.** A grid over the reachable set: holonomic, the disc of radius
   ``max_accel reach_time`` around the current velocity (grid anchored at it) within
   ``|v| <= max_speed``, plus the preferred velocity moved into that disc; unicycle, forward speeds
   within ``max_accel reach_time`` of the current one (``>= 0``) times directions within
   ``max_yaw_rate reach_time`` of the heading.
3. **Velocity obstacles.** For participant ``i`` at relative position ``p_i`` with tracked velocity
   ``v_i`` and combined radius ``R_i = r_robot + r_i + margin``, the truncated cone
   ``VO_i = {v : |p_i - (v - v_i) t| < R_i for some t in [0, time_horizon]}``; for a disc prop
   the same with ``v_i = 0`` and ``static_time_horizon``; for a wall or polygon edge the set of
   velocities whose straight path enters the segment's capsule of radius
   ``r_robot + static_margin`` within ``static_time_horizon``. For a unicycle the static check
   follows the arc the robot actually drives toward each candidate (the pure pursuit of
   ``velocity_to_command``), not the straight line. Membership is tested exactly through
   each candidate's time to collision (``t_c < horizon`` means inside the truncated cone).
   Already within ``R_i`` of someone, the velocities that close in are inside, those that open up
   are outside.
4. **Choice.** The admissible candidate (outside every VO) closest to the preferred velocity. If
   none is admissible, the least bad: the one whose earliest time to collision (each divided by
   its horizon) is largest, ties to the slowest, then to the closest to the preferred velocity;
   counted in
   ``diagnostics["fallbacks"]`` (per episode).

Predictions: VO uses the participants' current **tracked velocities** (the classic constant-velocity
assumption of the cones), not a predictor's forecast, so ``uses_predictions = False`` and the loop
skips the predictor. Command: ``jppd_core.adapters.velocity_to_command`` (a unicycle turns toward the
chosen velocity by pure pursuit). The plan is the chosen velocity held for ``context.horizon_steps``
steps (a unicycle: the arc of its command).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from jppd_core.adapters import DEFAULT_LOOKAHEAD_TIME, velocity_to_command
from jppd_core.errors import NonFiniteOutput
from jppd_core.interfaces import ComponentContext, Planner
from jppd_core.types import Command, Forecast, Observation, Plan, RobotLimits, StaticMap, Tracks
from jppd_reactive.geometry import (
    capsule_time_to_collision,
    disc_time_to_collision,
    nearby_map,
    path_static_clearance,
    point_clearance,
    point_segment_distance,
)


class VoParams(BaseModel):
    """Parameters of ``vo`` (see the module table)."""

    model_config = ConfigDict(extra="forbid", frozen=True, strict=True)

    time_horizon: float = Field(2.0, gt=0, allow_inf_nan=False)  # [s]
    static_time_horizon: float = Field(1.0, gt=0, allow_inf_nan=False)  # [s]
    reach_time: float = Field(0.5, gt=0, le=10.0, allow_inf_nan=False)  # [s]
    velocity_resolution: float = Field(0.05, gt=0, le=1.0, allow_inf_nan=False)  # [m/s]
    angle_resolution: float = Field(0.05, gt=0, le=1.0, allow_inf_nan=False)  # [rad]
    margin: float = Field(0.05, ge=0, allow_inf_nan=False)  # [m]
    static_margin: float = Field(0.03, ge=0, allow_inf_nan=False)  # [m]
    neighbour_distance: float = Field(6.0, gt=0, allow_inf_nan=False)  # [m]


def command_path(command: Command, steps: int, dt: float) -> np.ndarray:
    """(steps, 2) [m] positions from the origin under a constant planning-frame command.

    With ``yaw_rate`` = 0 or a holonomic command (vx, vy) the path is straight; a unicycle command
    (v, 0, omega) follows its arc.
    """
    t = dt * np.arange(1, steps + 1)
    v, w = command.vx, command.yaw_rate
    if abs(command.vy) > 0 or abs(w) < 1e-6:
        return np.outer(t, [command.vx, command.vy])
    return np.stack([v / w * np.sin(w * t), v / w * (1.0 - np.cos(w * t))], axis=-1)


def pursuit_commands(cand: np.ndarray, limits: RobotLimits, lookahead_time: float = DEFAULT_LOOKAHEAD_TIME) -> np.ndarray:
    """(C, 2) unicycle commands (v [m/s], omega [rad/s]) that ``velocity_to_command`` gives for each velocity.

    The same pure-pursuit geometry as ``jppd_core.adapters`` (a test checks them against each other),
    vectorised over the candidates (C, 2) [m/s].
    """
    speed = np.minimum(np.linalg.norm(cand, axis=1), limits.max_speed)
    alpha = np.arctan2(cand[:, 1], cand[:, 0])
    dist = np.maximum(speed * lookahead_time, 1e-12)
    kappa = 2.0 * np.sin(alpha) / dist
    v = speed * np.cos(alpha)
    w = v * kappa
    clip = np.abs(w) > limits.max_yaw_rate
    w = np.where(clip, np.sign(w) * limits.max_yaw_rate, w)
    v = np.where(clip, limits.max_yaw_rate / np.maximum(np.abs(kappa), 1e-12), v)
    behind = np.abs(alpha) >= np.pi / 2
    v = np.where(behind, 0.0, v)
    w = np.where(behind, np.where(alpha >= 0, 1.0, -1.0) * limits.max_yaw_rate, w)
    still = speed * lookahead_time < 1e-9
    return np.stack([np.where(still, 0.0, v), np.where(still, 0.0, w)], axis=-1)


def arc_paths(commands: np.ndarray, times: np.ndarray) -> np.ndarray:
    """(C, T, 2) [m] positions at ``times`` (T,) [s] under constant unicycle commands (C, 2) = (v, omega)."""
    v, w = commands[:, 0:1], commands[:, 1:2]
    small = np.abs(w) < 1e-6
    ws = np.where(small, 1.0, w)
    x = np.where(small, v * times, v / ws * np.sin(ws * times))
    y = np.where(small, 0.5 * v * w * times**2, v / ws * (1.0 - np.cos(ws * times)))
    return np.stack([x, y], axis=-1)


class VoPlanner(Planner):
    """Samples the reachable velocities and keeps the admissible one nearest the preferred velocity."""

    uses_predictions = False

    def __init__(self, context: ComponentContext, params: VoParams | Mapping[str, Any] | None = None):
        super().__init__(context)
        self.params = VoParams.model_validate(params if params is not None else {})
        self._fallbacks = 0

    @classmethod
    def from_params(cls, params: Mapping[str, Any], context: ComponentContext) -> "VoPlanner":
        return cls(context, params)

    def reset(self, seed: int) -> None:
        self._fallbacks = 0

    def preferred_velocity(self, goal: np.ndarray) -> np.ndarray:
        """(2,) [m/s] toward ``goal`` (2,) [m], slowing down to stop on it."""
        lim, dt = self.context.robot, self.context.control_period
        d = float(np.linalg.norm(goal))
        if d < 1e-9:
            return np.zeros(2)
        return goal / d * min(lim.max_speed, math.sqrt(2.0 * lim.max_accel * d), d / dt)

    def candidates(self, velocity: np.ndarray, preferred: np.ndarray) -> np.ndarray:
        """(C, 2) [m/s] planar velocities in the reachable set (planning frame)."""
        p, lim = self.params, self.context.robot
        reach = lim.max_accel * p.reach_time
        if lim.kinematics == "unicycle":
            v0 = max(float(velocity[0]), 0.0)
            lo, hi = max(0.0, v0 - reach), min(lim.max_speed, v0 + reach)
            speeds = np.unique(np.concatenate([np.arange(lo, hi, p.velocity_resolution), [hi]]))
            turn = min(math.pi, lim.max_yaw_rate * p.reach_time)
            m = int(math.floor(turn / p.angle_resolution + 1e-9))
            angles = np.unique(np.concatenate([p.angle_resolution * np.arange(-m, m + 1), [-turn, turn]]))
            s, a = np.meshgrid(speeds, angles, indexing="ij")
            return np.stack([(s * np.cos(a)).ravel(), (s * np.sin(a)).ravel()], axis=-1)
        v0 = np.asarray(velocity, dtype=np.float64)
        n = int(math.floor(reach / p.velocity_resolution + 1e-9))
        steps = p.velocity_resolution * np.arange(-n, n + 1)
        gx, gy = np.meshgrid(steps, steps, indexing="ij")
        offsets = np.stack([gx.ravel(), gy.ravel()], axis=-1)
        offsets = offsets[np.linalg.norm(offsets, axis=1) <= reach + 1e-9]
        delta = preferred - v0
        nd = float(np.linalg.norm(delta))
        pref = v0 + (delta if nd <= reach else delta * (reach / nd))
        cand = np.vstack([v0 + offsets, pref[None], np.zeros((1, 2))])
        return cand[np.linalg.norm(cand, axis=1) <= lim.max_speed + 1e-9]

    def times_to_collision(self, cand: np.ndarray, tracks: Tracks, static_map: StaticMap,
                           near: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Times to collision (C, N') [s] with the near participants and (C, S') with static shapes."""
        p, lim = self.params, self.context.robot
        pos, vel = tracks.positions[near], tracks.velocities[near]
        reach = tracks.radii[near] + lim.radius + p.margin
        dyn = disc_time_to_collision(pos[None], cand[:, None, :] - vel[None], reach[None])
        if lim.kinematics == "unicycle":
            return dyn, self.arc_static_times(cand, static_map)[:, None]
        parts = [np.full((len(cand), 0), np.inf)]
        edges = static_map.all_segments()
        if len(edges):
            keep = point_segment_distance(np.zeros(2), edges[:, 0], edges[:, 1]) <= p.neighbour_distance
            parts.append(capsule_time_to_collision(edges[keep, 0], edges[keep, 1], cand, lim.radius + p.static_margin))
        discs = static_map.discs
        if len(discs):
            parts.append(disc_time_to_collision(discs[None, :, :2], cand[:, None, :],
                                                (discs[:, 2] + lim.radius + p.static_margin)[None]))
        return dyn, np.concatenate(parts, axis=1)

    def arc_static_times(self, cand: np.ndarray, static_map: StaticMap) -> np.ndarray:
        """(C,) [s] first time the arc a unicycle drives for each candidate comes within ``static_margin``.

        A unicycle does not move along the chosen velocity but along the pure-pursuit arc toward
        it, so the static check follows that arc (sampled at the control period, swept exactly near
        shapes) up to ``static_time_horizon``; ``inf`` when it stays clear.
        """
        p, lim, dt = self.params, self.context.robot, self.context.control_period
        steps = max(1, int(math.ceil(p.static_time_horizon / dt - 1e-9)))
        times = dt * np.arange(steps + 1)
        paths = arc_paths(pursuit_commands(cand, lim), times)  # (C, T + 1, 2)
        reach = lim.max_speed * times[-1] + lim.radius + p.static_margin
        clear = path_static_clearance(paths, nearby_map(static_map, reach), lim.radius, exact_below=p.static_margin)
        # Already within the margin: only arcs that get closer than now are in the obstacle.
        now = float(point_clearance(np.zeros(2), static_map)) - lim.radius
        contact = clear < min(p.static_margin, now - 1e-9)
        return np.where(contact.any(axis=1), times[contact.argmax(axis=1)], np.inf)

    def _plan(self, observation: Observation, tracks: Tracks, forecast: Forecast | None) -> Plan:
        p, lim, dt = self.params, self.context.robot, self.context.control_period
        robot = observation.robot
        goal = observation.goal.position - robot.position
        preferred = self.preferred_velocity(goal)
        cand = self.candidates(robot.velocity, preferred)
        if not np.all(np.isfinite(cand)):
            raise NonFiniteOutput("vo: the candidate velocities are not finite (robot velocity?)")
        near = np.linalg.norm(tracks.positions - robot.position, axis=1) <= p.neighbour_distance
        rel_tracks = Tracks(tracks.stamp, tracks.ids, tracks.positions - robot.position, tracks.velocities,
                            tracks.radii, tracks.covariances, tracks.history, tracks.history_valid,
                            tracks.history_dt, tracks.classes)
        dyn, sta = self.times_to_collision(cand, rel_tracks, observation.static_map, near)
        # Earliest time to collision as a share of its horizon; >= 1 means outside every cone.
        worst = np.minimum(dyn.min(axis=1, initial=np.inf) / p.time_horizon,
                           sta.min(axis=1, initial=np.inf) / p.static_time_horizon)
        deviation = np.linalg.norm(cand - preferred, axis=1)
        admissible = worst >= 1.0
        fallback = not bool(admissible.any())
        if fallback:
            self._fallbacks += 1
            # Ties (typically every candidate already at 0) go to the slowest: brake, don't push on.
            speed = np.round(np.linalg.norm(cand, axis=1), 9)
            best = int(np.lexsort((deviation, speed, -np.round(np.minimum(worst, 1.0), 9)))[0])
        else:
            best = int(np.argmin(np.where(admissible, deviation, np.inf)))
        v = cand[best]
        command = velocity_to_command(v, lim)
        trajectory = robot.position + command_path(command, self.context.horizon_steps, dt)
        return Plan(
            stamp=observation.stamp, trajectory=trajectory, dt=dt, command=command,
            diagnostics={
                "preferred_velocity": preferred.copy(), "chosen_velocity": v.copy(),
                "candidates": int(len(cand)), "admissible": int(admissible.sum()),
                "fallback": fallback, "fallbacks": self._fallbacks,
                "participants": int(near.sum()), "min_time_to_collision_ratio": float(min(worst[best], 1e9)),
            },
        )
