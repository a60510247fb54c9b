"""Geometry a schema accepts but no episode can use (issue 20 items 8 and 12).

``load_scenario`` (so ``jppd validate``, ``jppd run`` and ``jppd bench``) refuses:

* props, walls and rectangles (robot start/goal, population spawn and goal rectangles, the
  scripted obstacles' region) and fixed points outside the world ``[0, W] x [0, H]``: a prop at
  ``min.x = -1`` or a spawn rectangle at ``y = -1e9`` played without a word before;
* a robot start or goal where the robot's disc fits nowhere (a fixed point inside a prop or on a
  wall, a rectangle that props cover);
* a start and goal that no path joins, or a start or goal rectangle part of which cannot be
  reached (one straddling a wall): each such episode costs a full time limit.

Regions are checked at a grid of points (``GRID`` x ``GRID`` cell centres); points of one region
joined by a free straight segment to a grid neighbour form one part, and parts are joined with
``shortest_path`` (the robot's disc, the world's bounds).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from jppd_core import config
from jppd_core.shortest_path import _Obstacles, shortest_path
from jppd_core.types import StaticMap

GRID = 9
_TOL = 1e-9

Problem = tuple[tuple[Any, ...], str, str]  # (key path, found, expected)


def static_map_of(world: config.World) -> StaticMap:
    """The world's walls (boundary included), disc props and polygon props (as ``sim.layout``)."""
    w, h = world.size
    segments = [[list(a), list(b)] for a, b in world.walls]
    if world.boundary_walls:
        c = [[0.0, 0.0], [w, 0.0], [w, h], [0.0, h]]
        segments += [[c[i], c[(i + 1) % 4]] for i in range(4)]
    discs, polygons = [], []
    for prop in world.props:
        if isinstance(prop, config.DiscProp):
            discs.append([prop.center[0], prop.center[1], prop.radius])
        elif isinstance(prop, config.BoxProp):
            (x0, y0), (x1, y1) = prop.min, prop.max
            polygons.append(np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]], dtype=float))
        else:
            polygons.append(np.array(prop.vertices, dtype=float))
    return StaticMap(segments=np.array(segments, dtype=float).reshape(-1, 2, 2),
                     discs=np.array(discs, dtype=float).reshape(-1, 3), polygons=tuple(polygons))


def geometry_problems(sc: config.Scenario) -> list[Problem]:
    """Every problem of ``sc``'s geometry, as (key path, found, expected); empty when it is usable."""
    problems = _outside_world(sc)
    if not any(p[0][:1] == ("robot",) or p[0][:2] == ("world", "walls") or p[0][:2] == ("world", "props")
               for p in problems):
        problems += _robot_route(sc)
    if sc.world.layout is not None and not problems:  # a template: what its generator needs, a probe draw
        from jppd_core.layouts import layout_problems

        problems += layout_problems(sc)
    return problems


# ---------------------------------------------------------------------------- outside the world
def _fmt(x: float) -> str:
    return f"{x:.6g}"


def _world_text(sc: config.Scenario) -> str:
    w, h = sc.world.size
    return f"the world [0, {_fmt(w)}] x [0, {_fmt(h)}] m"


def _outside(points: np.ndarray, sc: config.Scenario) -> tuple[float, float] | None:
    """The first of ``points`` (P, 2) outside the world, or None."""
    w, h = sc.world.size
    p = np.asarray(points, dtype=float).reshape(-1, 2)
    bad = (p[:, 0] < -_TOL) | (p[:, 0] > w + _TOL) | (p[:, 1] < -_TOL) | (p[:, 1] > h + _TOL)
    if not bad.any():
        return None
    x, y = p[int(np.argmax(bad))]
    return float(x), float(y)


def _outside_world(sc: config.Scenario) -> list[Problem]:
    out: list[Problem] = []
    inside = f"inside {_world_text(sc)}"

    def check(path: tuple[Any, ...], points: Any, what: str) -> None:
        hit = _outside(np.asarray(points, dtype=float), sc)
        if hit is not None:
            out.append((path, f"{what} reaching ({_fmt(hit[0])}, {_fmt(hit[1])}), outside {_world_text(sc)}",
                        f"{what} {'' if what == 'a point' else 'wholly '}{inside}"))

    for i, prop in enumerate(sc.world.props):
        if isinstance(prop, config.DiscProp):
            (cx, cy), r = prop.center, prop.radius
            pts = [[cx - r, cy - r], [cx + r, cy + r]]
        elif isinstance(prop, config.BoxProp):
            pts = [prop.min, prop.max]
        else:
            pts = prop.vertices
        check(("world", "props", i), pts, "a prop")
    for j, wall in enumerate(sc.world.walls):
        check(("world", "walls", j), wall, "a wall")

    def region(path: tuple[Any, ...], r: config.Region) -> None:
        if r.fixed is not None:
            check((*path, "fixed"), [r.fixed], "a point")
        else:
            check((*path, "rect"), [r.rect.min, r.rect.max], "a rectangle")

    region(("robot", "start"), sc.robot.start)
    region(("robot", "goal"), sc.robot.goal)
    for i, pop in enumerate(sc.participants.populations):
        check(("participants", "populations", i, "start"), [pop.start.min, pop.start.max], "a rectangle")
        check(("participants", "populations", i, "goal"), [pop.goal.min, pop.goal.max], "a rectangle")
    if sc.participants.scripted.region is not None:
        reg = sc.participants.scripted.region
        check(("participants", "scripted", "region"), [reg.min, reg.max], "a rectangle")
    return out


