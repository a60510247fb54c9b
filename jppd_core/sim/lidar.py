"""Analytic 2D ray casting: the simulated planar LiDAR and line-of-sight tests (world frame).

Shapes are circles (participants, disc props) and zero-thickness segments (walls, polygon
edges). Everything is vectorised over beams x shapes; the first hit along a ray wins, so
occlusion needs no extra step.

Randomness (``simulate_scan``): every scan draws exactly ``B`` standard normals (range noise)
and then ``B`` uniforms (dropout), whatever the beams hit, so the state of the sensor's stream
after a scan does not depend on the world: removing a participant shifts no later draw
(EVALUATION.md, counterfactual twin).
"""

from __future__ import annotations

import numpy as np

from jppd_core import config

_PARALLEL_EPS = 1e-12  # |d x e| below this: ray and segment are parallel (no hit)


def _as_discs(discs: np.ndarray | None) -> np.ndarray:
    return np.zeros((0, 3)) if discs is None else np.asarray(discs, dtype=np.float64).reshape(-1, 3)


def _as_segments(segments: np.ndarray | None) -> np.ndarray:
    return np.zeros((0, 2, 2)) if segments is None else np.asarray(segments, dtype=np.float64).reshape(-1, 2, 2)


def cast_rays(
    origin: np.ndarray,
    angles: np.ndarray,
    range_max: float,
    discs: np.ndarray | None,
    segments: np.ndarray | None,
) -> np.ndarray:
    """Distance along each ray to the first disc or segment it hits.

    Args:
        origin: (2,) [m] ray origin, world frame.
        angles: (B,) [rad] ray directions, world frame.
        range_max: [m] hits farther than this are reported as ``inf``.
        discs: (C, 3) [m] centre x, y and radius; ``None`` or empty for none. A disc that
            contains the origin is hit at range 0 (so ``simulate_scan`` drops it below
            ``range_min``): do not pass the sensor's own body.
        segments: (S, 2, 2) [m] segment end points; ``None`` or empty for none. Rays parallel
            to a segment do not hit it.

    Returns:
        (B,) [m] range of the first hit, ``inf`` where nothing is hit within ``range_max``.
    """
    o = np.asarray(origin, dtype=np.float64).reshape(2)
    a = np.asarray(angles, dtype=np.float64).reshape(-1)
    d = np.stack([np.cos(a), np.sin(a)], axis=-1)  # (B, 2) unit directions
    best = np.full(a.shape[0], np.inf)

    dc = _as_discs(discs)
    if len(dc):
        m = o - dc[:, :2]  # (C, 2) centre -> origin
        c = np.einsum("ij,ij->i", m, m) - dc[:, 2] ** 2  # (C,) < 0: origin inside
        b = d @ m.T  # (B, C) projection of m on the ray
        disc_ = b * b - c
        hit = disc_ >= 0.0
        with np.errstate(invalid="ignore"):
            t = -b - np.sqrt(np.where(hit, disc_, 0.0))  # entry point
        t = np.where(c < 0.0, 0.0, t)
        t = np.where(hit & (t >= 0.0), t, np.inf)
        best = np.minimum(best, t.min(axis=1))

    sg = _as_segments(segments)
    if len(sg):
        p, e = sg[:, 0], sg[:, 1] - sg[:, 0]  # (S, 2)
        w = p - o  # (S, 2) origin -> segment start
        # (S, B): beams along the fast axis (the same operations per element as (B, S)).
        dx, dy = np.ascontiguousarray(d[:, 0]), np.ascontiguousarray(d[:, 1])
        ex, ey, wx, wy = e[:, 0, None], e[:, 1, None], w[:, 0, None], w[:, 1, None]
        denom = dx * ey - dy * ex  # d x e
        w_x_e = wx * ey - wy * ex  # (S, 1)
        w_x_d = wx * dy - wy * dx
        ok = np.abs(denom) > _PARALLEL_EPS
        safe = np.where(ok, denom, 1.0)
        t = w_x_e / safe
        u = w_x_d / safe
        t = np.where(ok & (t >= 0.0) & (u >= 0.0) & (u <= 1.0), t, np.inf)
        best = np.minimum(best, t.min(axis=0))

    return np.where(best <= range_max, best, np.inf)


