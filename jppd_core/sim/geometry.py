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


def points_in_polygon(p: np.ndarray, poly: np.ndarray) -> np.ndarray:
    """``point_in_polygon`` for K points (K, 2) at once -> (K,) bool."""
    x, y = p[:, 0, None], p[:, 1, None]
    xs, ys = poly[:, 0], poly[:, 1]
    xn, yn = np.roll(xs, -1), np.roll(ys, -1)
    cond = (ys > y) != (yn > y)
    with np.errstate(divide="ignore", invalid="ignore"):
        xint = xs + (y - ys) * (xn - xs) / (yn - ys)
    return np.count_nonzero(cond & (x < xint), axis=1) % 2 == 1


def swept_static_clearances(p0: np.ndarray, p1: np.ndarray, radius: float, static_map: StaticMap) -> np.ndarray:
    """``swept_static_clearance`` for K sweeps ``p0[k]`` -> ``p1[k]`` (K, 2) at once -> (K,) [m]."""
    p0 = np.asarray(p0, dtype=np.float64).reshape(-1, 2)
    p1 = np.asarray(p1, dtype=np.float64).reshape(-1, 2)
    best = np.full(p0.shape[0], np.inf)
    edges = static_map.all_segments()
    if len(edges):
        d = segment_segment_distance(p0[:, None], p1[:, None], edges[None, :, 0], edges[None, :, 1])
        best = np.min(d, axis=1)
    if len(static_map.discs):
        c, r = static_map.discs[:, :2], static_map.discs[:, 2]
        best = np.minimum(best, np.min(point_segment_distance(c[None], p0[:, None], p1[:, None]) - r, axis=1))
    for poly in static_map.polygons:
        inside = points_in_polygon(p0, poly) | points_in_polygon(p1, poly)
        best = np.where(inside, np.minimum(best, -1.0), best)
    return best - radius


def closest_approach(d0: np.ndarray, dv: np.ndarray, h: float) -> np.ndarray:
    """Minimum over tau in [0, h] of ||d0 + dv * tau|| for relative positions/velocities (..., 2)."""
    vv = np.sum(dv * dv, axis=-1)
    with np.errstate(divide="ignore", invalid="ignore"):
        tau = np.where(vv > 0, -np.sum(d0 * dv, axis=-1) / vv, 0.0)
    tau = np.clip(tau, 0.0, h)
    return np.linalg.norm(d0 + dv * tau[..., None], axis=-1)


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
