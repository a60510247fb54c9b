"""Risk-aware selection of one robot plan among M joint samples.

    J = w_g d_goal + w_l length + w_s curvature + w_r R + w_u U + w_c C

- ``d_goal`` [m]: distance of the path's closest waypoint to the goal (the robot stops there when
  the goal is within reach, see ``hold_at_goal``); ``length`` [m]; ``curvature`` [m]:
  sum of second differences of the waypoints.
- ``R``: the risk of the candidate against participant futures. With ``risk_over: all``
  (default) these are the participant rows of *all* M samples (averaged) plus the
  constant-velocity extrapolation of every track, including those beyond the slots; with ``own``
  only the candidate's own rows (which favours the samples in which people yield).
  ``all`` scores every candidate against every sample, O(M^2) (``all_exact`` is the same);
  ``all_quantiles`` approximates that mean in O(M log M) against 2 G representatives per
  participant and step (G = ``risk_groups``; ``summarize_samples``): exact with identical
  samples and for M <= 2 G. The risk
  follows the guidance (``risk``): ``softplus`` is U_safe's pairwise clearance term plus its
  static term, with the DSPG occupancy term when its probabilities are given (``jppd``: R(DSPG));
  ``repulsion`` is the fixed APF potential of ``fixed_repulsion`` (the guidance ablations swap
  the selector's R with their guidance).
- ``U``: dispersion of the participant futures across samples near each waypoint: the trace of each
  participant's positional covariance at step k, weighted by the inverse distance from the
  waypoint to that participant's mean position.
- ``C`` [m/s]: consistency, how far the command the candidate would execute (the mean velocity of
  its first ``segment_steps`` steps) is from the robot's current velocity. Successive cycles draw
  fresh samples; without this term the selected plan, and with it the command, jumps between
  equally good samples, and every jump against the motion is a hard brake.

Candidates with a waypoint whose body overlaps static geometry are dropped; if none remains the
caller brakes and counts ``no_feasible_sample``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np


@dataclass(frozen=True)
class SelectionWeights:
    w_goal: float = 1.0
    w_length: float = 0.1
    w_curvature: float = 0.5
    w_risk: float = 1.0
    w_uncertainty: float = 0.05
    w_consistency: float = 0.0  # [1 / (m/s)]
    segment_steps: int = 5  # steps whose mean velocity is the executed command
    alpha: float = 10.0  # [1/m] softplus sharpness of the clearance cost
    delta: float = 0.15  # [m] clearance margin
    risk_over: Literal["own", "all", "all_exact", "all_quantiles"] = "all"
    risk_groups: int = 4  # ``all_quantiles``: groups G per participant and step (2 G representatives)
    risk: Literal["softplus", "repulsion"] = "softplus"
    influence: float = 1.0  # [m] range d0 of the repulsion potential


def _softplus(x: np.ndarray) -> np.ndarray:
    return np.logaddexp(0.0, x)


def _distance(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """||a - b|| over the last axis (2), broadcast; the same bits as ``np.linalg.norm(a - b, axis=-1)``
    without the (..., 2) difference array and its reduction (a few times faster)."""
    dx, dy = a[..., 0] - b[..., 0], a[..., 1] - b[..., 1]
    return np.sqrt(dx * dx + dy * dy)


def _major_axis(sxx: np.ndarray, syy: np.ndarray, sxy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Angle and variance along the major axis of 2x2 covariances given by their entries."""
    half = np.sqrt(np.maximum(0.25 * (sxx - syy) ** 2 + sxy ** 2, 0.0))
    return 0.5 * np.arctan2(2.0 * sxy, sxx - syy), np.maximum(0.5 * (sxx + syy) + half, 0.0)


