"""Vectorised planar geometry shared by ``dwa`` and ``vo`` (planning frame, metres, seconds).

Everything broadcasts over leading axes so a whole candidate set is scored in one numpy pass.
"""

from __future__ import annotations

import numpy as np

from jppd_core.types import StaticMap

_EPS = 1e-12


def _cross(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    return u[..., 0] * v[..., 1] - u[..., 1] * v[..., 0]


def point_segment_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distance [m] from points ``p`` (..., 2) to segments ``a``-``b`` (..., 2), broadcasting."""
    # Component arithmetic: reductions over a length-2 axis cost more than the maths here.
    abx, aby = b[..., 0] - a[..., 0], b[..., 1] - a[..., 1]
    apx, apy = p[..., 0] - a[..., 0], p[..., 1] - a[..., 1]
    t = np.clip((apx * abx + apy * aby) / np.maximum(abx * abx + aby * aby, _EPS), 0.0, 1.0)
    return np.hypot(apx - t * abx, apy - t * aby)


def segment_segment_distance(p0: np.ndarray, p1: np.ndarray, q0: np.ndarray, q1: np.ndarray) -> np.ndarray:
    """Minimum distance [m] between segments p0-p1 and q0-q1 (..., 2); 0 where they cross."""
    d = np.minimum(
        np.minimum(point_segment_distance(p0, q0, q1), point_segment_distance(p1, q0, q1)),
        np.minimum(point_segment_distance(q0, p0, p1), point_segment_distance(q1, p0, p1)),
    )
    r, s = p1 - p0, q1 - q0
    denom = _cross(r, s)
    qp = q0 - p0
    safe = np.where(np.abs(denom) > _EPS, denom, 1.0)
    t, u = _cross(qp, s) / safe, _cross(qp, r) / safe
    crossing = (np.abs(denom) > _EPS) & (t >= 0) & (t <= 1) & (u >= 0) & (u <= 1)
    return np.where(crossing, 0.0, d)


def nearby_map(static_map: StaticMap, reach: float) -> StaticMap:
    """The walls, polygon edges (as segments) and discs of a map within ``reach`` [m] of the origin."""
    edges = static_map.all_segments()
    if len(edges):
        edges = edges[point_segment_distance(np.zeros(2), edges[:, 0], edges[:, 1]) <= reach]
    discs = static_map.discs
    if len(discs):
        discs = discs[np.linalg.norm(discs[:, :2], axis=1) - discs[:, 2] <= reach]
    return StaticMap(segments=edges, discs=discs, polygons=())


def point_clearance(points: np.ndarray, static_map: StaticMap) -> np.ndarray:
    """(...) [m] distance from points (..., 2) to the nearest wall, polygon edge or disc (inf: none)."""
    best = np.full(points.shape[:-1], np.inf)
    edges = static_map.all_segments()
    if len(edges):
        best = np.minimum(best, point_segment_distance(points[..., None, :], edges[:, 0], edges[:, 1]).min(axis=-1))
    if len(static_map.discs):
        c, r = static_map.discs[:, :2], static_map.discs[:, 2]
        best = np.minimum(best, (np.linalg.norm(points[..., None, :] - c, axis=-1) - r).min(axis=-1))
    return best


def _swept_clearance(a: np.ndarray, b: np.ndarray, static_map: StaticMap) -> np.ndarray:
    """(P,) [m] exact distance from segments a-b (P, 2) to the nearest wall, polygon edge or disc."""
    best = np.full(len(a), np.inf)
    edges = static_map.all_segments()
    if len(edges):
        d = segment_segment_distance(a[:, None], b[:, None], edges[None, :, 0], edges[None, :, 1])
        best = np.minimum(best, d.min(axis=1))
    if len(static_map.discs):
        c, r = static_map.discs[:, :2], static_map.discs[:, 2]
        best = np.minimum(best, (point_segment_distance(c[None], a[:, None], b[:, None]) - r).min(axis=1))
    return best


def path_static_clearance(paths: np.ndarray, static_map: StaticMap, radius: float,
                          exact_below: float = 0.0) -> np.ndarray:
    """Edge-to-shape clearance [m] of a disc swept along each segment of each path.

    Exact (the swept disc's distance) on every interval that could come within ``exact_below`` of
    a shape; elsewhere the smaller of the two end samples' clearances, which overestimates the
    interval's minimum by less than half the interval's length and only where it exceeds
    ``exact_below`` by more than that. The costly segment-segment distances are thus only
    computed near walls.

    Args:
        paths: (C, T + 1, 2) [m] robot positions, the first one the start.
        static_map: walls, polygon props (their edges) and disc props.
        radius: [m] the robot's radius.
        exact_below: [m] clearance below which an interval is computed exactly (the contact margin).
    Returns:
        (C, T) clearance of each path segment (``inf`` on an empty map). A robot inside a polygon
        is not detected (the planners never plan into one from outside).
    """
    point = point_clearance(paths, static_map) - radius  # (C, T + 1)
    approx = np.minimum(point[:, :-1], point[:, 1:])
    half = 0.5 * np.linalg.norm(np.diff(paths, axis=1), axis=2)
    close = approx - half < exact_below  # the interval may dip below the threshold between samples
    if np.any(close):
        ci, ki = np.nonzero(close)
        approx = approx.copy()
        approx[ci, ki] = _swept_clearance(paths[ci, ki], paths[ci, ki + 1], static_map) - radius
    return approx


def segment_closest_approach(rel: np.ndarray) -> np.ndarray:
    """Smallest norm of a relative position that moves linearly between consecutive samples.

    Args:
        rel: (..., T + 1, 2) [m] relative positions at the sample times.
    Returns:
        (..., T) [m] minimum distance over each interval (exact for piecewise-linear motion).
    """
    x, y = rel[..., 0], rel[..., 1]
    x0, y0 = x[..., :-1], y[..., :-1]
    dx, dy = x[..., 1:] - x0, y[..., 1:] - y0
    s = np.clip(-(x0 * dx + y0 * dy) / np.maximum(dx * dx + dy * dy, _EPS), 0.0, 1.0)
    return np.hypot(x0 + s * dx, y0 + s * dy)


def disc_time_to_collision(p: np.ndarray, w: np.ndarray, reach: np.ndarray) -> np.ndarray:
    """First time [s] at which a point moving with ``w`` from the origin enters a disc.

    Args:
        p: (..., 2) [m] disc centres (relative to the robot).
        w: (..., 2) [m/s] velocity of the robot relative to the disc.
        reach: (...) [m] combined radius.
    Returns:
        (...) time to collision: ``inf`` if never; ``0`` when already inside and not moving apart
        (inside and separating counts as ``inf``: that velocity only helps).
    """
    pw = np.sum(p * w, axis=-1)
    ww = np.sum(w * w, axis=-1)
    c = np.sum(p * p, axis=-1) - reach**2
    disc = pw**2 - ww * c
    hit = (pw > 0) & (disc >= 0) & (ww > _EPS)
    t = np.where(hit, (pw - np.sqrt(np.maximum(disc, 0.0))) / np.maximum(ww, _EPS), np.inf)
    inside = c <= 0
    return np.where(inside, np.where(pw > 0, 0.0, np.inf), np.maximum(t, 0.0))


def capsule_time_to_collision(a: np.ndarray, b: np.ndarray, w: np.ndarray, reach: float) -> np.ndarray:
    """First time [s] at which a point moving with ``w`` from the origin comes within ``reach`` of a segment.

    Args:
        a, b: (S, 2) [m] segment end points (static, relative to the robot).
        w: (C, 2) [m/s] robot velocities.
        reach: [m] robot radius plus margin.
    Returns:
        (C, S) time to collision (``inf`` if never, ``0`` if already within reach and approaching).
    """
    w_ = w[:, None, :]  # (C, 1, 2)
    ends = np.minimum(disc_time_to_collision(a[None], w_, np.asarray(reach)),
                      disc_time_to_collision(b[None], w_, np.asarray(reach)))
    ab = b - a
    length = np.maximum(np.linalg.norm(ab, axis=-1), _EPS)
    n = np.stack([-ab[:, 1], ab[:, 0]], axis=-1) / length[:, None]  # (S, 2) unit normal
    d0 = -np.sum(n * a, axis=-1)  # signed distance of the origin from the line
    sign = np.where(d0 >= 0, 1.0, -1.0)
    n, d0 = n * sign[:, None], d0 * sign  # normal toward the robot, d0 >= 0
    closing = -np.sum(n[None] * w_, axis=-1)  # (C, S) speed toward the line
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.where(closing > _EPS, (d0[None] - reach) / closing, np.inf)
    t = np.maximum(t, 0.0)
    finite_t = np.where(np.isfinite(t), t, 0.0)
    contact = w_ * finite_t[..., None]  # (C, S, 2) robot centre at the moment it reaches the line
    u = np.sum((contact - a[None]) * ab[None], axis=-1) / (length[None] ** 2)
    on_side = np.isfinite(t) & (u >= 0.0) & (u <= 1.0)
    # Already within reach of the segment's side: approaching means contact now.
    u0 = np.sum(-a * ab, axis=-1) / length**2
    inside = (d0 < reach) & (u0 >= 0) & (u0 <= 1)
    side = np.where(on_side, t, np.inf)
    side = np.where(inside[None], np.where(closing > 0, 0.0, np.inf), side)
    return np.minimum(ends, side)