def beam_angles(lidar: config.Lidar) -> np.ndarray:
    """(B,) [rad] beam directions in the sensor frame, centred on its x-axis (the heading).

    A full circle (``fov_deg`` 360) has ``B`` evenly spaced beams from -pi (no duplicate at +pi,
    a beam at 0 when ``B`` is even); a partial field of view spans [-fov/2, +fov/2] inclusive.
    """
    fov = np.deg2rad(lidar.fov_deg)
    if lidar.fov_deg >= 360.0:
        return -np.pi + 2.0 * np.pi * np.arange(lidar.beams) / lidar.beams
    return np.linspace(-fov / 2.0, fov / 2.0, lidar.beams)


def simulate_scan(
    origin: np.ndarray,
    heading: float,
    lidar: config.Lidar,
    discs: np.ndarray | None,
    segments: np.ndarray | None,
    rng: np.random.Generator,
) -> tuple[np.ndarray, np.ndarray]:
    """One noisy LiDAR scan from ``origin`` looking along ``heading``.

    The caller excludes the robot's own disc from ``discs`` (it would hide everything at range 0).
    Noise: ``range + N(0, noise_std)``; then a beam is dropped (``inf``) with probability
    ``dropout``; noisy returns below ``range_min`` or above ``range_max`` become ``inf``.

    Args:
        origin: (2,) [m] sensor position, world frame.
        heading: [rad] sensor x-axis in the world frame.
        lidar: beams, range limits, field of view, noise and dropout.
        discs: (C, 3) [m] participants and disc props (centre x, y, radius), world frame.
        segments: (S, 2, 2) [m] walls and polygon edges, world frame.
        rng: the sensor's own stream; each call draws B normals then B uniforms.

    Returns:
        angles (B,) [rad] in the sensor frame and ranges (B,) [m] (``inf``: no return).
    """
    angles = beam_angles(lidar)
    true = cast_rays(origin, angles + heading, lidar.range_max, discs, segments)
    b = angles.shape[0]
    noise = rng.standard_normal(b)  # drawn for every beam, hit or not
    drop = rng.random(b) < lidar.dropout  # drawn for every beam, hit or not
    ranges = true + lidar.noise_std * noise
    ranges[drop] = np.inf
    with np.errstate(invalid="ignore"):
        ranges[(ranges < lidar.range_min) | (ranges > lidar.range_max)] = np.inf
    return angles, ranges


def visible(
    observer: np.ndarray,
    targets: np.ndarray,
    target_radii: np.ndarray,
    segments: np.ndarray | None,
    discs: np.ndarray | None = None,
) -> np.ndarray:
    """Whether each target is in line of sight of ``observer``, blocked by static shapes only.

    A target counts as visible when the sight line to any of three points on it is clear: its
    centre and the two rim points perpendicular to the line of sight (its left and right edges as
    seen from the observer), so a participant half out from behind a corner is seen. Other
    participants never block. Field of view and range are the caller's business.

    Args:
        observer: (2,) [m] eye position, world frame.
        targets: (N, 2) [m] target centres.
        target_radii: (N,) [m] target radii.
        segments: (S, 2, 2) [m] walls and polygon edges; a sight line touching one is blocked.
            Sight lines collinear with a segment pass.
        discs: (D, 3) [m] static disc props; blocked when the sight line comes within the
            radius of the centre (a disc containing the observer blocks everything).

    Returns:
        (N,) bool.
    """
    q = np.asarray(targets, dtype=np.float64).reshape(-1, 2)
    o = np.broadcast_to(np.asarray(observer, dtype=np.float64).reshape(1, 2), q.shape)
    return visible_pairs(o, q, target_radii, segments, discs)


def visible_pairs(
    observers: np.ndarray,
    targets: np.ndarray,
    target_radii: np.ndarray,
    segments: np.ndarray | None,
    discs: np.ndarray | None = None,
) -> np.ndarray:
    """``visible`` for P (observer, target) pairs at once, each pair with its own observer.

    Args:
        observers: (P, 2) [m] eye positions, world frame.
        targets: (P, 2) [m] target centres; target_radii: (P,) [m].
        segments, discs: as in ``visible``.

    Returns:
        (P,) bool, element for element what ``visible(observers[p], targets[p:p+1], ...)`` gives.
    """
    q = np.asarray(targets, dtype=np.float64).reshape(-1, 2)
    o = np.asarray(observers, dtype=np.float64).reshape(-1, 2)
    r = np.asarray(target_radii, dtype=np.float64).reshape(-1)
    n = q.shape[0]
    if n == 0:
        return np.zeros(0, dtype=bool)
    terms = _sight_terms(_as_segments(segments), _as_discs(discs))
    # The centre line first: a target whose centre is in sight is visible whatever its rims
    # give, so only the others test their two rim points (the same arithmetic per sight line).
    out = _sight_clear(o, q - o, terms)
    rest = np.flatnonzero(~out)
    if len(rest):
        o, q, r = o[rest], q[rest], r[rest]
        los = q - o
        dist = np.linalg.norm(los, axis=1)
        perp = np.stack([-los[:, 1], los[:, 0]], axis=1) / np.maximum(dist, 1e-12)[:, None]
        rims = np.concatenate([q + r[:, None] * perp, q - r[:, None] * perp])  # (2R, 2)
        oo = np.concatenate([o, o])
        clear = _sight_clear(oo, rims - oo, terms)
        out[rest] = clear[: len(rest)] | clear[len(rest):]
    return out


