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

Robust rows (participants that turn or speed up). The tracked velocity ``w`` is an estimate
held constant over the cycle; a participant may deviate from it by its velocity uncertainty
and by its acceleration ``a_p`` (a class-dependent bound, ``jppd_cbf.params``). With ``d`` the
unit vector from the obstacle to ``p``, ``c_p = d . w + k sigma_d`` the worst-case closing speed
of the participant now (``sigma_d = sqrt(d^T Sigma_v d)``, ``Sigma_v`` the velocity block of
``Tracks.covariances``, ``k`` = ``velocity_sigmas``; plus ``Obstacles.unknown_speed`` for a LiDAR
point no track explains, whose motion one scan cannot show) and ``c = -d . J u`` the robot's closing
speed under the decision ``u``, two bounds apply and the row keeps the tighter (both are of the
form ``d . J u >= g``, so they merge into one row with ``g = max(g_cbf, g_brake)``; no extra row):

1. robust CBF: ``w`` replaced by its worst case over the cycle, ``c_p + a_p dt``:
   ``d . J u >= c_p + a_p dt - alpha h / (2 ||p - o||)``;
2. time to brake: the robot holds ``u`` for one control period ``dt``, then brakes at
   ``a = brake_decel_fraction * max_accel`` along ``d``; meanwhile the participant closes at
   ``c_p`` accelerating at ``a_p`` toward it. Over ``tau = dt + c / a`` the gap
   ``gap = ||p - o|| - R`` must cover the robot's travel ``c dt + c^2 / (2 a)`` and the
   participant's ``c_p tau + a_p tau^2 / 2``:

       A c^2 + B c + C <= 0,  A = (1 + a_p / a) / (2 a),  B = dt + (c_p + a_p dt) / a,
       C = c_p dt + a_p dt^2 / 2 - gap,

   so ``c <= c_max`` with ``c_max`` the larger root (``A > 0``); where there is no root or it is
   negative, ``c_max = 0`` (the robot must not close in at all: a contact then happens with the
   robot not moving toward the person, which is not robot-at-fault). The row is
   ``d . J u >= -max(c_max, 0)``. It is recursively feasible: if ``c`` held last cycle and the
   participant stayed within its bounds, ``c - a dt`` (braking) satisfies the new bound (the
   robot's remaining travel is ``c^2 / (2 a) - a dt^2 / 2``, the participant's horizon
   ``tau - dt``), and the acceleration polygon contains it for ``brake_decel_fraction <=
   cos(pi / 16)``. Static segments and props use ``c_p = 0``, ``a_p = 0``: the robot can always
   stop short of a wall.

Far away both bounds are slack (``c_max`` grows like ``sqrt(gap)``), so the robot is only
slowed where a worst-case participant could reach it before it can stop.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

_COINCIDENT = 1e-9  # [m]


@dataclass(frozen=True)
class Obstacles:
    """Discs a barrier is built for (planning frame)."""

    centres: np.ndarray  # (B, 2) [m]
    velocities: np.ndarray  # (B, 2) [m/s]
    radii: np.ndarray  # (B,) [m]
    labels: tuple[str, ...]  # (B,) "track:<id>", "segment:<k>", "disc:<k>", "scan:<k>"
    accel: np.ndarray | None = None  # (B,) [m/s^2] acceleration bound (None: 0, static)
    velocity_cov: np.ndarray | None = None  # (B, 2, 2) [m^2/s^2] velocity covariance (None: 0)
    unknown_speed: np.ndarray | None = None  # (B,) [m/s] closing speed it may have unseen (None: 0)

    @staticmethod
    def empty() -> "Obstacles":
        return Obstacles(np.zeros((0, 2)), np.zeros((0, 2)), np.zeros(0), ())

    def accel_or_zero(self) -> np.ndarray:
        return np.zeros(self.count) if self.accel is None else self.accel

    def cov_or_zero(self) -> np.ndarray:
        return np.zeros((self.count, 2, 2)) if self.velocity_cov is None else self.velocity_cov

    def unknown_or_zero(self) -> np.ndarray:
        return np.zeros(self.count) if self.unknown_speed is None else self.unknown_speed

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
    G_contact: np.ndarray | None = None  # (B, 2) ``G`` toward where the obstacle will be at contact