def summarize_samples(p: np.ndarray, groups: int) -> tuple[np.ndarray, np.ndarray]:
    """The M samples' positions p (M, n, K, 2), per participant and step, as 2 G weighted
    representatives (2 G, n, K, 2) with weights (2 G,) summing to 1 (G = ``groups``).

    The M positions are ordered along their principal axis (the major eigenvector of their 2x2
    covariance) and cut into G groups of (nearly) equal count; each group is represented by two
    points, its mean plus and minus one standard deviation along the group's own major axis
    (which keeps the group's mean and its spread along that axis), each with half the group's
    weight. A softplus cost averaged over the representatives then approximates its mean over the
    samples (benchmarks/risk_agreement.py measures how well); identical samples give it exactly.
    Returns p itself (weights 1/M) when M <= 2 G. O(M log M) per participant and step.
    """
    m = len(p)
    if m <= 2 * groups:
        return p, np.full(m, 1.0 / m)
    c = p - p.mean(0)
    theta, _ = _major_axis((c[..., 0] ** 2).mean(0), (c[..., 1] ** 2).mean(0), (c[..., 0] * c[..., 1]).mean(0))
    t = c[..., 0] * np.cos(theta) + c[..., 1] * np.sin(theta)  # (M, n, K) coordinate along the axis
    ordered = np.take_along_axis(p, np.argsort(t, axis=0, kind="stable")[..., None], axis=0)
    start = -((-np.arange(groups) * m) // groups)  # first rank of each group: rank r is in group r G // M
    count = np.diff(np.append(start, m)).astype(float)
    size = np.repeat(count, count.astype(int))[:, None, None]
    mu = np.add.reduceat(ordered / size[..., None], start, axis=0)  # (G, n, K, 2)
    dev = ordered - np.repeat(mu, count.astype(int), axis=0)
    dx, dy = dev[..., 0], dev[..., 1]

    def group_mean(x: np.ndarray) -> np.ndarray:
        return np.add.reduceat(x / size, start, axis=0)

    angle, var = _major_axis(group_mean(dx * dx), group_mean(dy * dy), group_mean(dx * dy))
    off = np.sqrt(var)[..., None] * np.stack([np.cos(angle), np.sin(angle)], -1)
    w = count / m / 2.0
    return np.concatenate([mu + off, mu - off], 0), np.concatenate([w, w])


@dataclass
class Selection:
    index: int | None  # None: no feasible sample
    scores: np.ndarray  # (M,) J, +inf for dropped candidates
    parts: dict[str, np.ndarray]  # each (M,)


def select(robot: np.ndarray, participants: np.ndarray, valid: np.ndarray, radii: np.ndarray,
           robot_radius: float, goal: np.ndarray, static_distance: np.ndarray,
           cv_positions: np.ndarray, cv_radii: np.ndarray, weights: SelectionWeights,
           occupancy: np.ndarray | None = None, velocity: np.ndarray | None = None,
           dt: float = 0.1) -> Selection:
    """Score and pick.

    Args:
        robot: (M, K, 2) [m] candidate robot paths; participants: (M, N, K, 2) [m] the samples'
            participant rows; valid (N,) bool; radii (N,) [m]; goal (2,) [m];
        static_distance: (M, K) [m] distance of each waypoint to the nearest static surface;
        cv_positions: (C, K, 2) [m] constant-velocity extrapolation of every track; cv_radii (C,);
        occupancy: (M, K) DSPG occupancy probabilities at the waypoints, or None;
        velocity: (2,) [m/s] the robot's current velocity (same frame), for C; dt [s] the step.
    """
    m, k, _ = robot.shape
    a, delta = weights.alpha, weights.delta
    d_goal = np.linalg.norm(robot - goal, axis=-1).min(axis=1)
    path = np.concatenate([np.zeros((m, 1, 2)), robot], axis=1)
    length = np.linalg.norm(np.diff(path, axis=1), axis=-1).sum(-1)
    curvature = np.linalg.norm(np.diff(path, 2, axis=1), axis=-1).sum(-1)

    p = participants[:, valid]  # (M, n, K, 2)
    r = radii[valid]
    if weights.risk == "repulsion":
        def cost(gap: np.ndarray) -> np.ndarray:  # surface distance [m] -> APF potential
            d = np.maximum(gap, 0.05)
            return 0.5 * np.maximum(1.0 / d - 1.0 / weights.influence, 0.0) ** 2
    else:
        def cost(gap: np.ndarray) -> np.ndarray:  # surface distance [m] -> softplus clearance cost
            return _softplus(a * (delta - gap))
    over_all = weights.risk_over != "own"
    if over_all and p.shape[1]:
        if weights.risk_over == "all_quantiles":  # against 2 G representatives of the M' samples
            reps, w_rep = summarize_samples(p, weights.risk_groups)
        else:  # candidate c against the participant rows of every sample m': (M_c, M', n, K)
            reps, w_rep = p, None
        d = _distance(robot[:, None, None], reps[None])
        per = cost(d - robot_radius - r[None, None, :, None]).sum((2, 3))
        risk = per.mean(1) if w_rep is None else per @ w_rep
    elif p.shape[1]:
        d = np.linalg.norm(robot[:, None] - p, axis=-1)
        risk = cost(d - robot_radius - r[None, :, None]).sum((1, 2))
    else:
        risk = np.zeros(m)
    if over_all and len(cv_positions):
        d = _distance(robot[:, None], cv_positions[None])  # (M, C, K)
        risk = risk + cost(d - robot_radius - cv_radii[None, :, None]).sum((1, 2))
    if weights.risk == "repulsion":
        risk = risk + cost(static_distance - robot_radius).sum(-1)
    else:
        risk = risk + _softplus(a * (robot_radius + 0.5 * delta - static_distance)).sum(-1)
    if occupancy is not None:
        risk = risk + _softplus(a * (occupancy - 0.5)).sum(-1)

    if p.shape[1] and m > 1:
        mean = p.mean(0)  # (n, K, 2)
        spread = ((p - mean) ** 2).sum(-1).mean(0)  # (n, K) trace of the covariance
        dist = np.linalg.norm(robot[:, None] - mean[None], axis=-1)  # (M, n, K)
        unc = (spread[None] / np.maximum(dist, 0.1)).sum((1, 2))
    else:
        unc = np.zeros(m)

    if velocity is not None:
        n = min(weights.segment_steps, k)
        consistency = np.linalg.norm(robot[:, n - 1] / (n * dt) - velocity, axis=-1)
    else:
        consistency = np.zeros(m)

    score = (weights.w_goal * d_goal + weights.w_length * length + weights.w_curvature * curvature
             + weights.w_risk * risk + weights.w_uncertainty * unc + weights.w_consistency * consistency)
    feasible = np.all(static_distance > robot_radius, axis=1) & np.all(np.isfinite(robot), axis=(1, 2))
    score = np.where(feasible, score, np.inf)
    index = int(np.argmin(score)) if feasible.any() else None
    return Selection(index, score, {"d_goal": d_goal, "length": length, "curvature": curvature,
                                    "risk": risk, "uncertainty": unc, "consistency": consistency})


def hold_at_goal(path: np.ndarray, goal: np.ndarray, tolerance: float) -> np.ndarray:
    """The path up to its closest approach to the goal, then held there (K, 2) [m].

    Episodes end on arrival, so the training futures never show the robot stopping at its goal;
    without this a sampled path passes the goal at speed and the robot orbits it. Applied only
    when the closest waypoint is within ``tolerance`` of the goal.
    """
    d = np.linalg.norm(path - goal, axis=-1)
    k = int(np.argmin(d))
    if d[k] > tolerance or k == len(path) - 1:
        return path
    out = path.copy()
    out[k:] = goal if d[k] > 0 else path[k]
    return out


def speed_limited(paths: np.ndarray, step: float) -> np.ndarray:
    """Paths (M, K, 2) [m] from the origin with every step shortened to at most ``step`` [m].

    The paper's first waypoint is "dynamically reachable under the platform velocity limit"; a
    sample may not be (DDPM samples especially), so each step is clipped in turn.
    """
    out = np.empty_like(paths)
    prev = np.zeros(paths.shape[:1] + (2,), dtype=paths.dtype)
    for k in range(paths.shape[1]):
        d = paths[:, k] - prev
        n = np.linalg.norm(d, axis=-1, keepdims=True)
        prev = prev + d * np.minimum(1.0, step / np.maximum(n, 1e-12))
        out[:, k] = prev
    return out