_SIGHT_TERMS: tuple = (None, None)  # (key bytes, terms) of the last static geometry, set in one assignment


def _sight_terms(sg: np.ndarray, dc: np.ndarray) -> tuple:
    """The static shapes' columns for ``_sight_clear``: segments' start points and vectors to the
    ends (S, 1), discs' centres, radii and squared radii (D, 1). Computed once per geometry (the
    world passes the same walls and props every cycle) and returned read-only: a cached value is
    exactly what a fresh one would be."""
    global _SIGHT_TERMS
    key = sg.tobytes() + dc.tobytes() + bytes(str((sg.shape, dc.shape)), "ascii")
    cached = _SIGHT_TERMS
    if cached[0] == key:
        return cached[1]
    px, py = sg[:, 0, 0, None], sg[:, 0, 1, None]  # (S, 1)
    ex, ey = sg[:, 1, 0, None] - px, sg[:, 1, 1, None] - py
    cx, cy, cr = dc[:, 0, None], dc[:, 1, None], dc[:, 2, None]  # (D, 1)
    arrays = tuple(np.array(a) for a in (px, py, ex, ey, cx, cy, cr, cr ** 2))
    for a in arrays:
        a.flags.writeable = False
    terms = (len(sg), len(dc), *arrays)
    _SIGHT_TERMS = (key, terms)
    return terms


def _sight_clear(o: np.ndarray, v: np.ndarray, terms: tuple) -> np.ndarray:
    """(P,) bool: the sight line from ``o`` (P, 2) along ``v`` (P, 2) misses every segment and disc
    (``terms``: ``_sight_terms`` of the segments and discs).

    Arrays are (S, P) / (D, P), sight lines along the fast axis: numpy's inner loops then run
    over P instead of the few segments (the operations per element are those of ``visible``).
    """
    n_seg, n_disc, px, py, ex, ey, cx, cy, cr, cr_sq = terms
    ox, oy = np.ascontiguousarray(o[:, 0]), np.ascontiguousarray(o[:, 1])
    vx, vy = np.ascontiguousarray(v[:, 0]), np.ascontiguousarray(v[:, 1])
    clear = np.ones(o.shape[0], dtype=bool)
    if n_seg:
        wx = px - ox  # (S, P) observer -> segment start
        wy = py - oy
        denom = vx * ey - vy * ex  # v x e
        ok = np.abs(denom) > _PARALLEL_EPS
        safe = np.where(ok, denom, 1.0)
        t = (wx * ey - wy * ex) / safe  # along the sight line
        # Blocked: ok, t in [0, 1] and u in [0, 1]; u (along the segment) only for the (segment,
        # sight line) pairs that pass the first two, with the same operations per pair.
        cand = (ok & (t >= 0.0) & (t <= 1.0)).ravel().nonzero()[0]
        if len(cand):
            n_p = o.shape[0]
            line = cand % n_p
            u = (wx.ravel()[cand] * vy[line] - wy.ravel()[cand] * vx[line]) / safe.ravel()[cand]
            clear[line[(u >= 0.0) & (u <= 1.0)]] = False
    if n_disc:
        cmx = cx - ox  # (D, P)
        cmy = cy - oy
        vv = np.maximum(vx * vx + vy * vy, 1e-300)
        s = np.clip((vx * cmx + vy * cmy) / vv, 0.0, 1.0)
        dx = ox + s * vx - cx
        dy = oy + s * vy - cy
        clear &= ~(dx * dx + dy * dy < cr_sq).any(axis=0)
    return clear
