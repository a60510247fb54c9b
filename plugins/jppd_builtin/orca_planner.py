"""Planner ``orca``: the robot steered by ORCA toward its goal.

Parameters (``stack.planner.params``):

| name | type | default | unit | meaning |
|---|---|---|---|---|
| ``time_horizon`` | float > 0 | 2.0 | s | horizon of the velocity obstacles of tracked participants |
| ``static_time_horizon`` | float > 0 | 1.0 | s | the robot may not reach a wall or prop sooner than this |
| ``responsibility`` | float in [0, 1] | 0.5 | - | robot's share of each avoidance (1.0: nobody else yields) |
| ``neighbour_distance`` | float > 0 | 5.0 | m | participants and static edges farther than this are ignored |
| ``max_neighbours`` | int >= 1 | 10 | - | nearest participants taken into account |
| ``radius_margin`` | float >= 0 | 0.05 | m | added to the robot radius |
| ``disc_sides`` | int >= 3 | 12 | - | sides of the polygon that circumscribes each disc prop |

The robot is agent 0 of ``jppd_core.sim.orca.orca_velocities``, the tracked participants the
others (they are assumed to keep their velocities; only the robot's new velocity is used). Static
geometry is ``observation.static_map.all_segments()`` plus each disc prop as the edges of a
circumscribed polygon. The preferred velocity points at the goal with speed
``min(max_speed, sqrt(2 max_accel d), d / dt)`` (slowing down to stop on it). The plan is that
velocity held for K = ``context.horizon_steps`` steps; the command comes from
``jppd_core.adapters.velocity_to_command`` (turn toward it for a unicycle base). Predictions are
not used.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from jppd_core.adapters import velocity_to_command
from jppd_core.errors import PlannerFailure
from jppd_core.interfaces import ComponentContext, Planner
from jppd_core.types import Forecast, Observation, Plan, StaticMap, Tracks


class OrcaParams(BaseModel):
    """Parameters of ``orca`` (see the module table)."""

    model_config = ConfigDict(extra="forbid", frozen=True, strict=True)

    time_horizon: float = Field(2.0, gt=0, allow_inf_nan=False)  # [s]
    static_time_horizon: float = Field(1.0, gt=0, allow_inf_nan=False)  # [s]
    responsibility: float = Field(0.5, ge=0, le=1, allow_inf_nan=False)
    neighbour_distance: float = Field(5.0, gt=0, allow_inf_nan=False)  # [m]
    max_neighbours: int = Field(10, ge=1, le=64)
    radius_margin: float = Field(0.05, ge=0, allow_inf_nan=False)  # [m]
    disc_sides: int = Field(12, ge=3, le=64)


_RINGS: dict[int, tuple[np.ndarray, float]] = {}  # sides -> (unit ring (sides, 2), cos(pi / sides))


def _ring(sides: int) -> tuple[np.ndarray, float]:
    """The polygon's unit vertex directions and ``cos(pi / sides)``, computed once per ``sides``."""
    got = _RINGS.get(sides)
    if got is None:
        angles = 2 * np.pi * np.arange(sides) / sides
        ring = np.stack([np.cos(angles), np.sin(angles)], axis=-1)  # (sides, 2)
        got = _RINGS.setdefault(sides, (ring, np.cos(np.pi / sides)))
    return got


def disc_segments(discs: np.ndarray, sides: int) -> np.ndarray:
    """(D * sides, 2, 2) [m] edges of polygons circumscribing discs (D, 3) = (x, y, r)."""
    discs = np.asarray(discs, dtype=np.float64).reshape(-1, 3)
    if len(discs) == 0:
        return np.zeros((0, 2, 2))
    ring, cos_half = _ring(sides)
    reach = discs[:, 2] / cos_half  # vertex radius so every edge stays outside the disc
    vertices = discs[:, None, :2] + reach[:, None, None] * ring[None]  # (D, sides, 2)
    out = np.empty((len(discs), sides, 2, 2))
    out[:, :, 0] = vertices
    out[:, :-1, 1] = vertices[:, 1:]  # each edge ends where the next begins (np.roll by -1)
    out[:, -1, 1] = vertices[:, 0]
    return out.reshape(-1, 2, 2)


