"""Exact planar distances used for clearance at physics resolution (world frame, metres)."""

from __future__ import annotations

import numpy as np

from jppd_core.types import StaticMap


def point_segment_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distance from points ``p`` (..., 2) to segments ``a``-``b`` (..., 2), broadcasting."""
    ab = b - a
    denom = np.maximum(np.sum(ab * ab, axis=-1), 1e-300)
    t = np.clip(np.sum((p - a) * ab, axis=-1) / denom, 0.0, 1.0)
    closest = a + t[..., None] * ab
    return np.linalg.norm(p - closest, axis=-1)


def _cross(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    return u[..., 0] * v[..., 1] - u[..., 1] * v[..., 0]


def segments_intersect(p0: np.ndarray, p1: np.ndarray, q0: np.ndarray, q1: np.ndarray) -> np.ndarray:
    """Whether segments p0-p1 and q0-q1 (..., 2) properly cross or touch."""
    r, s = p1 - p0, q1 - q0
    denom = _cross(r, s)
    qp = q0 - p0
    with np.errstate(divide="ignore", invalid="ignore"):
        t = _cross(qp, s) / denom
        u = _cross(qp, r) / denom
    return (np.abs(denom) > 1e-15) & (t >= 0) & (t <= 1) & (u >= 0) & (u <= 1)


def segment_segment_distance(p0, p1, q0, q1) -> np.ndarray:
    """Minimum distance between segments p0-p1 and q0-q1 (..., 2); 0 where they cross."""
    d = np.minimum.reduce([
        point_segment_distance(p0, q0, q1),
        point_segment_distance(p1, q0, q1),
        point_segment_distance(q0, p0, p1),
        point_segment_distance(q1, p0, p1),
    ])
    return np.where(segments_intersect(p0, p1, q0, q1), 0.0, d)


def point_in_polygon(p: np.ndarray, poly: np.ndarray) -> bool:
    """Even-odd rule for one point (2,) and a polygon (V, 2)."""
    x, y = p
    xs, ys = poly[:, 0], poly[:, 1]
    xn, yn = np.roll(xs, -1), np.roll(ys, -1)
    cond = (ys > y) != (yn > y)
    with np.errstate(divide="ignore", invalid="ignore"):
        xint = xs + (y - ys) * (xn - xs) / (yn - ys)
    return bool(np.count_nonzero(cond & (x < xint)) % 2 == 1)


def swept_static_clearance(p0: np.ndarray, p1: np.ndarray, radius: float, static_map: StaticMap) -> float:
    """Smallest edge-to-shape clearance [m] of a disc moving linearly from ``p0`` to ``p1``.

    Negative inside a prop. Walls are zero-thickness segments.
    """
    best = np.inf
    edges = static_map.all_segments()
    if len(edges):
        d = segment_segment_distance(p0[None], p1[None], edges[:, 0], edges[:, 1])
        best = float(np.min(d))
    if len(static_map.discs):
        c, r = static_map.discs[:, :2], static_map.discs[:, 2]
        best = min(best, float(np.min(point_segment_distance(c, p0[None], p1[None]) - r)))
    for poly in static_map.polygons:
        if point_in_polygon(p0, poly) or point_in_polygon(p1, poly):
            best = min(best, -1.0)
    return best - radius


def _point_segment_distance_xy(px, py, ax, ay, bx, by):
    """``point_segment_distance`` on separate x / y arrays (broadcasting): the same operations
    in the same order, without the small-axis reductions (bit-identical, several times faster)."""
    abx, aby = bx - ax, by - ay
    denom = np.maximum(abx * abx + aby * aby, 1e-300)
    t = np.clip(((px - ax) * abx + (py - ay) * aby) / denom, 0.0, 1.0)
    dx = px - (ax + t * abx)
    dy = py - (ay + t * aby)
    return np.sqrt(dx * dx + dy * dy)


def swept_static_clearances(p0: np.ndarray, p1: np.ndarray, radius: float, static_map: StaticMap) -> np.ndarray:
    """``swept_static_clearance`` for K sweeps ``p0[k]`` -> ``p1[k]`` (K, 2) at once -> (K,) [m].

    Element for element the arithmetic of the single-sweep function, on x / y arrays.
    """
    p0 = np.asarray(p0, dtype=np.float64).reshape(-1, 2)
    p1 = np.asarray(p1, dtype=np.float64).reshape(-1, 2)
    best = np.full(p0.shape[0], np.inf)
    x0, y0, x1, y1 = p0[:, 0, None], p0[:, 1, None], p1[:, 0, None], p1[:, 1, None]  # (K, 1)
    edges = static_map.all_segments()
    if len(edges):
        qx0, qy0, qx1, qy1 = edges[:, 0, 0], edges[:, 0, 1], edges[:, 1, 0], edges[:, 1, 1]  # (S,)
        # The four end-point distances of segment_segment_distance as one (4, K, S) pass.
        shape = (4, p0.shape[0], len(edges))
        px, py, ax_, ay_, bx_, by_ = (np.empty(shape) for _ in range(6))
        for j, (a, b, c, d) in enumerate(((x0, y0, qx0, qy0), (x1, y1, qx0, qy0), (qx0, qy0, x0, y0), (qx1, qy1, x0, y0))):
            px[j], py[j], ax_[j], ay_[j] = a, b, c, d
        bx_[:2], by_[:2], bx_[2:], by_[2:] = qx1, qy1, x1, y1
        d4 = _point_segment_distance_xy(px, py, ax_, ay_, bx_, by_)
        d = np.minimum(np.minimum(d4[0], d4[1]), np.minimum(d4[2], d4[3]))
        # segments_intersect, on components
        rx, ry = x1 - x0, y1 - y0
        sx, sy = qx1 - qx0, qy1 - qy0
        denom = rx * sy - ry * sx
        qpx, qpy = qx0 - x0, qy0 - y0
        with np.errstate(divide="ignore", invalid="ignore"):
            t = (qpx * sy - qpy * sx) / denom
            u = (qpx * ry - qpy * rx) / denom
        cross = (np.abs(denom) > 1e-15) & (t >= 0) & (t <= 1) & (u >= 0) & (u <= 1)
        best = np.min(np.where(cross, 0.0, d), axis=1)
    if len(static_map.discs):
        c, r = static_map.discs[:, :2], static_map.discs[:, 2]
        dd = _point_segment_distance_xy(c[None, :, 0], c[None, :, 1], x0, y0, x1, y1) - r
        best = np.minimum(best, np.min(dd, axis=1))
    if static_map.polygons:
        k = p0.shape[0]
        ends = np.concatenate([p0, p1])
        for poly in static_map.polygons:
            inside = points_in_polygon(ends, poly)
            best = np.where(inside[:k] | inside[k:], np.minimum(best, -1.0), best)
    return best - radius


def points_in_polygon(p: np.ndarray, poly: np.ndarray) -> np.ndarray:
    """``point_in_polygon`` for K points (K, 2) at once -> (K,) bool."""
    x, y = p[:, 0, None], p[:, 1, None]
    xs, ys = poly[:, 0], poly[:, 1]
    xn, yn = np.concatenate([xs[1:], xs[:1]]), np.concatenate([ys[1:], ys[:1]])  # np.roll(., -1)
    cond = (ys > y) != (yn > y)
    with np.errstate(divide="ignore", invalid="ignore"):
        xint = xs + (y - ys) * (xn - xs) / (yn - ys)
    return np.count_nonzero(cond & (x < xint), axis=1) % 2 == 1


def closest_approach(d0: np.ndarray, dv: np.ndarray, h: float) -> np.ndarray:
    """Minimum over tau in [0, h] of ||d0 + dv * tau|| for relative positions/velocities (..., 2).

    The sums and the norm over the last axis are written out on x / y (a sum of two terms is the
    same operation either way).
    """
    d0 = np.asarray(d0, dtype=np.float64)
    dv = np.asarray(dv, dtype=np.float64)
    d0x, d0y, dvx, dvy = d0[..., 0], d0[..., 1], dv[..., 0], dv[..., 1]
    vv = dvx * dvx + dvy * dvy
    with np.errstate(divide="ignore", invalid="ignore"):
        tau = np.where(vv > 0, -(d0x * dvx + d0y * dvy) / vv, 0.0)
    tau = np.clip(tau, 0.0, h)
    ex = d0x + dvx * tau
    ey = d0y + dvy * tau
    return np.sqrt(ex * ex + ey * ey)


def closest_static_point(p: np.ndarray, static_map: StaticMap) -> np.ndarray | None:
    """(2,) [m] the point of the walls and props nearest to ``p`` (None on an empty map)."""
    best, point = np.inf, None
    edges = static_map.all_segments()
    if len(edges):
        a, b = edges[:, 0], edges[:, 1]
        ab = b - a
        t = np.clip(np.sum((p - a) * ab, axis=-1) / np.maximum(np.sum(ab * ab, axis=-1), 1e-300), 0.0, 1.0)
        q = a + t[:, None] * ab
        d = np.linalg.norm(q - p, axis=1)
        k = int(np.argmin(d))
        best, point = float(d[k]), q[k]
    for cx, cy, r in static_map.discs:
        c = np.array([cx, cy])
        off = p - c
        dist = float(np.linalg.norm(off))
        if dist - r < best:
            best = dist - r
            point = c + off * (r / dist) if dist > 0 else c
    return point


_SEGMENT_TERMS: tuple = (None, None)  # (key bytes, terms) of the last segment set asked for, set in one
# assignment so a reader never pairs one set's key with another's terms


def segment_terms(seg: np.ndarray) -> tuple:
    """(ax, ay, abx, aby, ab_safe, has_len, all_len) of (S, 2, 2) segments: start points, the
    vectors to the ends, |ab|^2 (1.0 where a segment has no length), which have length and whether
    all do. The point-to-segment projections of ORCA's static lines and the social-force wall
    push share them; they are computed once per segment set (the world passes the same walls
    every cycle) and returned read-only, so a cached value is exactly what a fresh one would be."""
    global _SEGMENT_TERMS
    key = seg.tobytes() + bytes(str(seg.shape), "ascii")
    cached = _SEGMENT_TERMS
    if cached[0] == key:
        return cached[1]
    ax, ay = seg[:, 0, 0], seg[:, 0, 1]
    abx, aby = seg[:, 1, 0] - ax, seg[:, 1, 1] - ay
    ab_sq = abx * abx + aby * aby
    has_len = ab_sq > 0.0
    ab_safe = np.where(has_len, ab_sq, 1.0)
    arrays = tuple(np.array(a) for a in (ax, ay, abx, aby, ab_safe, has_len))
    for a in arrays:
        a.flags.writeable = False
    terms = (*arrays, bool(has_len.all()))
    _SEGMENT_TERMS = (key, terms)
    return terms
