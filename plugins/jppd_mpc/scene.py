"""Fixed-size obstacle slots for the MPC parameters, and the reference repair (numpy).

Participants: the ``n`` nearest tracked participants (edge-to-edge distance) within a range, each
with its predicted future from the forecast. From a forecast with M samples each participant gets
its ``samples`` highest-weighted samples (ties by sample index), each a slot of its own, so a
multimodal forecast constrains the robot against every kept mode, not against their mean.
Unfilled slots are masked out (and parked far away).

Static geometry: every wall segment, polygon edge and disc prop is a convex *capsule* (a segment
``a``-``b`` grown by ``rho``; a disc is ``a = b`` = centre, ``rho`` = radius). The nearest ones
fill the static slots; the MPC keeps the exact distance to each (non-convex in the plan, C1
outside the capsule).

Reference repair: the straight line to the goal may run through a prop; its points are moved out
of the grown static geometry so the tracking cost does not hold the robot against the prop.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from jppd_core.types import Forecast, StaticMap, Tracks

FAR = 1.0e3  # [m] where masked slots are parked (their constraints are also multiplied by 0)


@dataclass(frozen=True)
class ParticipantSlots:
    """Predicted participant futures packed into ``n`` slots."""

    centres: np.ndarray  # (n, K, 2) [m] predicted positions at (k + 1) dt
    radii: np.ndarray  # (n,) [m] participant radius
    mask: np.ndarray  # (n,) 1.0 for a used slot, 0.0 otherwise
    positions: np.ndarray  # (n, 2) [m] current positions
    velocities: np.ndarray  # (n, 2) [m/s] current velocities
    track_rows: np.ndarray  # (n,) int, row in ``tracks`` (-1 for unused)
    dropped: int = 0  # participants within sensing range left without a slot (the slots were full)


def forecast_for(tracks: Tracks, forecast: Forecast | None, steps: int, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """(M, N, steps, 2) futures of every track row and (M,) weights.

    Rows missing from the forecast (or non-finite), or no forecast at all, fall back to constant
    velocity; a forecast shorter than ``steps`` is extended with its last step's velocity.
    """
    t = dt * np.arange(1, steps + 1)
    cv = tracks.positions[:, None, :] + tracks.velocities[:, None, :] * t[None, :, None]  # (N, K, 2)
    if forecast is None or forecast.trajectories.shape[0] == 0 or forecast.trajectories.shape[2] == 0:
        return cv[None], np.ones(1)
    traj = np.asarray(forecast.trajectories, dtype=np.float64)
    m, kf = traj.shape[0], traj.shape[2]
    out = np.repeat(cv[None], m, axis=0)
    row_of = {int(i): j for j, i in enumerate(forecast.ids.tolist())}
    for r, pid in enumerate(tracks.ids.tolist()):
        j = row_of.get(int(pid))
        if j is None or not np.all(np.isfinite(traj[:, j])):
            continue
        rows = np.concatenate([np.repeat(tracks.positions[r][None, None], m, axis=0), traj[:, j]], axis=1)
        if kf < steps:  # hold the last step's velocity
            step_v = rows[:, -1] - rows[:, -2]
            extra = rows[:, -1:] + step_v[:, None] * np.arange(1, steps - kf + 1)[None, :, None]
            rows = np.concatenate([rows, extra], axis=1)
        out[:, r] = rows[:, 1: steps + 1]
    w = np.asarray(forecast.weights, dtype=np.float64)
    if not (np.all(np.isfinite(w)) and w.sum() > 0):
        w = np.full(m, 1.0 / m)
    return out, w / w.sum()


def participant_slots(tracks: Tracks, forecast: Forecast | None, steps: int, dt: float, slots: int,
                      samples: int, robot_radius: float, sensing_range: float) -> ParticipantSlots:
    """The nearest participants' futures in ``slots`` slots (``samples`` modes each, see module doc)."""
    centres = np.full((slots, steps, 2), FAR)
    radii = np.full(slots, 0.1)
    mask = np.zeros(slots)
    pos = np.full((slots, 2), FAR)
    vel = np.zeros((slots, 2))
    rows = np.full(slots, -1, dtype=np.int64)
    if tracks.count == 0:
        return ParticipantSlots(centres, radii, mask, pos, vel, rows)
    gap = np.linalg.norm(tracks.positions, axis=1) - tracks.radii - robot_radius
    order = [int(i) for i in np.argsort(gap, kind="stable") if gap[i] <= sensing_range
             and np.all(np.isfinite(tracks.positions[i])) and np.all(np.isfinite(tracks.velocities[i]))]
    if slots == 0:
        return ParticipantSlots(centres, radii, mask, pos, vel, rows, len(order))
    futures, weights = forecast_for(tracks, forecast, steps, dt)
    modes = np.argsort(-weights, kind="stable")[: max(1, samples)]
    s = 0
    for i in order:
        for m in modes:
            if s >= slots:
                break
            centres[s] = futures[m, i]
            radii[s] = tracks.radii[i]
            mask[s] = 1.0
            pos[s] = tracks.positions[i]
            vel[s] = (futures[m, i, 0] - tracks.positions[i]) / dt
            rows[s] = i
            s += 1
    dropped = len(order) - len(set(int(r) for r in rows[:s]))
    return ParticipantSlots(centres, radii, mask, pos, vel, rows, dropped)