def segment_distances(point: np.ndarray, segments: np.ndarray) -> np.ndarray:
    """(S,) [m] distance from ``point`` (2,) to each segment (S, 2, 2).

    On x / y arrays: the sums and the norm over the last axis of two are written out (the same
    operations in the same order as ``np.sum(..., axis=1)`` and ``np.linalg.norm(..., axis=1)``).
    """
    ax, ay, bx, by = segments[:, 0, 0], segments[:, 0, 1], segments[:, 1, 0], segments[:, 1, 1]
    px, py = point[0], point[1]
    abx, aby = bx - ax, by - ay
    denom = np.maximum(abx * abx + aby * aby, 1e-12)
    t = np.clip(((px - ax) * abx + (py - ay) * aby) / denom, 0.0, 1.0)
    dx = (ax + t * abx) - px
    dy = (ay + t * aby) - py
    return np.sqrt(dx * dx + dy * dy)


def static_segments(static_map: StaticMap, sides: int) -> np.ndarray:
    """(S, 2, 2) [m] every wall, polygon edge and disc-polygon edge of a map."""
    return np.concatenate([static_map.all_segments().reshape(-1, 2, 2), disc_segments(static_map.discs, sides)])


class OrcaPlanner(Planner):
    """ORCA for the robot alone; participants are assumed to hold their velocities."""

    uses_predictions = False

    def __init__(self, context: ComponentContext, params: OrcaParams | Mapping[str, Any] | None = None):
        super().__init__(context)
        self.params = OrcaParams.model_validate(params if params is not None else {})
        from jppd_core.sim.orca import orca_velocities  # the simulator's ORCA, shared on purpose

        self._orca = orca_velocities

    @classmethod
    def from_params(cls, params: Mapping[str, Any], context: ComponentContext) -> "OrcaPlanner":
        return cls(context, params)

    def preferred_velocity(self, observation: Observation) -> np.ndarray:
        """(2,) [m/s] toward the goal, slowing down to stop on it."""
        limits, dt = self.context.robot, self.context.control_period
        to_goal = observation.goal.position - observation.robot.position
        d = float(np.hypot(to_goal[0], to_goal[1]))
        if d < 1e-9:
            return np.zeros(2)
        speed = min(limits.max_speed, float(np.sqrt(2.0 * limits.max_accel * d)), d / dt)
        return to_goal / d * speed

    def _plan(self, observation: Observation, tracks: Tracks, forecast: Forecast | None) -> Plan:
        p, limits, dt = self.params, self.context.robot, self.context.control_period
        robot = observation.robot
        n = tracks.count + 1
        tv = tracks.velocities
        positions = np.concatenate([robot.position[None], tracks.positions])
        velocities = np.concatenate([robot.velocity[None], tv])
        radii = np.concatenate([[limits.radius + p.radius_margin], tracks.radii])
        pref = np.concatenate([self.preferred_velocity(observation)[None], tv])
        # (np.linalg.norm(., axis=1) of 2-vectors, written out: the same operations)
        max_speeds = np.concatenate([[limits.max_speed], np.sqrt(tv[:, 0] * tv[:, 0] + tv[:, 1] * tv[:, 1]) + 0.5])
        off = tracks.positions - robot.position
        near = np.sqrt(off[:, 0] * off[:, 0] + off[:, 1] * off[:, 1]) <= p.neighbour_distance
        perceives = ~np.eye(n, dtype=bool)
        perceives[0, 1:] = near
        responsibility = np.full((n, n), 0.5)
        responsibility[0, 1:] = p.responsibility
        responsibility[1:, 0] = 1.0 - p.responsibility
        segments = static_segments(observation.static_map, p.disc_sides)
        segments = segments[segment_distances(robot.position, segments) <= p.neighbour_distance]
        visible = np.zeros((n, len(segments)), bool)
        visible[0] = True  # only the robot's row is used
        robot_row = np.zeros(n, bool)
        robot_row[0] = True  # ... and only it is solved (each row's result is the same either way)
        try:
            new = self._orca(
                positions, velocities, radii, pref, max_speeds, perceives, responsibility,
                time_horizon=p.time_horizon, dt=dt, segments=segments, segment_visible=visible,
                static_time_horizon=p.static_time_horizon, max_neighbours=p.max_neighbours,
                rows=robot_row,
            )
        except (ValueError, FloatingPointError, np.linalg.LinAlgError) as e:
            raise PlannerFailure(f"orca: {type(e).__name__}: {e}") from e
        v = np.asarray(new[0], dtype=np.float64)
        k = np.arange(1, self.context.horizon_steps + 1)[:, None]
        trajectory = robot.position + v[None] * k * dt  # (K, 2) [m]
        return Plan(
            stamp=observation.stamp,
            trajectory=trajectory,
            dt=dt,
            command=velocity_to_command(v, limits),  # NonFiniteOutput when v is not finite
            diagnostics={"preferred_velocity": pref[0].copy(), "neighbours": int(near.sum()),
                         "static_segments": int(len(segments))},
        )
