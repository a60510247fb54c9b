"""Shortest collision-free path of the robot's disc on the static map (world frame).

Used for ``path_efficiency`` and the default time limit (EVALUATION.md): the straight line is not
enough, it crosses walls at a blind corner.

Method: a tangent visibility graph over circumscribed polygons.

* The configuration-space obstacles are the walls (segments), the polygon props' edges and the
  disc props, each grown by the robot radius ``r``. Their boundaries are straight runs and arcs of
  circles: one circle of radius ``R + r`` per disc prop and one of radius ``r`` per wall end and
  polygon corner.
* Each circle is replaced by the regular ``N``-gon circumscribed about it (``N = 32``, vertices at
  ``(R + r + 1e-6 m) / cos(pi / N)`` from the centre, an edge facing each axis direction so paths
  along axis-aligned walls keep exactly ``r``). The approximated obstacles contain the exact ones,
  so every path found is collision-free and the length is never shorter than the exact one.
* Nodes: start, goal and every polygon vertex that is collision-free and inside ``bounds`` shrunk
  by ``r``. Edges: pairs whose segment keeps clearance ``>= r`` to every wall, edge and disc, and
  that is a supporting line of the polygon at each obstacle endpoint (a shortest path only leaves
  an obstacle vertex along a supporting line, so no other edge can lie on it). Dijkstra.

Accuracy: only the arcs are approximated; a path that wraps a circle is longer by at most
``tan(pi/N) / (pi/N) - 1 = 0.32 %`` of the wrapped part, hence ``< 0.4 %`` of the total (the tests
check a disc detour, a wall gap and a blind corner against closed forms). A passage is reported
closed only if it is narrower than about ``2 r + 2 r (1 / cos(pi / N) - 1)`` (2 mm wider than the
robot at ``r = 0.2 m``) where it runs diagonally between two corners. Deterministic; a 20 m x 15 m
map with 20 props and boundary walls takes a few tens of milliseconds.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra

from jppd_core.types import StaticMap

POLYGON_SIDES = 32  # N: sides of the polygon circumscribed about every obstacle circle
_MARGIN = 1e-6  # [m] extra radius of the circumscribed polygons, so tangent runs pass the check
_TOL = 1e-9  # [m] clearance tolerance of the collision check
_CHUNK = 256  # rows per block in the pairwise computations (bounds memory)


def path_length(points: np.ndarray) -> float:
    """Length [m] of a polyline.

    Args:
        points: (T, 2) [m] vertices in order; fewer than two points give 0.
    Returns:
        The sum of the segment lengths, a python float.
    """
    p = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    if p.shape[0] < 2:
        return 0.0
    return float(np.sum(np.linalg.norm(np.diff(p, axis=0), axis=1)))


def shortest_path_length(
    static_map: StaticMap,
    start: np.ndarray,
    goal: np.ndarray,
    robot_radius: float,
    bounds: tuple[float, float, float, float],
) -> float:
    """Length [m] of the shortest path of a disc of ``robot_radius`` from ``start`` to ``goal``.

    Args:
        static_map: walls, disc props and polygon props, in the world frame.
        start: (2,) [m] start of the robot's centre.
        goal: (2,) [m] goal of the robot's centre.
        robot_radius: [m] radius of the robot's disc (>= 0).
        bounds: (x_min, y_min, x_max, y_max) [m] of the arena; the whole disc stays inside.
    Returns:
        The length (see the module docstring for the accuracy), ``0.0`` when start equals goal,
        ``math.inf`` when the goal cannot be reached or start or goal is itself in collision.
    """
    path = shortest_path(static_map, start, goal, robot_radius, bounds)
    return math.inf if path is None else path_length(path)


def shortest_path(
    static_map: StaticMap,
    start: np.ndarray,
    goal: np.ndarray,
    robot_radius: float,
    bounds: tuple[float, float, float, float],
) -> np.ndarray | None:
    """The shortest path's waypoints (P, 2) [m], start first and goal last; None when unreachable.

    Same arguments and accuracy as ``shortest_path_length``; a start equal to the goal gives (1, 2).
    """
    r = float(robot_radius)
    s = np.asarray(start, dtype=np.float64).reshape(2)
    g = np.asarray(goal, dtype=np.float64).reshape(2)
    if r < 0 or not (np.all(np.isfinite(s)) and np.all(np.isfinite(g)) and math.isfinite(r)):
        raise ValueError(f"shortest_path: finite start, goal and radius >= 0, got {s}, {g}, {r}")
    obstacles = _Obstacles(static_map, r, bounds)
    ends = np.stack([s, g])
    if not np.all(obstacles.points_free(ends)):
        return None
    if np.array_equal(s, g):
        return s[None]
    if obstacles.segments_free(s[None], g[None])[0]:
        return ends

    verts, prev, nxt = obstacles.polygon_vertices()
    nodes = np.concatenate([ends, verts])  # 0 = start, 1 = goal
    n_ends = 2
    # (V, 2) polygon neighbours of each node; start and goal have none (no tangency condition)
    prev_all = np.concatenate([np.full((n_ends, 2), np.nan), prev])
    next_all = np.concatenate([np.full((n_ends, 2), np.nan), nxt])

    rows, cols = _tangent_pairs(nodes, prev_all, next_all)
    if rows.size == 0:
        return None
    free = np.zeros(rows.size, bool)
    for lo in range(0, rows.size, 4096):
        sl = slice(lo, lo + 4096)
        free[sl] = obstacles.segments_free(nodes[rows[sl]], nodes[cols[sl]])
    rows, cols = rows[free], cols[free]
    if rows.size == 0:
        return None
    w = np.linalg.norm(nodes[rows] - nodes[cols], axis=1)
    n = nodes.shape[0]
    graph = coo_matrix((w, (rows, cols)), shape=(n, n)).tocsr()
    dist, pred = dijkstra(graph, directed=False, indices=0, return_predecessors=True)
    if not math.isfinite(float(dist[1])):
        return None
    order = [1]
    while order[-1] != 0:
        order.append(int(pred[order[-1]]))
    return nodes[order[::-1]]


# ------------------------------------------------------------------------------------ internals
class _Obstacles:
    """The static map grown by the robot radius: primitives for exact collision checks."""

    def __init__(self, static_map: StaticMap, r: float, bounds: tuple[float, float, float, float]):
        self.r = r
        x0, y0, x1, y1 = (float(b) for b in bounds)
        self.box = (x0 + r, y0 + r, x1 - r, y1 - r)  # where the centre may be
        segs = [np.asarray(static_map.segments, dtype=np.float64).reshape(-1, 2, 2)]
        self.polygons = [np.asarray(p, dtype=np.float64).reshape(-1, 2) for p in static_map.polygons]
        for p in self.polygons:
            if len(p) >= 2:
                segs.append(np.stack([p, np.roll(p, -1, axis=0)], axis=1))
        self.segments = np.concatenate(segs, axis=0)  # (S, 2, 2) [m]
        self.discs = np.asarray(static_map.discs, dtype=np.float64).reshape(-1, 3)  # (D, 3)

    # circles of the grown obstacles' boundary: (C, 3) centre and radius, duplicates removed
    def circles(self) -> np.ndarray:
        ends = self.segments.reshape(-1, 2)
        parts = [np.column_stack([ends, np.full(len(ends), self.r)])]
        if len(self.discs):
            parts.append(np.column_stack([self.discs[:, :2], self.discs[:, 2] + self.r]))
        c = np.concatenate(parts, axis=0)
        return np.unique(c, axis=0) if len(c) else c.reshape(0, 3)

    def polygon_vertices(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Free vertices of the circumscribed polygons and their two polygon neighbours, (V, 2) each."""
        c = self.circles()
        n = POLYGON_SIDES
        if len(c) == 0:
            empty = np.zeros((0, 2))
            return empty, empty, empty
        ang = (2 * np.arange(n) + 1) * math.pi / n  # edges face 0, 90, 180, 270 deg
        unit = np.stack([np.cos(ang), np.sin(ang)], axis=1)  # (n, 2)
        rho = (c[:, 2] + _MARGIN) / math.cos(math.pi / n)  # (C,)
        pts = c[:, None, :2] + rho[:, None, None] * unit[None]  # (C, n, 2)
        prev = np.roll(pts, 1, axis=1)
        nxt = np.roll(pts, -1, axis=1)
        pts, prev, nxt = pts.reshape(-1, 2), prev.reshape(-1, 2), nxt.reshape(-1, 2)
        keep = self.points_free(pts)
        pts, prev, nxt = pts[keep], prev[keep], nxt[keep]
        # coincident vertices of different circles: keep the first (the graph needs no duplicates)
        _, first = np.unique(np.round(pts, 9), axis=0, return_index=True)
        first.sort()
        return pts[first], prev[first], nxt[first]

    def points_free(self, p: np.ndarray) -> np.ndarray:
        """(P,) bool: centre positions where the disc touches nothing and stays inside the bounds."""
        p = np.asarray(p, dtype=np.float64).reshape(-1, 2)
        x0, y0, x1, y1 = self.box
        ok = (p[:, 0] >= x0 - _TOL) & (p[:, 0] <= x1 + _TOL) & (p[:, 1] >= y0 - _TOL) & (p[:, 1] <= y1 + _TOL)
        for lo in range(0, len(p), _CHUNK):
            q = p[lo : lo + _CHUNK]
            sub = ok[lo : lo + _CHUNK]
            if len(self.segments):
                d = point_segment_distance(q[:, None, :], self.segments[None, :, 0], self.segments[None, :, 1])
                sub &= np.all(d >= self.r - _TOL, axis=1)
            if len(self.discs):
                d = np.linalg.norm(q[:, None, :] - self.discs[None, :, :2], axis=2)
                sub &= np.all(d >= self.discs[None, :, 2] + self.r - _TOL, axis=1)
            for poly in self.polygons:
                if len(poly) >= 3:
                    sub &= ~_inside_polygon(q, poly)
            ok[lo : lo + _CHUNK] = sub
        return ok

    def segments_free(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """(P,) bool: the disc sweeping from ``a[k]`` to ``b[k]`` (both (P, 2), free) touches nothing.

        The endpoints are free and the bounds are convex, so only walls, edges and discs are
        checked; a segment cannot lie inside a polygon without crossing one of its edges.
        """
        ok = np.ones(len(a), bool)
        if len(self.segments):
            d = segment_distance(
                a[:, None, :], b[:, None, :], self.segments[None, :, 0], self.segments[None, :, 1]
            )
            ok &= np.all(d >= self.r - _TOL, axis=1)
        if len(self.discs):
            d = point_segment_distance(self.discs[None, :, :2], a[:, None, :], b[:, None, :])
            ok &= np.all(d >= self.discs[None, :, 2] + self.r - _TOL, axis=1)
        return ok


def _tangent_pairs(nodes: np.ndarray, prev: np.ndarray, nxt: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Index pairs (i < j) whose line supports the polygon at each endpoint that has one."""
    n = nodes.shape[0]
    has_poly = np.isfinite(prev[:, 0])
    rows_all, cols_all = [], []
    for lo in range(0, n, _CHUNK):
        u = nodes[lo : lo + _CHUNK]  # (B, 2)
        # tangent at v (columns) for the line from u (rows)
        tan_v = _supporting(u[:, None, :], nodes[None], prev[None], nxt[None]) | ~has_poly[None]
        # tangent at u (rows) for the line from v (columns)
        tan_u = _supporting(nodes[None], u[:, None, :], prev[lo : lo + _CHUNK, None], nxt[lo : lo + _CHUNK, None])
        tan_u |= ~has_poly[lo : lo + _CHUNK, None]
        ok = tan_v & tan_u
        i = np.arange(lo, lo + u.shape[0])[:, None]
        ok &= i < np.arange(n)[None]
        r_, c_ = np.nonzero(ok)
        rows_all.append(r_ + lo)
        cols_all.append(c_)
    return np.concatenate(rows_all), np.concatenate(cols_all)


def _supporting(u: np.ndarray, v: np.ndarray, prev: np.ndarray, nxt: np.ndarray) -> np.ndarray:
    """Whether the line u-v leaves both polygon neighbours of ``v`` on one side (broadcast)."""
    d = v - u
    e1 = prev - v
    e2 = nxt - v
    nd = np.linalg.norm(d, axis=-1)
    s1 = _cross(d, e1) / np.maximum(nd * np.linalg.norm(e1, axis=-1), 1e-300)
    s2 = _cross(d, e2) / np.maximum(nd * np.linalg.norm(e2, axis=-1), 1e-300)
    eps = 1e-9
    with np.errstate(invalid="ignore"):
        crossing = ((s1 < -eps) & (s2 > eps)) | ((s1 > eps) & (s2 < -eps))
    return ~crossing & (nd > 0)


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]


def closest_on_polyline(points: np.ndarray, p: np.ndarray) -> tuple[int, float, float]:
    """Where ``p`` (2,) [m] is closest to the polyline ``points`` (P >= 2, 2) [m].

    Returns:
        (segment index i, fraction t in [0, 1] along segment i, distance [m]).
    """
    a, b = points[:-1], points[1:]
    ab = b - a
    t = np.clip(np.sum((p - a) * ab, 1) / np.maximum(np.sum(ab * ab, 1), 1e-12), 0.0, 1.0)
    d = np.linalg.norm(a + t[:, None] * ab - p, axis=1)
    i = int(np.argmin(d))
    return i, float(t[i]), float(d[i])


def points_along(route: np.ndarray, position: np.ndarray, step: float, steps: int) -> np.ndarray:
    """(K, 2) [m] points ``step`` apart along the polyline ``route`` (P, 2) from ``position``'s
    closest point on it; the last route point repeats once reached."""
    a, ab = route[:-1], np.diff(route, axis=0)
    i, t, _ = closest_on_polyline(route, position)
    seg = np.linalg.norm(ab, axis=1)
    along = np.concatenate([[0.0], np.cumsum(seg)])  # arc length at each route point
    s0 = along[i] + t * seg[i]
    s = np.minimum(s0 + step * np.arange(1, steps + 1), along[-1])
    j = np.clip(np.searchsorted(along, s, side="right") - 1, 0, len(seg) - 1)
    f = (s - along[j]) / np.maximum(seg[j], 1e-12)
    return a[j] + f[:, None] * ab[j]


def point_segment_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """[m] Distance from points ``p`` (..., 2) to segments ``a``-``b`` (broadcast over leading axes)."""
    ab = b - a
    den = np.sum(ab * ab, axis=-1)
    t = np.sum((p - a) * ab, axis=-1) / np.where(den > 0, den, 1.0)
    t = np.clip(np.where(den > 0, t, 0.0), 0.0, 1.0)
    return np.linalg.norm(p - (a + t[..., None] * ab), axis=-1)


def segment_distance(a: np.ndarray, b: np.ndarray, c: np.ndarray, d: np.ndarray) -> np.ndarray:
    """[m] Distance between segments a-b and c-d (..., 2 each, broadcast); 0 where they cross."""
    dist = np.minimum(
        np.minimum(point_segment_distance(a, c, d), point_segment_distance(b, c, d)),
        np.minimum(point_segment_distance(c, a, b), point_segment_distance(d, a, b)),
    )
    d1 = _cross(b - a, c - a)
    d2 = _cross(b - a, d - a)
    d3 = _cross(d - c, a - c)
    d4 = _cross(d - c, b - c)
    crossing = (d1 * d2 < 0) & (d3 * d4 < 0)
    return np.where(crossing, 0.0, dist)


def _inside_polygon(p: np.ndarray, poly: np.ndarray) -> np.ndarray:
    """(P,) bool: points strictly inside a simple polygon (even-odd rule)."""
    x, y = p[:, 0:1], p[:, 1:2]
    x1, y1 = poly[None, :, 0], poly[None, :, 1]
    x2, y2 = np.roll(poly, -1, axis=0)[None, :, 0], np.roll(poly, -1, axis=0)[None, :, 1]
    straddles = (y1 > y) != (y2 > y)
    with np.errstate(divide="ignore", invalid="ignore"):
        x_cross = x1 + (y - y1) * (x2 - x1) / (y2 - y1)
    hits = straddles & (x < x_cross)
    return (np.sum(hits, axis=1) % 2) == 1