def _closest_on_segments(p: np.ndarray, seg: np.ndarray) -> np.ndarray:
    """(S, P, 2) closest point of each segment (S, 2, 2) to each point p (P, 2)."""
    a, b = seg[:, None, 0], seg[:, None, 1]  # (S, 1, 2)
    ab = b - a
    t = np.sum((p[None] - a) * ab, axis=-1) / np.maximum(np.sum(ab * ab, axis=-1), 1e-12)
    return a + np.clip(t, 0.0, 1.0)[..., None] * ab


@dataclass(frozen=True)
class StaticSlots:
    """The nearest convex static features as capsules: segment ``a``-``b`` grown by ``rho``."""

    a: np.ndarray  # (S, 2) [m]
    b: np.ndarray  # (S, 2) [m] (a disc: a = b = centre)
    rho: np.ndarray  # (S,) [m] 0 for walls and polygon edges, the radius of a disc
    mask: np.ndarray  # (S,) 1.0 for a used slot


def static_features(static_map: StaticMap) -> tuple[np.ndarray, np.ndarray]:
    """All convex features: (F, 2, 2) segments (walls, polygon edges, discs as a = b) and (F,) radii."""
    seg = np.asarray(static_map.all_segments(), dtype=np.float64).reshape(-1, 2, 2)
    discs = np.asarray(static_map.discs, dtype=np.float64).reshape(-1, 3)
    caps = np.concatenate([seg, np.repeat(discs[:, None, :2], 2, axis=1)])
    return caps, np.concatenate([np.zeros(len(seg)), discs[:, 2]])


def feature_distances(points: np.ndarray, caps: np.ndarray, rho: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(F, P) distances [m] from points (P, 2) to each capsule, and (F, P, 2) closest axis points."""
    if len(caps) == 0:
        return np.zeros((0, len(points))), np.zeros((0, len(points), 2))
    q = _closest_on_segments(points, caps)
    return np.linalg.norm(points[None] - q, axis=-1) - rho[:, None], q


def static_slots(static_map: StaticMap, slots: int, sensing_range: float) -> StaticSlots:
    """The ``slots`` static features nearest to the robot (at the origin) within ``sensing_range``."""
    a, b = np.full((slots, 2), 1e3), np.full((slots, 2), 1e3)
    rho, mask = np.zeros(slots), np.zeros(slots)
    caps, radii = static_features(static_map)
    if len(caps) and slots:
        dist = feature_distances(np.zeros((1, 2)), caps, radii)[0][:, 0]
        order = [int(i) for i in np.argsort(dist, kind="stable") if dist[i] <= sensing_range][:slots]
        n = len(order)
        a[:n], b[:n], rho[:n], mask[:n] = caps[order, 0], caps[order, 1], radii[order], 1.0
    return StaticSlots(a, b, rho, mask)


def _inside(points: np.ndarray, poly: np.ndarray) -> np.ndarray:
    """(P,) bool, points strictly inside a simple polygon (V, 2) (even-odd rule)."""
    x, y = points[:, 0:1], points[:, 1:2]
    x0, y0 = poly[None, :, 0], poly[None, :, 1]
    x1, y1 = np.roll(poly, -1, axis=0)[None, :, 0], np.roll(poly, -1, axis=0)[None, :, 1]
    crosses = (y0 > y) != (y1 > y)
    xi = x0 + (y - y0) * (x1 - x0) / np.where(np.abs(y1 - y0) > 1e-12, y1 - y0, 1e-12)
    return (np.sum(crosses & (x < xi), axis=1) % 2) == 1


def repair_reference(ref: np.ndarray, static_map: StaticMap, clearance: float, passes: int = 3) -> np.ndarray:
    """(K, 2) the reference points moved out of static geometry grown by ``clearance`` [m].

    The straight line to the goal may run through a prop (a parked trolley in a corridor); a
    reference inside it makes the non-convex MPC stop in front of it (a local minimum). Points
    inside a polygon go to its nearest edge first; then each point within ``clearance`` of a
    feature is pushed straight away from it, ``passes`` times (walls next to props).
    """
    out = np.array(ref, dtype=np.float64)
    for poly in static_map.polygons:
        inside = _inside(out, poly)
        if inside.any():
            edges = np.stack([poly, np.roll(poly, -1, axis=0)], axis=1)
            q = _closest_on_segments(out[inside], edges)  # (E, P, 2)
            d = np.linalg.norm(q - out[inside][None], axis=-1)
            best = q[np.argmin(d, axis=0), np.arange(q.shape[1])]
            direction = best - out[inside]
            out[inside] = best + direction / np.maximum(np.linalg.norm(direction, axis=1, keepdims=True), 1e-9) * clearance
    caps, radii = static_features(static_map)
    if len(caps) == 0:
        return out
    for _ in range(passes):
        dist, q = feature_distances(out, caps, radii)
        f = np.argmin(dist, axis=0)
        cols = np.arange(len(out))
        close = dist[f, cols] < clearance
        if not close.any():
            break
        away = out - q[f, cols]
        norm = np.linalg.norm(away, axis=1, keepdims=True)
        away = np.where(norm > 1e-9, away / np.maximum(norm, 1e-12), 0.0)
        push = (clearance - dist[f, cols])[:, None] * away
        out = np.where(close[:, None], out + push, out)
    return out