def closest_points_on_segments(p: np.ndarray, segments: np.ndarray) -> np.ndarray:
    """(S, 2) [m] the point of each segment (S, 2, 2) [m] closest to the point ``p`` (2,) [m]."""
    a, b = segments[:, 0], segments[:, 1]
    e = b - a
    ee = np.einsum("ij,ij->i", e, e)
    t = np.einsum("ij,ij->i", p[None] - a, e) / np.where(ee > 0, ee, 1.0)
    t = np.clip(np.where(ee > 0, t, 0.0), 0.0, 1.0)
    return a + t[:, None] * e


def row_norms(v: np.ndarray) -> np.ndarray:
    """(B,) row norms of ``v`` (B, 2): ``np.linalg.norm(v, axis=1)``, bit for bit, without its overhead."""
    return np.sqrt(v[:, 0] ** 2 + v[:, 1] ** 2)


@functools.lru_cache(maxsize=64)
def _static_labels(segments: int, discs: int) -> tuple[str, ...]:
    return tuple(f"segment:{k}" for k in range(segments)) + tuple(f"disc:{k}" for k in range(discs))


def _nearest(gaps: np.ndarray, keep: np.ndarray, cap: int) -> np.ndarray:
    """Indices of the ``cap`` smallest gaps among ``keep`` (stable, so ties keep input order)."""
    idx = keep.nonzero()[0]
    if len(idx) > cap:
        idx = idx[np.argsort(gaps[idx], kind="stable")[:cap]]
    return np.sort(idx)


def select_participants(p: np.ndarray, positions: np.ndarray, velocities: np.ndarray, radii: np.ndarray,
                        ids: np.ndarray, r_ref: float, max_range: float, cap: int,
                        accel: np.ndarray | None = None, velocity_cov: np.ndarray | None = None) -> Obstacles:
    """The tracked participants (N, 2) [m], (N, 2) [m/s], (N,) [m] within ``max_range`` of gap.

    ``p`` (2,) [m] is the reference point, ``r_ref`` [m] its radius; at most ``cap`` nearest.
    ``accel`` (N,) [m/s^2] and ``velocity_cov`` (N, 2, 2) [m^2/s^2] are carried for the robust rows.
    """
    if len(radii) == 0 or cap == 0:
        return Obstacles.empty()
    gaps = row_norms(positions - p[None]) - radii - r_ref
    idx = _nearest(gaps, gaps <= max_range, cap)
    return Obstacles(positions[idx], velocities[idx], radii[idx], tuple(f"track:{int(ids[i])}" for i in idx),
                     None if accel is None else accel[idx], None if velocity_cov is None else velocity_cov[idx])


def select_static(p: np.ndarray, segments: np.ndarray, discs: np.ndarray, r_ref: float, max_range: float,
                  cap: int, closest: np.ndarray | None = None) -> Obstacles:
    """Static segments (S, 2, 2) [m] (closest points) and disc props (D, 3) [m] near ``p`` (2,) [m].

    ``closest`` (S, 2) [m]: ``closest_points_on_segments(p, segments)`` where already computed."""
    if cap == 0:
        return Obstacles.empty()
    if len(segments):
        closest = closest_points_on_segments(p, segments) if closest is None else closest
    if len(segments) and len(discs):
        c = np.concatenate([closest, discs[:, :2]])
        r = np.concatenate([np.zeros(len(segments)), discs[:, 2]])
    elif len(segments):
        c, r = closest, np.zeros(len(segments))
    elif len(discs):
        c, r = discs[:, :2], discs[:, 2]
    else:
        return Obstacles.empty()
    labels = _static_labels(len(segments), len(discs))
    gaps = row_norms(c - p[None]) - r - r_ref
    idx = _nearest(gaps, gaps <= max_range, cap)
    return Obstacles(c[idx], np.zeros((len(idx), 2)), r[idx], tuple(labels[i] for i in idx))


def _surface_distance(points: np.ndarray, segments: np.ndarray, discs: np.ndarray) -> np.ndarray:
    """(P,) [m] distance of each point (P, 2) to the nearest segment (S, 2, 2) or disc (D, 3) surface."""
    best = np.full(len(points), np.inf)
    if len(points) == 0:
        return best
    # x and y as separate (P, 1) / (S,) arrays: the filter runs this every cycle on a few hundred
    # returns, where numpy's cost is per call, and strided (..., 0) views double the calls
    px, py = points[:, 0:1], points[:, 1:2]
    if len(segments):
        ax, ay = segments[:, 0, 0], segments[:, 0, 1]
        ex, ey = segments[:, 1, 0] - ax, segments[:, 1, 1] - ay
        ee = ex**2 + ey**2
        rx, ry = px - ax, py - ay
        t = np.clip((rx * ex + ry * ey) / np.where(ee > 0, ee, 1.0), 0.0, 1.0)
        best = np.hypot(rx - t * ex, ry - t * ey).min(axis=1)
    if len(discs):
        best = np.minimum(best, np.abs(np.hypot(px - discs[:, 0], py - discs[:, 1]) - discs[:, 2]).min(axis=1))
    return best


