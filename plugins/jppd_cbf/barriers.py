"""Barrier rows of the ``cbf_qp`` filter: participants, static segments and disc props.

Every obstacle is a disc: centre ``o`` [m], velocity ``w`` [m/s], radius ``r`` [m] (a static
segment is the closest point of the segment with radius 0 and ``w = 0``; the squared distance to
a convex set has gradient ``2 (p - c)``, so this is exact for a straight segment). With the
reference point ``p`` (the robot centre, or the unicycle's look-ahead point), its velocity
``J u`` linear in the decision ``u``, and ``R = r_ref + r + margin``, the barrier is
``h = ||p - o||^2 - R^2`` and the condition ``dh/dt + alpha h >= 0`` reads

    2 (p - o) . (J u - w) + alpha h >= 0.

Each row is divided by ``2 ||p - o||`` (positive, so the same set) so that rows and their
slacks are in m/s: ``d . J u >= d . w - alpha h / (2 ||p - o||)`` with ``d`` the unit vector
from the obstacle to ``p``. A coincident centre (``||p - o|| < 1e-9``) keeps an unnormalised
row with zero coefficients, which only slack can satisfy (released, never a division by zero).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

_COINCIDENT = 1e-9  # [m]


@dataclass(frozen=True)
class Obstacles:
    """Discs a barrier is built for (planning frame)."""

    centres: np.ndarray  # (B, 2) [m]
    velocities: np.ndarray  # (B, 2) [m/s]
    radii: np.ndarray  # (B,) [m]
    labels: tuple[str, ...]  # (B,) "track:<id>", "segment:<k>", "disc:<k>"

    @staticmethod
    def empty() -> "Obstacles":
        return Obstacles(np.zeros((0, 2)), np.zeros((0, 2)), np.zeros(0), ())

    @property
    def count(self) -> int:
        return int(self.radii.shape[0])


@dataclass(frozen=True)
class BarrierRows:
    """Rows ``G u + s >= g`` (normalised, m/s) and the raw barrier values behind them."""

    G: np.ndarray  # (B, 2) coefficients on the decision u
    g: np.ndarray  # (B,) [m/s] right-hand sides
    h: np.ndarray  # (B,) [m^2] barrier values now
    distance: np.ndarray  # (B,) [m] ||p - o||
    labels: tuple[str, ...]


def closest_points_on_segments(p: np.ndarray, segments: np.ndarray) -> np.ndarray:
    """(S, 2) [m] the point of each segment (S, 2, 2) [m] closest to the point ``p`` (2,) [m]."""
    a, b = segments[:, 0], segments[:, 1]
    e = b - a
    ee = np.einsum("ij,ij->i", e, e)
    t = np.einsum("ij,ij->i", p[None] - a, e) / np.where(ee > 0, ee, 1.0)
    t = np.clip(np.where(ee > 0, t, 0.0), 0.0, 1.0)
    return a + t[:, None] * e


def _nearest(gaps: np.ndarray, keep: np.ndarray, cap: int) -> np.ndarray:
    """Indices of the ``cap`` smallest gaps among ``keep`` (stable, so ties keep input order)."""
    idx = np.flatnonzero(keep)
    if len(idx) > cap:
        idx = idx[np.argsort(gaps[idx], kind="stable")[:cap]]
    return np.sort(idx)


def select_participants(p: np.ndarray, positions: np.ndarray, velocities: np.ndarray, radii: np.ndarray,
                        ids: np.ndarray, r_ref: float, max_range: float, cap: int) -> Obstacles:
    """The tracked participants (N, 2) [m], (N, 2) [m/s], (N,) [m] within ``max_range`` of gap.

    ``p`` (2,) [m] is the reference point, ``r_ref`` [m] its radius; at most ``cap`` nearest.
    """
    if len(radii) == 0 or cap == 0:
        return Obstacles.empty()
    gaps = np.linalg.norm(positions - p[None], axis=1) - radii - r_ref
    idx = _nearest(gaps, gaps <= max_range, cap)
    return Obstacles(positions[idx], velocities[idx], radii[idx], tuple(f"track:{int(ids[i])}" for i in idx))


def select_static(p: np.ndarray, segments: np.ndarray, discs: np.ndarray, r_ref: float, max_range: float,
                  cap: int) -> Obstacles:
    """Static segments (S, 2, 2) [m] (closest points) and disc props (D, 3) [m] near ``p`` (2,) [m]."""
    if cap == 0:
        return Obstacles.empty()
    centres = [closest_points_on_segments(p, segments)] if len(segments) else []
    radii = [np.zeros(len(segments))] if len(segments) else []
    labels = [f"segment:{k}" for k in range(len(segments))]
    if len(discs):
        centres.append(discs[:, :2])
        radii.append(discs[:, 2])
        labels += [f"disc:{k}" for k in range(len(discs))]
    if not centres:
        return Obstacles.empty()
    c, r = np.concatenate(centres), np.concatenate(radii)
    gaps = np.linalg.norm(c - p[None], axis=1) - r - r_ref
    idx = _nearest(gaps, gaps <= max_range, cap)
    return Obstacles(c[idx], np.zeros((len(idx), 2)), r[idx], tuple(labels[i] for i in idx))


def concat(*parts: Obstacles) -> Obstacles:
    """The obstacles of ``parts`` in order."""
    parts = tuple(p for p in parts if p.count)
    if not parts:
        return Obstacles.empty()
    return Obstacles(np.concatenate([p.centres for p in parts]), np.concatenate([p.velocities for p in parts]),
                     np.concatenate([p.radii for p in parts]), sum((p.labels for p in parts), ()))


def barrier_rows(p: np.ndarray, J: np.ndarray, obstacles: Obstacles, r_ref: float, margin: float,
                 alpha: float) -> BarrierRows:
    """Normalised barrier rows for reference point ``p`` (2,) [m] with velocity ``J u`` (J (2, 2)).

    Args:
        p: (2,) [m] reference point (robot centre or look-ahead point), planning frame.
        J: (2, 2) maps the decision ``u`` to the reference point's velocity [m/s].
        obstacles: discs to keep clear of.
        r_ref: [m] radius around ``p`` that must stay clear (robot radius, + look-ahead).
        margin: [m] added to the sum of radii.
        alpha: [1/s] class-K gain.
    """
    diff = p[None] - obstacles.centres  # (B, 2) [m]
    dist = np.linalg.norm(diff, axis=1)
    R = r_ref + obstacles.radii + margin
    h = dist**2 - R**2
    ok = dist >= _COINCIDENT
    scale = np.where(ok, 2.0 * dist, 1.0)
    grad = np.where(ok[:, None], diff, 0.0) * (2.0 / scale)[:, None]  # unit vector (or 0)
    G = grad @ J
    g = np.einsum("ij,ij->i", grad, obstacles.velocities) - alpha * h / scale
    return BarrierRows(G, g, h, dist, obstacles.labels)
