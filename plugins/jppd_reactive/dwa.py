"""Planner ``dwa``: the dynamic window approach (Fox, Burgard and Thrun 1997).

Parameters (``stack.planner.params``):

| name | type | default | unit | meaning |
|---|---|---|---|---|
| ``velocity_resolution`` | float > 0 | 0.03 | m/s | grid step of the window: (vx, vy) per axis (holonomic), forward speed v (unicycle) |
| ``yaw_rate_resolution`` | float > 0 | 0.1 | rad/s | grid step of omega in [-max_yaw_rate, max_yaw_rate] (unicycle) |
| ``rollout_steps`` | int >= 1 or null | null | - | rollout length in control periods; null: ``context.horizon_steps`` |
| ``w_progress`` | float >= 0 | 1.0 | - | weight of goal progress (reduction of the distance to the goal) |
| ``w_heading`` | float >= 0 | 0.1 | - | weight of Fox et al.'s heading term (final heading vs bearing to the goal) |
| ``w_clearance`` | float >= 0 | 0.4 | - | weight of the clearance to participants along their predicted motion |
| ``w_static_clearance`` | float >= 0 | 0.2 | - | weight of the clearance to walls and props |
| ``w_velocity`` | float >= 0 | 0.2 | - | weight of the speed |
| ``clearance_cap`` | float > 0 | 1.0 | m | participant clearance above this scores as this |
| ``static_clearance_cap`` | float > 0 | 0.3 | m | static clearance above this scores as this |
| ``margin`` | float >= 0 | 0.05 | m | a rollout closer than this (edge to edge) to a participant is inadmissible |
| ``static_margin`` | float >= 0 | 0.03 | m | the same for walls and props |
| ``brake_decel`` | float > 0 or null | null | m/s^2 | deceleration of the stopping condition; null: ``max_accel`` |
| ``forecast_risk`` | ``worst`` or ``expected`` | ``worst`` | - | how forecast samples combine: smallest clearance over samples, or their weighted mean |
| ``neighbour_distance`` | float > 0 | 6.0 | m | participants farther away are ignored |
| ``min_speed`` | float | 0.0 | m/s | lowest forward speed sampled (unicycle; negative allows reversing) |

Each cycle:

1. **Dynamic window.** The velocities reachable from the current velocity within one control
   period at ``max_accel``: holonomic, the disc ``|v - v0| <= max_accel dt`` (sampled on a (vx, vy)
   grid anchored at ``v0``, plus the full-acceleration step toward the goal), intersected with
   ``|v| <= max_speed``; unicycle, ``v`` in ``[v0 - a dt, v0 + a dt]`` intersected with
   ``[min_speed, max_speed]`` times every omega of the grid (the actuator has no yaw acceleration
   limit, so the whole yaw-rate range is reachable).
2. **Rollouts.** Each sampled velocity is held over the rollout (straight lines; circular arcs for a
   unicycle), sampled at the control period.
3. **Clearance.** Against participants along their predicted motion: the forecast's positions
   when a forecast is given (any predictor; resampled at the rollout times, the worst sample or the
   weighted mean per ``forecast_risk``), else constant velocity from the tracks; the closest
   approach within every interval is exact for piecewise-linear motion. Against static geometry
   within reach of the rollouts: the swept disc's exact distance to every wall, polygon edge and
   disc prop wherever an interval could come within ``static_margin``, elsewhere the smaller of
   its two end samples' distances (an overestimate by at most half an interval, 5 cm at 1 m/s,
   and only above ``static_margin``, so it changes scores, never admissibility).
4. **Admissibility.** A rollout is inadmissible if it comes within ``margin`` of a participant or
   ``static_margin`` of the static geometry (when the robot is already closer than that, only
   where it gets closer than it is now), or if the robot cannot stop before contact, Fox et al.'s
   condition ``speed <= sqrt(2 dist brake_decel)``, ``dist`` being the path length to the first
   contact, or the rollout's length when it stays clear (what lies beyond it is unknown). With the
   default rollout (1.6 s) the second condition only bites when the rollout is shorter than
   ``speed / (2 brake_decel)``.
5. **Objective** (every term normalised to [0, 1] or [-1, 1]):
   ``w_progress (d0 - min_k d_k) / (max_speed T) + w_heading (1 - |bearing error| / pi)
   + w_clearance min(c, cap) / cap + w_static_clearance min(c_s, cap_s) / cap_s
   + w_velocity speed / max_speed``, with ``d_k`` the distance to the goal along the rollout
   (progress uses the distance, so passing through the goal region counts).
6. **No admissible velocity.** The robot brakes as hard as the window allows (the slowest
   velocities of the window; among them the one whose rollout makes contact latest, ties to the
   best objective), counted in ``diagnostics["fallbacks"]`` (per episode).

Command: holonomic, the chosen (vx, vy) through ``jppd_core.adapters.trajectory_to_command`` (the
first rollout step / dt); unicycle, the chosen (v, omega) itself, since pure pursuit of the arc
would slow down by cos(alpha) and leave the window. The plan is the chosen rollout over
``context.horizon_steps`` steps.

Limitation: goal progress is measured by the straight-line distance, so a local minimum
(a wall or a person squarely between the robot and its goal, e.g. a prop in
``corridor_bottleneck``) can stall the robot; see ``docs/plugins.md`` for what was measured.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from jppd_core.adapters import trajectory_to_command
from jppd_core.errors import NonFiniteOutput
from jppd_core.interfaces import ComponentContext, Planner
from jppd_core.types import Command, Forecast, Observation, Plan, Tracks
from jppd_reactive.futures import participant_futures
from jppd_reactive.geometry import nearby_map, path_static_clearance, point_clearance, segment_closest_approach


class DwaParams(BaseModel):
    """Parameters of ``dwa`` (see the module table)."""

    model_config = ConfigDict(extra="forbid", frozen=True, strict=True)

    velocity_resolution: float = Field(0.03, gt=0, le=1.0, allow_inf_nan=False)  # [m/s]
    yaw_rate_resolution: float = Field(0.1, gt=0, le=2.0, allow_inf_nan=False)  # [rad/s]
    rollout_steps: int | None = Field(None, ge=1, le=100)
    w_progress: float = Field(1.0, ge=0, allow_inf_nan=False)
    w_heading: float = Field(0.1, ge=0, allow_inf_nan=False)
    w_clearance: float = Field(0.4, ge=0, allow_inf_nan=False)
    w_static_clearance: float = Field(0.2, ge=0, allow_inf_nan=False)
    w_velocity: float = Field(0.2, ge=0, allow_inf_nan=False)
    clearance_cap: float = Field(1.0, gt=0, allow_inf_nan=False)  # [m]
    static_clearance_cap: float = Field(0.3, gt=0, allow_inf_nan=False)  # [m]
    margin: float = Field(0.05, ge=0, allow_inf_nan=False)  # [m]
    static_margin: float = Field(0.03, ge=0, allow_inf_nan=False)  # [m]
    brake_decel: float | None = Field(None, gt=0, allow_inf_nan=False)  # [m/s^2]
    forecast_risk: Literal["worst", "expected"] = "worst"
    neighbour_distance: float = Field(6.0, gt=0, allow_inf_nan=False)  # [m]
    min_speed: float = Field(0.0, allow_inf_nan=False)  # [m/s]


def wrap_angle(a: np.ndarray) -> np.ndarray:
    """Angles wrapped to [-pi, pi)."""
    return (a + np.pi) % (2 * np.pi) - np.pi


class DwaPlanner(Planner):
    """Samples the dynamic window, rolls every velocity out, keeps the best admissible one."""

    uses_predictions = True

    def __init__(self, context: ComponentContext, params: DwaParams | Mapping[str, Any] | None = None):
        super().__init__(context)
        self.params = DwaParams.model_validate(params if params is not None else {})
        self._fallbacks = 0

    @classmethod
    def from_params(cls, params: Mapping[str, Any], context: ComponentContext) -> "DwaPlanner":
        return cls(context, params)

    def reset(self, seed: int) -> None:
        self._fallbacks = 0

    # ------------------------------------------------------------------ the window
    def window(self, velocity: np.ndarray, goal: np.ndarray) -> np.ndarray:
        """Sampled velocities (C, 2): (vx, vy) [m/s] holonomic, (v [m/s], omega [rad/s]) unicycle."""
        p, lim, dt = self.params, self.context.robot, self.context.control_period
        reach = lim.max_accel * dt
        n = int(math.floor(reach / p.velocity_resolution + 1e-9))
        steps = p.velocity_resolution * np.arange(-n, n + 1)
        if lim.kinematics == "unicycle":
            v0 = float(velocity[0])
            lo, hi = max(p.min_speed, v0 - reach), min(lim.max_speed, v0 + reach)
            vs = np.unique(np.clip(np.concatenate([v0 + steps, [lo, hi]]), lo, hi)) if hi >= lo else np.array([lo])
            m = int(math.floor(lim.max_yaw_rate / p.yaw_rate_resolution + 1e-9))
            ws = np.unique(np.concatenate([p.yaw_rate_resolution * np.arange(-m, m + 1),
                                           [-lim.max_yaw_rate, lim.max_yaw_rate]]))
            vv, ww = np.meshgrid(vs, ws, indexing="ij")
            return np.stack([vv.ravel(), ww.ravel()], axis=-1)
        v0 = np.asarray(velocity, dtype=np.float64)
        gx, gy = np.meshgrid(steps, steps, indexing="ij")
        offsets = np.stack([gx.ravel(), gy.ravel()], axis=-1)
        offsets = offsets[np.linalg.norm(offsets, axis=1) <= reach + 1e-9]
        extra = [np.zeros(2)]
        d = float(np.linalg.norm(goal))
        if d > 1e-9:  # the full-acceleration step toward the goal at top speed
            delta = goal / d * lim.max_speed - v0
            nd = float(np.linalg.norm(delta))
            extra.append(delta if nd <= reach else delta * (reach / nd))
        speed0 = float(np.linalg.norm(v0))
        if speed0 > 1e-9:  # the hardest brake
            extra.append(-v0 * min(1.0, reach / speed0))
        cand = v0 + np.vstack([offsets, np.array(extra)])
        speed = np.linalg.norm(cand, axis=1)
        over = speed > lim.max_speed
        cand[over] *= (lim.max_speed / speed[over])[:, None]  # keep those on the speed circle
        return np.unique(np.round(cand, 12), axis=0)

    def rollouts(self, cand: np.ndarray, steps: int) -> tuple[np.ndarray, np.ndarray]:
        """Positions (C, steps + 1, 2) [m] from the origin and final headings (C,) [rad]."""
        dt = self.context.control_period
        t = dt * np.arange(steps + 1)  # (T + 1,)
        if self.context.robot.kinematics == "unicycle":
            v, w = cand[:, 0:1], cand[:, 1:2]
            small = np.abs(w) < 1e-6
            w_safe = np.where(small, 1.0, w)
            x = np.where(small, v * t, v / w_safe * np.sin(w_safe * t))
            y = np.where(small, 0.5 * v * w * t**2, v / w_safe * (1.0 - np.cos(w_safe * t)))
            return np.stack([x, y], axis=-1), cand[:, 1] * t[-1]
        pos = cand[:, None, :] * t[None, :, None]
        return pos, np.arctan2(cand[:, 1], cand[:, 0])

    # ------------------------------------------------------------------ one cycle
    def _plan(self, observation: Observation, tracks: Tracks, forecast: Forecast | None) -> Plan:
        p, lim, dt = self.params, self.context.robot, self.context.control_period
        robot, goal = observation.robot, observation.goal.position - observation.robot.position
        steps = p.rollout_steps or self.context.horizon_steps
        horizon = steps * dt
        cand = self.window(robot.velocity, goal)
        if not np.all(np.isfinite(cand)):
            raise NonFiniteOutput("dwa: the dynamic window is not finite (robot velocity?)")
        paths, headings = self.rollouts(cand, steps)  # (C, T + 1, 2)
        speed = np.abs(cand[:, 0]) if lim.kinematics == "unicycle" else np.linalg.norm(cand, axis=1)

        # Clearance to participants along their predicted motion, per rollout interval.
        near = np.linalg.norm(tracks.positions - robot.position, axis=1) <= p.neighbour_distance
        dyn = np.full((len(cand), steps), np.inf)
        dyn_now = np.inf  # clearance to the nearest participant now
        from_forecast = 0
        if np.any(near):
            futures, weights, from_forecast = participant_futures(tracks, forecast, dt * np.arange(steps + 1), observation.stamp)
            futures = futures[:, near]  # (M, N', T + 1, 2)
            radii = tracks.radii[near] + lim.radius
            rel = futures[None] - paths[:, None, None]  # (C, M, N', T + 1, 2)
            gap = segment_closest_approach(rel) - radii[None, None, :, None]  # (C, M, N', T)
            gap = gap.min(axis=2)  # (C, M, T) nearest participant
            dyn_now = float((np.linalg.norm(futures[:, :, 0], axis=-1) - radii[None]).min())
            dyn = gap.min(axis=1) if p.forecast_risk == "worst" else np.tensordot(gap, weights, axes=([1], [0]))
        # Shapes farther than the longest rollout plus the clearance cap cannot change any score.
        reach = float(np.max(np.linalg.norm(paths, axis=2))) + lim.radius + max(p.static_clearance_cap, p.static_margin)
        static_near = nearby_map(observation.static_map, reach)
        sta = path_static_clearance(paths, static_near, lim.radius, exact_below=p.static_margin)  # (C, T)

        # Already closer than a margin (pushed there by someone, or by noise), a rollout only counts
        # as contact where it gets closer still: otherwise every velocity, braking included, would be
        # inadmissible and the robot would stay pinned.
        dyn_limit = min(p.margin, dyn_now - 1e-9)
        sta_limit = min(p.static_margin, float(point_clearance(np.zeros(2), static_near)) - lim.radius - 1e-9)
        contact = (dyn < dyn_limit) | (sta < sta_limit)  # (C, T)
        hit = contact.any(axis=1)
        first = np.where(hit, contact.argmax(axis=1), steps)  # first interval in contact
        seg = np.linalg.norm(np.diff(paths, axis=1), axis=2)  # (C, T)
        travelled = np.concatenate([np.zeros((len(cand), 1)), np.cumsum(seg, axis=1)], axis=1)
        dist = travelled[np.arange(len(cand)), first]  # path length before the first contact
        brake = p.brake_decel or lim.max_accel
        stoppable = speed <= np.sqrt(2.0 * dist * brake) + 1e-9
        admissible = ~hit & stoppable

        # Objective.
        d0 = float(np.linalg.norm(goal))
        dk = np.linalg.norm(paths - goal, axis=2).min(axis=1)
        progress = (d0 - dk) / max(lim.max_speed * horizon, 1e-9)
        bearing = np.arctan2(goal[1] - paths[:, -1, 1], goal[0] - paths[:, -1, 0])
        heading = 1.0 - np.abs(wrap_angle(bearing - headings)) / np.pi
        if lim.kinematics == "holonomic":
            heading = np.where(speed > 1e-6, heading, 0.0)  # no direction of motion when standing
        clear = np.minimum(dyn.min(axis=1), p.clearance_cap) / p.clearance_cap
        sclear = np.minimum(sta.min(axis=1), p.static_clearance_cap) / p.static_clearance_cap
        score = (p.w_progress * progress + p.w_heading * heading + p.w_clearance * np.maximum(clear, 0.0)
                 + p.w_static_clearance * np.maximum(sclear, 0.0) + p.w_velocity * speed / lim.max_speed)

        fallback = not bool(admissible.any())
        if fallback:
            # Brake as hard as the window allows, steering toward the latest contact (ties: best
            # objective): a constant-velocity rollout at speed is no escape in a corridor.
            self._fallbacks += 1
            slowest = speed <= speed.min() + 1e-9
            order = np.lexsort((-score, -first, ~slowest))
            best = int(order[0])
        else:
            best = int(np.argmax(np.where(admissible, score, -np.inf)))

        out_paths, _ = self.rollouts(cand[best:best + 1], self.context.horizon_steps)
        trajectory = robot.position + out_paths[0, 1:]  # (K, 2) [m]
        if lim.kinematics == "unicycle":
            command = Command(float(cand[best, 0]), 0.0, float(cand[best, 1]))
            if not command.is_finite():
                raise NonFiniteOutput("dwa: non-finite command")
        else:
            command = trajectory_to_command(out_paths[0, 1:], dt, lim)
        return Plan(
            stamp=observation.stamp, trajectory=trajectory, dt=dt, command=command,
            diagnostics={
                "candidates": int(len(cand)), "admissible": int(admissible.sum()),
                "fallback": fallback, "fallbacks": self._fallbacks,
                "score": float(score[best]), "participants": int(near.sum()),
                "forecast_participants": int(from_forecast),
                "min_clearance": float(dyn[best].min()), "min_static_clearance": float(sta[best].min()),
            },
        )