# ------------------------------------------------------------------------- start and goal route
def _samples(r: config.Region) -> tuple[np.ndarray, int]:
    """(P, 2) points of a region and the grid side (1 for a fixed point)."""
    if r.fixed is not None:
        return np.array([r.fixed], dtype=float), 1
    lo, hi = np.array(r.rect.min, dtype=float), np.array(r.rect.max, dtype=float)
    t = (np.arange(GRID) + 0.5) / GRID
    xs, ys = lo[0] + t * (hi[0] - lo[0]), lo[1] + t * (hi[1] - lo[1])
    gx, gy = np.meshgrid(xs, ys, indexing="ij")
    return np.stack([gx.ravel(), gy.ravel()], axis=1), GRID


def _parts(points: np.ndarray, side: int, free: np.ndarray, obstacles: _Obstacles) -> list[np.ndarray]:
    """Indices of the free grid points, grouped by straight free joins to grid neighbours."""
    parent = list(range(len(points)))

    def find(i: int) -> int:
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    pairs = []
    for i in range(side):
        for j in range(side):
            k = i * side + j
            if i + 1 < side:
                pairs.append((k, k + side))
            if j + 1 < side:
                pairs.append((k, k + 1))
    pairs = [(a, b) for a, b in pairs if free[a] and free[b]]
    if pairs:
        a = np.array([p[0] for p in pairs])
        b = np.array([p[1] for p in pairs])
        joined = obstacles.segments_free(points[a], points[b])
        for x, y, ok in zip(a, b, joined):
            if ok:
                parent[find(int(x))] = find(int(y))
    groups: dict[int, list[int]] = {}
    for k in np.nonzero(free)[0]:
        groups.setdefault(find(int(k)), []).append(int(k))
    return [np.array(g) for g in groups.values()]


def _blocker(sc: config.Scenario, p: np.ndarray, r: float) -> str:
    """What a robot disc at ``p`` touches, in words naming the key."""
    w, h = sc.world.size
    if not (r - _TOL <= p[0] <= w - r + _TOL and r - _TOL <= p[1] <= h - r + _TOL):
        return f"closer than the robot's radius ({_fmt(r)} m) to the world's edge"
    bounds = (-1e9, -1e9, 1e9, 1e9)
    for i, _ in enumerate(sc.world.props):
        one = sc.world.model_copy(update={"props": [sc.world.props[i]], "walls": [], "boundary_walls": False})
        if not _Obstacles(static_map_of(one), r, bounds).points_free(p[None])[0]:
            return f"inside or against world.props.{i}"
    for j, _ in enumerate(sc.world.walls):
        one = sc.world.model_copy(update={"props": [], "walls": [sc.world.walls[j]], "boundary_walls": False})
        if not _Obstacles(static_map_of(one), r, bounds).points_free(p[None])[0]:
            return f"on world.walls.{j}"
    return "against the static geometry"


def _robot_route(sc: config.Scenario) -> list[Problem]:
    r = float(sc.robot.radius)
    w, h = sc.world.size
    bounds = (0.0, 0.0, float(w), float(h))
    smap = static_map_of(sc.world)
    obstacles = _Obstacles(smap, r, bounds)
    fits = f"a place where the robot's disc (radius {_fmt(r)} m) fits, clear of props and walls"
    out: list[Problem] = []
    regions: dict[str, tuple[np.ndarray, list[np.ndarray]]] = {}
    for end in ("start", "goal"):
        region = getattr(sc.robot, end)
        pts, side = _samples(region)
        free = obstacles.points_free(pts)
        if not free.any():
            if region.fixed is not None:
                out.append((("robot", end, "fixed"), f"({_fmt(pts[0, 0])}, {_fmt(pts[0, 1])}) "
                            f"{_blocker(sc, pts[0], r)}", fits))
            else:
                out.append((("robot", end, "rect"), "a rectangle where the robot fits nowhere (props and walls "
                            "cover it)", f"a rectangle with {fits}"))
            continue
        regions[end] = (pts, _parts(pts, side, free, obstacles))
    if len(regions) < 2:
        return out
    (s_pts, s_parts), (g_pts, g_parts) = regions["start"], regions["goal"]
    reach = np.zeros((len(s_parts), len(g_parts)), bool)
    for a, sp in enumerate(s_parts):
        for b, gp in enumerate(g_parts):
            reach[a, b] = shortest_path(smap, s_pts[sp[0]], g_pts[gp[0]], r, bounds) is not None
    if not reach.any():
        return [(("robot", "goal"), f"no path from robot.start for the robot's disc (radius {_fmt(r)} m): "
                 f"walls or props close it off", "a goal the robot can reach from its start")]
    for end, pts, parts, ok in (("start", s_pts, s_parts, reach.any(axis=1)), ("goal", g_pts, g_parts, reach.any(axis=0))):
        if not ok.all():
            lost = parts[int(np.argmin(ok))]
            x, y = pts[lost[0]]
            other = "goal" if end == "start" else "start"
            out.append((("robot", end, "rect"), f"a rectangle split by a wall or prop: the part around "
                        f"({_fmt(x)}, {_fmt(y)}) cannot reach robot.{other}",
                        f"a rectangle every free point of which joins robot.{other} (keep it to one side)"))
    return out
