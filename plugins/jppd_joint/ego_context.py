"""What the robot's own recent past and the static route add to the condition (``ego_extras``).

The flow model copied the robot's current velocity: at rest near people it stayed at rest, and it
had no way to know it had been stuck, nor which way the walls let it go. These optional ego
features remove that shortcut's excuse (issue 19 item 4); each is named in ``ModelConfig.ego_extras``:

* ``route`` (2): unit vector toward the point ``ROUTE_LOOKAHEAD`` metres ahead along the static
  shortest path to the goal (through the walls' openings, not straight at the goal);
* ``rest`` (1): how long the robot has been at rest (speed < ``REST_SPEED``), clipped at
  ``CLOCK_CLIP`` seconds, over ``CLOCK_CLIP``;
* ``progress`` (1): how long since the robot last got ``PROGRESS_STEP`` closer to the goal
  (straight-line distance), clipped and scaled the same way (a robot jiggling in a gap is not at
  rest but makes no progress).

``EgoContext`` is stateful over one episode and is fed the same world-frame quantities, cycle by
cycle, at run time (the planner) and in training (the recorded episode), so the features never
differ between the two. Its route is the static shortest path from where the robot was at the
first cycle, recomputed when the robot strays ``REROUTE_M`` from it.
"""

from __future__ import annotations

import math
from typing import Callable

import numpy as np

from jppd_core.shortest_path import closest_on_polyline, points_along, shortest_path
from jppd_core.types import StaticMap

EGO_EXTRAS = {"route": 2, "rest": 1, "progress": 1}  # name -> number of features
ROUTE_LOOKAHEAD = 2.0  # [m] along the route
REROUTE_M = 1.5  # [m] the route is recomputed when the robot is this far from it
REST_SPEED = 0.05  # [m/s] the same threshold as the training data's rest clock (dataset.py)
PROGRESS_STEP = 0.5  # [m]
CLOCK_CLIP = 10.0  # [s]
ROUTE_MARGIN = 0.05  # [m] added to the robot radius for the route's clearance


def extras_size(extras: tuple[str, ...]) -> int:
    """Number of ego features the named extras add."""
    return sum(EGO_EXTRAS[e] for e in extras)


def static_route(segments: np.ndarray, discs: np.ndarray, start: np.ndarray, goal: np.ndarray,
                 robot_radius: float) -> np.ndarray | None:
    """(P, 2) [m] static shortest path from ``start`` to ``goal`` (all in one frame), or None.

    ``segments`` (S, 2, 2) are every wall and polygon edge (the training data keeps only edges,
    so run time uses edges too); the search box reaches 10 m beyond the start-goal distance.
    """
    reach = float(np.linalg.norm(goal - start)) + 10.0
    bounds = (float(start[0] - reach), float(start[1] - reach), float(start[0] + reach), float(start[1] + reach))
    smap = StaticMap(np.asarray(segments, float).reshape(-1, 2, 2), np.asarray(discs, float).reshape(-1, 3), ())
    path = shortest_path(smap, start, goal, robot_radius + ROUTE_MARGIN, bounds)
    return None if path is None or len(path) < 2 else np.asarray(path, float)


def point_ahead(route: np.ndarray, position: np.ndarray, distance: float) -> np.ndarray:
    """(2,) [m] the route point ``distance`` along ``route`` (P, 2) beyond ``position``'s closest
    point on it (the route's end once reached)."""
    return points_along(route, position, distance, 1)[0]


class EgoContext:
    """The per-episode state behind the ``ego_extras`` (world frame, metres, seconds)."""

    def __init__(self, extras: tuple[str, ...], robot_radius: float, dt: float):
        unknown = [e for e in extras if e not in EGO_EXTRAS]
        if unknown:
            raise ValueError(f"ego_extras: unknown {unknown}; known: {sorted(EGO_EXTRAS)}")
        self.extras, self.robot_radius, self.dt = tuple(extras), float(robot_radius), float(dt)
        self.reset()

    def reset(self) -> None:
        self.route: np.ndarray | None = None
        self.rest_s = 0.0
        self.mark = math.inf  # goal distance [m] when the progress clock last restarted
        self.no_progress_s = 0.0

    def update(self, position: np.ndarray, velocity: np.ndarray, goal: np.ndarray,
               geometry: Callable[[], tuple[np.ndarray, np.ndarray]]) -> tuple[np.ndarray | None, tuple[float, ...]]:
        """Advance one cycle; returns (route point (2,) [m, world] or None, clock features).

        ``geometry`` gives (segments (S, 2, 2), discs (D, 3)) in the world frame; it is called only
        when the route must be (re)computed. The clocks are read after this cycle's update, in
        the order of ``extras`` (``rest`` then ``progress`` if both are named).
        """
        position, goal = np.asarray(position, float), np.asarray(goal, float)
        self.rest_s = self.rest_s + self.dt if float(np.linalg.norm(velocity)) < REST_SPEED else 0.0
        d = float(np.linalg.norm(goal - position))
        if d <= self.mark - PROGRESS_STEP:
            self.mark, self.no_progress_s = d, 0.0
        else:
            self.no_progress_s += self.dt
        point = None
        if "route" in self.extras:
            if self.route is None or closest_on_polyline(self.route, position)[2] > REROUTE_M:
                segments, discs = geometry()
                self.route = static_route(segments, discs, position, goal, self.robot_radius)
            point = goal if self.route is None else point_ahead(self.route, position, ROUTE_LOOKAHEAD)
        clocks = tuple(min(c, CLOCK_CLIP) / CLOCK_CLIP for e, c in
                       (("rest", self.rest_s), ("progress", self.no_progress_s)) if e in self.extras)
        return point, clocks


def extra_features(extras: tuple[str, ...], route_point: np.ndarray | None, clocks: tuple[float, ...],
                   rot: np.ndarray) -> np.ndarray:
    """The extras' feature vector: the route direction rotated into the canonical frame by ``rot``
    (2, 2) (``route_point`` relative to the robot), then the clocks; in ``EGO_EXTRAS`` order."""
    out: list[float] = []
    for e in extras:
        if e == "route":
            v = rot @ np.asarray(route_point, float)
            n = float(np.hypot(v[0], v[1]))
            out.extend((v / n).tolist() if n > 1e-9 else [0.0, 0.0])
    out.extend(clocks)
    return np.asarray(out, np.float32)


__all__ = ["EGO_EXTRAS", "EgoContext", "extra_features", "extras_size", "point_ahead", "static_route"]
