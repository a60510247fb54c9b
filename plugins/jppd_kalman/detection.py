"""LiDAR scan -> disc detections: static-map removal, Euclidean clustering, disc fit (planning frame).

The sensor sits at the origin of the planning frame. A LiDAR sees only the near side of a disc, so
the mean of a cluster's points lies *inside* the near rim, not at the centre. ``fit_discs``
estimates the radius from the cluster's angular extent and then places the centre at that radius
behind the visible arc (least squares, see ``fit_discs``). ``detect_discs`` also flags clusters
whose arc is cut short (by something in front, by static-map removal next to a wall, or by the
edge of the field of view), whose radius estimate is therefore too small.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from jppd_core.types import LidarScan, StaticMap

_GN_ITERATIONS = 6  # Gauss-Newton steps of the centre fit (fixed count: determinism, no time cap)


@dataclass(frozen=True)
class DiscDetections:
    """Discs found in one scan, in the planning frame."""

    centres: np.ndarray  # (N, 2) [m]
    radii: np.ndarray  # (N,) [m]
    points: np.ndarray  # (N,) int, LiDAR returns in each cluster
    occluded: np.ndarray | None = None  # (N,) bool, an edge of the cluster is hidden (see detect_discs)


def static_mask(points: np.ndarray, static_map: StaticMap, tolerance: float) -> np.ndarray:
    """(P,) bool, True where a point lies within ``tolerance`` [m] of a wall, polygon edge or disc prop.

    Args:
        points: (P, 2) [m] scan points, planning frame.
        static_map: the static geometry in the same frame.
        tolerance: [m] distance under which a return is attributed to the map.
    """
    p = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    hit = np.zeros(len(p), bool)
    if not len(p):
        return hit
    edges = static_map.all_segments()
    if len(edges):
        a, e = edges[:, 0], edges[:, 1] - edges[:, 0]  # (S, 2)
        ee = np.maximum(np.einsum("ij,ij->i", e, e), 1e-300)
        ap = p[:, None, :] - a[None]  # (P, S, 2)
        s = np.clip(np.einsum("psj,sj->ps", ap, e) / ee, 0.0, 1.0)
        d2 = np.sum((ap - s[..., None] * e[None]) ** 2, axis=-1)  # (P, S)
        hit |= np.any(d2 <= tolerance**2, axis=1)
    discs = static_map.discs
    if len(discs):
        d = np.linalg.norm(p[:, None, :] - discs[None, :, :2], axis=-1) - discs[None, :, 2]
        hit |= np.any(np.abs(d) <= tolerance, axis=1)
    return hit


def cluster_labels(points: np.ndarray, distance: float) -> np.ndarray:
    """(P,) int cluster label of each point: connected components of the ``distance`` [m] graph.

    Single linkage (DBSCAN with one core point): two points closer than ``distance`` share a cluster.
    Labels are numbered in order of first appearance, so they are deterministic.
    """
    p = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    n = len(p)
    if n == 0:
        return np.zeros(0, np.int64)
    pairs = cKDTree(p).query_pairs(distance, output_type="ndarray")
    graph = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(n, n))
    _, labels = connected_components(graph, directed=False)
    return labels.astype(np.int64)


def fit_discs(points: np.ndarray, labels: np.ndarray, beam_spacing: float, default_radius: float,
              min_radius: float, max_radius: float, min_points_for_radius: int = 3) -> DiscDetections:
    """Centre and radius of each cluster seen from the origin.

    Radius: the cluster spans the bearings [b_min, b_max]; the tangent beams lie on average half a
    beam spacing beyond the outermost hits, so the disc subtends ``2 a = b_max - b_min + spacing``.
    A disc of radius r whose near point is at range rho subtends ``sin a = r / (rho + r)``, so
    ``r = rho sin a / (1 - sin a)`` (clipped to [min_radius, max_radius]); clusters with fewer
    than ``min_points_for_radius`` points, whose extent says little, get ``default_radius``.

    Centre: with the radius fixed, the centre minimises ``sum_i (|p_i - c| - r)^2`` (Gauss-Newton,
    a fixed number of steps), started at ``mean(p) + (pi / 4) r u`` with ``u`` the unit bearing of
    the cluster: for a half disc sampled uniformly across its width the mean point lies
    ``(pi / 4) r`` in front of the centre. So the centre is moved outward, away from the sensor, by
    about ``(pi / 4) r`` from the visible points' mean (by exactly ``r`` from a single point).

    Args:
        points: (P, 2) [m] points, planning frame, sensor at the origin.
        labels: (P,) int, cluster of each point (0..C-1).
        beam_spacing: [rad] angle between neighbouring beams.
        default_radius, min_radius, max_radius: [m] radius prior and bounds.
        min_points_for_radius: fewer points than this: the radius is ``default_radius``.
    Returns:
        ``DiscDetections`` with one row per label.
    """
    p = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    labels = np.asarray(labels, np.int64).reshape(-1)
    c = int(labels.max()) + 1 if len(labels) else 0
    if c == 0:
        return DiscDetections(np.zeros((0, 2)), np.zeros(0), np.zeros(0, np.int64))
    count = np.bincount(labels, minlength=c).astype(np.float64)
    rng = np.linalg.norm(p, axis=1)
    unit = p / np.maximum(rng, 1e-12)[:, None]
    u = np.stack([np.bincount(labels, unit[:, k], c) for k in range(2)], axis=1)
    u /= np.maximum(np.linalg.norm(u, axis=1), 1e-12)[:, None]  # (C, 2) mean bearing
    ul = u[labels]
    rel = np.arctan2(ul[:, 0] * unit[:, 1] - ul[:, 1] * unit[:, 0], np.einsum("ij,ij->i", ul, unit))
    order = np.argsort(labels, kind="stable")
    starts = np.searchsorted(labels[order], np.arange(c))  # every label 0..C-1 has a point
    lo = np.minimum.reduceat(rel[order], starts)
    hi = np.maximum.reduceat(rel[order], starts)
    rho = np.minimum.reduceat(rng[order], starts)
    half = np.minimum(0.5 * (hi - lo + beam_spacing), 0.5 * math.pi - 1e-3)
    s = np.sin(half)
    radius = np.clip(rho * s / (1.0 - s), min_radius, max_radius)
    radius = np.where(count >= min_points_for_radius, radius, default_radius)

    mean = np.stack([np.bincount(labels, p[:, k], c) for k in range(2)], axis=1) / count[:, None]
    centre = mean + (0.25 * math.pi) * radius[:, None] * u
    single = count < 2
    first = np.zeros(c, np.int64)
    first[labels[::-1]] = np.arange(len(labels))[::-1]  # index of a point of each cluster
    centre[single] = p[first[single]] + radius[single, None] * unit[first[single]]
    for _ in range(_GN_ITERATIONS):
        d = p - centre[labels]  # (P, 2) centre -> point
        dist = np.maximum(np.linalg.norm(d, axis=1), 1e-9)
        res = dist - radius[labels]
        jac = -d / dist[:, None]  # d res / d centre
        jtj = np.stack([np.bincount(labels, jac[:, i] * jac[:, j], c) for i, j in ((0, 0), (0, 1), (1, 1))], axis=1)
        jtr = np.stack([np.bincount(labels, jac[:, k] * res, c) for k in range(2)], axis=1)
        a, b, e = jtj[:, 0] + 1e-9, jtj[:, 1], jtj[:, 2] + 1e-9
        det = a * e - b * b
        step = -np.stack([e * jtr[:, 0] - b * jtr[:, 1], a * jtr[:, 1] - b * jtr[:, 0]], axis=1) / det[:, None]
        # Two or three nearly collinear points leave the depth ill-posed: clip the step so the
        # centre stays within one radius of the start and never jumps to the near side.
        step_norm = np.linalg.norm(step, axis=1)
        step *= np.minimum(1.0, radius / np.maximum(step_norm, 1e-12))[:, None]
        centre = np.where(single[:, None], centre, centre + step)
    # The centre lies beyond the nearest return (seen from the sensor); a fit that converged to
    # the mirror solution in front of the arc is replaced by its start point.
    behind = np.einsum("ij,ij->i", centre, u) >= rho
    start = mean + (0.25 * math.pi) * radius[:, None] * u
    centre = np.where(behind[:, None] | single[:, None], centre, start)
    return DiscDetections(centre, radius, count.astype(np.int64))


def beam_spacing(scan: LidarScan) -> float:
    """[rad] median angle between neighbouring beams of ``scan`` (2 pi / B for a full circle)."""
    a = np.sort(np.asarray(scan.angles, dtype=np.float64)[np.isfinite(scan.angles)])
    if len(a) < 2:
        return 2.0 * math.pi
    return float(np.median(np.diff(a)))


def detect_discs(scan: LidarScan, static_map: StaticMap, *, static_tolerance: float, cluster_distance: float,
                 min_points: int, default_radius: float, min_radius: float, max_radius: float) -> DiscDetections:
    """Scan -> discs not explained by the static map (planning frame).

    Args:
        scan: the LiDAR scan (planning frame, sensor at the origin; ``inf`` = no return).
        static_map: static geometry in the planning frame; returns within ``static_tolerance`` [m]
            of it are removed.
        cluster_distance: [m] single-linkage distance of the clustering.
        min_points: clusters with fewer returns are dropped.
        default_radius, min_radius, max_radius: [m] see ``fit_discs``.
    """
    ok = np.isfinite(scan.ranges) & np.isfinite(scan.angles)
    beam = np.flatnonzero(ok)  # scan index of each point
    r, a = scan.ranges[ok], scan.angles[ok]
    pts = np.stack([r * np.cos(a), r * np.sin(a)], axis=-1)
    moving = ~static_mask(pts, static_map, static_tolerance)
    static_beam = np.zeros(len(scan.ranges), bool)
    static_beam[beam[~moving]] = True
    pts, beam = pts[moving], beam[moving]
    labels = cluster_labels(pts, cluster_distance)
    if len(labels):
        keep = np.bincount(labels)[labels] >= min_points
        pts, labels, beam = pts[keep], labels[keep], beam[keep]
        _, labels = np.unique(labels, return_inverse=True)
    labels = labels.reshape(-1)
    det = fit_discs(pts, labels, beam_spacing(scan), default_radius, min_radius, max_radius)
    occluded = _occluded_edges(scan, labels, beam, len(det.radii), static_beam, cluster_distance)
    return DiscDetections(det.centres, det.radii, det.points, occluded)


def _occluded_edges(scan: LidarScan, labels: np.ndarray, beam: np.ndarray, clusters: int,
                    static_beam: np.ndarray, touch: float) -> np.ndarray:
    """(C,) bool: a cluster whose visible arc is cut short at either angular end.

    Cut short: the beam just outside the end returned from nearer than the cluster (something in
    front hides part of it), or it is a static-map return within ``touch`` [m] of the end point (a
    disc next to a wall loses the returns that static removal took), or the end is the edge of the
    field of view. Such a cluster shows less than the disc's width: its radius estimate is too small.
    """
    out = np.zeros(clusters, bool)
    if clusters == 0:
        return out
    angles = np.asarray(scan.angles, dtype=np.float64)
    order = np.argsort(np.where(np.isfinite(angles), angles, np.inf), kind="stable")
    b = int(np.count_nonzero(np.isfinite(angles)))
    rank = np.empty(len(angles), np.int64)
    rank[order] = np.arange(len(angles))
    full_circle = b >= 2 and (b + 1) * beam_spacing(scan) >= 2.0 * math.pi - 1e-6
    ranges = np.asarray(scan.ranges, dtype=np.float64)
    for c in range(clusters):
        members = beam[labels == c]
        rk = rank[members]
        if full_circle and rk.max() - rk.min() > b // 2:  # the cluster straddles the seam at +-pi
            rk = np.where(rk < b // 2, rk + b, rk)
        near = float(np.min(ranges[members]))
        for end, edge in ((int(rk.argmin()), int(rk.min()) - 1), (int(rk.argmax()), int(rk.max()) + 1)):
            if not full_circle and not 0 <= edge < b:
                out[c] = True  # cut by the edge of the field of view
                continue
            nb = order[edge % b]
            if not np.isfinite(ranges[nb]):
                continue
            if ranges[nb] < near:
                out[c] = True
            elif static_beam[nb]:
                e = members[end]
                gap = math.hypot(ranges[nb] * math.cos(angles[nb]) - ranges[e] * math.cos(angles[e]),
                                 ranges[nb] * math.sin(angles[nb]) - ranges[e] * math.sin(angles[e]))
                out[c] |= gap < touch
    return out