def unexplained_returns(p: np.ndarray, points: np.ndarray, segments: np.ndarray, discs: np.ndarray,
                        track_positions: np.ndarray, track_radii: np.ndarray, r_ref: float, max_range: float,
                        explained: float, closest: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(points (U, 2) [m], gaps (U,) [m]): the LiDAR returns (P, 2) within ``max_range`` (gap to the
    robot's barrier radius) that neither a static surface nor a tracked participant's disc explains
    (none of them within ``explained`` [m]). ``closest`` as in ``select_static``."""
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    gaps = np.hypot(pts[:, 0] - p[0], pts[:, 1] - p[1]) - r_ref  # hypot: far less overhead than norm
    near = gaps <= max_range  # False for NaN too
    pts, gaps = pts[near], gaps[near]  # the distance tests below only for the few nearby returns
    if len(pts) == 0:
        return pts, gaps
    # a surface farther than this from p explains no nearby return (triangle inequality; the 1e-6
    # keeps rounding out of it): in a corridor most walls are, and the test is per point and surface
    reach = r_ref + max_range + explained + 1e-6
    if len(segments):
        closest = closest_points_on_segments(p, segments) if closest is None else closest
        segments = segments[row_norms(closest - p) <= reach]
    if len(discs):
        discs = discs[row_norms(discs[:, :2] - p) - discs[:, 2] <= reach]
    keep = ~(_surface_distance(pts, segments, discs) <= explained)
    left = keep.nonzero()[0]  # the tracks are tested on what no surface explains
    if len(track_radii) and len(left):
        q = pts[left]
        to_tracks = np.hypot(q[:, 0:1] - track_positions[:, 0], q[:, 1:2] - track_positions[:, 1]) - track_radii
        keep[left] = ~(to_tracks <= explained).any(axis=1)
    return pts[keep], gaps[keep]


def scan_closing_speeds(p: np.ndarray, points: np.ndarray, previous: np.ndarray, dt: float) -> np.ndarray:
    """(U,) [m/s] closing speed toward ``p`` of each unexplained return, from the previous scan's.

    Each point's displacement from its nearest previous unexplained return (both in the current
    frame), over ``dt`` [s], along the direction to ``p``; 0 where it moves away or there is no
    previous point. The nearest neighbour underestimates a displacement (it may pair two different
    surface samples), so the estimate can only be trusted to raise a bound, never to lower one.
    """
    if len(points) == 0 or len(previous) == 0 or not dt > 0:
        return np.zeros(len(points))
    dx, dy = points[:, 0:1] - previous[:, 0], points[:, 1:2] - previous[:, 1]  # (U, Q): no (U, Q, 2) temporaries
    nearest = np.argmin(dx**2 + dy**2, axis=1)
    step = points - previous[nearest]
    to_p = p - points
    norm = np.maximum(np.hypot(to_p[:, 0], to_p[:, 1]), 1e-9)
    return np.maximum((step * to_p).sum(axis=1) / norm / dt, 0.0)


def pick_scan(pts: np.ndarray, gaps: np.ndarray, cap: int, accel: float, separation: float, speed: float = 0.0,
              closing: np.ndarray | None = None) -> Obstacles:
    """Unexplained returns (``unexplained_returns``) as point obstacles: nearest first, at most
    ``cap``, each at least ``separation`` [m] from those already taken; radius 0, velocity 0 with
    an unknown closing speed of ``speed`` [m/s] or the point's ``closing`` (U,) [m/s] estimate
    where that is larger, and the acceleration bound ``accel`` [m/s^2], both in the
    time-to-brake bound."""
    if cap == 0 or len(pts) == 0:
        return Obstacles.empty()
    order = np.argsort(gaps, kind="stable")
    cand = pts[order]
    alive = np.ones(len(order), bool)
    chosen: list[int] = []
    while len(chosen) < cap and alive.any():  # nearest first; drop what is too close to the pick
        k = int(np.argmax(alive))
        chosen.append(int(order[k]))
        alive &= np.hypot(cand[:, 0] - cand[k, 0], cand[:, 1] - cand[k, 1]) >= separation
    n = len(chosen)
    unknown = np.full(n, speed) if closing is None else np.maximum(speed, closing[chosen])
    return Obstacles(pts[chosen].reshape(n, 2), np.zeros((n, 2)), np.zeros(n), tuple(f"scan:{k}" for k in range(n)),
                     np.full(n, accel), np.zeros((n, 2, 2)), unknown)


def select_scan(p: np.ndarray, points: np.ndarray, segments: np.ndarray, discs: np.ndarray,
                track_positions: np.ndarray, track_radii: np.ndarray, r_ref: float, max_range: float, cap: int,
                explained: float, accel: float, separation: float, speed: float = 0.0) -> Obstacles:
    """LiDAR points (P, 2) [m] that neither the map nor a track explains, as point obstacles.

    A point within ``explained`` [m] of a static surface or of a tracked participant's disc is
    covered by that barrier already; the others are someone the tracker has not confirmed (a
    person just out of occlusion, two people merged into one cluster). Nearest first, at most
    ``cap``, each at least ``separation`` [m] from those already taken; radius 0, velocity 0 with
    an unknown closing speed up to ``speed`` [m/s] (a single scan says nothing of its motion:
    it may be someone walking at the robot) and the acceleration bound ``accel`` [m/s^2], both
    in the time-to-brake bound.
    """
    if cap == 0 or len(points) == 0:
        return Obstacles.empty()
    pts, gaps = unexplained_returns(p, points, segments, discs, track_positions, track_radii, r_ref, max_range,
                                    explained)
    return pick_scan(pts, gaps, cap, accel, separation, speed)


def concat(*parts: Obstacles) -> Obstacles:
    """The obstacles of ``parts`` in order."""
    parts = tuple(p for p in parts if p.count)
    if not parts:
        return Obstacles.empty()
    robust = any(p.accel is not None or p.velocity_cov is not None for p in parts)
    unknown = any(p.unknown_speed is not None for p in parts)
    return Obstacles(np.concatenate([p.centres for p in parts]), np.concatenate([p.velocities for p in parts]),
                     np.concatenate([p.radii for p in parts]), sum((p.labels for p in parts), ()),
                     np.concatenate([p.accel_or_zero() for p in parts]) if robust else None,
                     np.concatenate([p.cov_or_zero() for p in parts]) if robust else None,
                     np.concatenate([p.unknown_or_zero() for p in parts]) if unknown else None)


def brake_bound(gap: np.ndarray, closing: np.ndarray, accel: np.ndarray, dt: float, decel: float) -> np.ndarray:
    """(B,) [m/s] largest robot closing speed from which it can still stop short of contact.

    Args:
        gap: (B,) [m] distance minus radii and margin.
        closing: (B,) [m/s] worst-case closing speed of the obstacle now (``c_p``).
        accel: (B,) [m/s^2] obstacle acceleration bound (``a_p``).
        dt: [s] control period (the command is held that long before braking).
        decel: [m/s^2] robot deceleration counted on (> 0).
    """
    A = (1.0 + accel / decel) / (2.0 * decel)
    B = dt + (closing + accel * dt) / decel
    C = closing * dt + 0.5 * accel * dt * dt - gap
    disc = B * B - 4.0 * A * C
    root = (-B + np.sqrt(np.maximum(disc, 0.0))) / (2.0 * A)
    return np.where(disc >= 0.0, np.maximum(root, 0.0), 0.0)


def barrier_rows(p: np.ndarray, J: np.ndarray, obstacles: Obstacles, r_ref: float, margin: float,
                 alpha: float, dt: float = 0.0, decel: float = 0.0, velocity_sigmas: float = 0.0,
                 robust_cbf: bool = False, contact_horizon: float = 0.0,
                 credit_opening: bool = False) -> BarrierRows:
    """Normalised barrier rows for reference point ``p`` (2,) [m] with velocity ``J u`` (J (2, 2)).

    Args:
        p: (2,) [m] reference point (robot centre or look-ahead point), planning frame.
        J: (2, 2) maps the decision ``u`` to the reference point's velocity [m/s].
        obstacles: discs to keep clear of (``accel`` / ``velocity_cov`` for the robust terms).
        r_ref: [m] radius around ``p`` that must stay clear (robot radius, + look-ahead).
        margin: [m] added to the sum of radii.
        alpha: [1/s] class-K gain.
        dt: [s] control period (robust CBF and time-to-brake terms; 0 with ``decel`` 0: plain rows).
        decel: [m/s^2] robot deceleration for the time-to-brake bound (0: no time-to-brake bound).
        velocity_sigmas: how many standard deviations of the tracked velocity count as worst case.
        robust_cbf: also put the worst-case closing speed into the CBF row (bound 1), not only into
            the time-to-brake bound (bound 2).
        contact_horizon: [s] longest look-ahead of ``G_contact`` (0: ``G_contact`` is ``G``).
        credit_opening: the time-to-brake bound credits an obstacle walking away with its opening
            speed (False: it may stop at once, faster than its acceleration bound: walkers stop by
            bumping into something, which the bound on their acceleration does not cover).

    ``G_contact`` is the row's direction taken from where the obstacle will be when it reaches
    the robot: its centre moved on by its tracked velocity for the time it needs to close the gap
    at its tracked closing speed (at most ``contact_horizon``; 0 for an obstacle not closing in).
    Someone overtaking from behind is "behind" now, "ahead" at contact: moving on counts as
    retreat under ``G`` and as closing in under ``G_contact`` (``CbfQpFilter._release_qp``).
    """
    diff, dist, R, ok, scale, grad, tracked = _geometry(p, obstacles, r_ref, margin)
    h = dist**2 - R**2
    G = grad @ J
    accel = obstacles.accel_or_zero()
    closing = tracked
    if obstacles.velocity_cov is not None and velocity_sigmas > 0.0:
        var = np.einsum("ij,ijk,ik->i", grad, obstacles.velocity_cov, grad)
        closing = tracked + velocity_sigmas * np.sqrt(np.maximum(var, 0.0))
    if obstacles.unknown_speed is not None:
        closing = closing + obstacles.unknown_speed
    g = (closing + accel * dt if robust_cbf else tracked) - alpha * h / scale
    if decel > 0.0:
        c_max = brake_bound(dist - R, closing if credit_opening else np.maximum(closing, 0.0), accel, dt, decel)
        g = np.where(ok, np.maximum(g, -c_max), g)
    G_contact = contact_rows(p, J, obstacles, r_ref, margin, contact_horizon) if contact_horizon > 0.0 else G
    return BarrierRows(G, g, h, dist, obstacles.labels, G_contact)


def _geometry(p: np.ndarray, obstacles: Obstacles, r_ref: float, margin: float) -> tuple[np.ndarray, ...]:
    """``diff`` (B, 2) [m] from each obstacle to ``p``, ``dist`` (B,) [m], ``R`` (B,) [m] radii plus
    margin, ``ok`` (B,) not coincident, ``scale`` (B,) the row normaliser, ``grad`` (B, 2) unit
    vector obstacle -> p (0 where coincident), ``tracked`` (B,) [m/s] the obstacle's speed toward p."""
    diff = p[None] - obstacles.centres
    dist = row_norms(diff)
    R = r_ref + obstacles.radii + margin
    ok = dist >= _COINCIDENT
    scale = np.where(ok, 2.0 * dist, 1.0)
    grad = np.where(ok[:, None], diff, 0.0) * (2.0 / scale)[:, None]
    tracked = np.einsum("ij,ij->i", grad, obstacles.velocities)
    return diff, dist, R, ok, scale, grad, tracked


def contact_rows(p: np.ndarray, J: np.ndarray, obstacles: Obstacles, r_ref: float, margin: float,
                 contact_horizon: float) -> np.ndarray:
    """(B, 2) ``BarrierRows.G_contact`` (``barrier_rows``): each row's direction from where its
    obstacle will be when it reaches ``p`` (moved on by its velocity for the time it needs to close
    the gap at its tracked closing speed, at most ``contact_horizon`` [s]). Only the exact soft
    stage's release priority reads it, so the filter computes it on demand."""
    diff, dist, R, _, _, grad, tracked = _geometry(p, obstacles, r_ref, margin)
    gap = dist - R
    tau = np.where((tracked > 0.0) & (gap > 0.0), np.minimum(gap / np.maximum(tracked, 1e-9), contact_horizon), 0.0)
    if not (tau > 0.0).any():
        return grad @ J
    ahead = diff - tau[:, None] * obstacles.velocities
    far = row_norms(ahead)
    unit = np.where((far >= _COINCIDENT)[:, None], ahead / np.maximum(far, _COINCIDENT)[:, None], grad)
    return np.where((tau > 0.0)[:, None], unit, grad) @ J
