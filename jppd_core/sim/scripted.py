"""Scripted, non-reactive obstacles of the ``random_dynamic`` family: 11 parametric motions.

Everything random is drawn at reset by ``draw_scripted``; ``ScriptedObstacles.state(t)`` is then
a pure function of time (closed form, or a cumulative sum over a schedule drawn up front), so
the same seed gives bit-identical arrays and the robot cannot influence an obstacle.

**Streams.** Obstacle slot ``i`` draws its parameters from its own stream
``SeedSequence([seed, i, 0])`` and its start from ``SeedSequence([seed, i, 1])``. So the first
obstacles are the same whatever ``count`` is (a longer list only appends), and resampling a start
away from the keep-clear discs shifts none of that obstacle's other parameters. A
``group_motion`` slot leads a group that also fills the next ``k - 1`` slots (their own streams
are unused); a group cut off by ``count`` keeps its full layout, so truncation moves nobody.

**Staying inside.** Each motion is defined in the unbounded plane and folded into the region
by mirror reflection per axis (``x -> lo + L - |((x - lo) mod 2L) - L|``), which keeps every speed
exactly and flips the velocity component at the wall. The folded point is the disc centre,
bounded by the region shrunk by the radius, so the whole disc stays inside. A group folds its
reference point into the box where every member fits, so the formation stays rigid. For
``t < 0`` (the warm-up before the episode) every obstacle moves straight at its ``t = 0+``
velocity.

**Speeds** stay in the configured band ``[v_lo, v_hi]`` (default 0.1 - 0.6 m/s) at all times,
except ``stop_and_go`` (0 while stopped). Nothing exceeds ``v_hi``.

Pattern parameters (drawn uniformly in these ranges; speeds from the band):

| pattern | motion | parameters |
|---|---|---|
| linear | straight line, constant speed | heading, speed |
| curved | constant-curvature arc, constant speed | turn radius 3 - 8 m, turn direction |
| circular | circle, constant speed | radius 0.75 - 2.5 m (fitted to the region), direction, phase |
| acceleration | straight, speed ramps up then holds | 0.03 - 0.15 m/s^2, from the band's lower quarter to its upper quarter |
| deceleration | straight, speed ramps down then holds | as acceleration, reversed |
| zigzag | legs alternating +/- a half angle about the heading | half angle 30 - 60 deg, leg 1.5 - 4 s |
| sinusoidal | forward speed plus a lateral sine | peak heading deviation 20 - 45 deg, period 2 - 6 s |
| spiral | Archimedean spiral out from r_in to r_out and back, constant speed | r_in 0.3 - 0.8 m, r_out r_in + 1 - 3 m, radial speed 10 - 30 % of the speed |
| random_walk | legs of constant velocity, turn at each knot | leg 1 - 4 s, turn -90 - 90 deg |
| stop_and_go | straight, moving and stopped phases | moving 2 - 6 s, stopped 0.5 - 3 s |
| group_motion | 2 - 3 obstacles abreast, one linear or curved motion, fixed world-frame offsets | gap 0.1 - 0.4 m edge to edge |

Patterns are drawn uniformly per slot; since a group fills 2 - 3 slots, with all 11 patterns
about a fifth of the obstacles move in groups.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields
from typing import Any, Sequence

import numpy as np

from jppd_core import config

CURVED_TURN_RADIUS = (3.0, 8.0)  # [m]
CIRCLE_RADIUS = (0.75, 2.5)  # [m]
ACCEL = (0.03, 0.15)  # [m/s^2]
ZIGZAG_HALF_ANGLE = (math.radians(30.0), math.radians(60.0))  # [rad]
ZIGZAG_LEG = (1.5, 4.0)  # [s]
SINE_TILT = (math.radians(20.0), math.radians(45.0))  # [rad] peak deviation from the heading
SINE_PERIOD = (2.0, 6.0)  # [s]
SPIRAL_R_IN = (0.3, 0.8)  # [m]
SPIRAL_WIDTH = (1.0, 3.0)  # [m] r_out - r_in
SPIRAL_RADIAL_SHARE = (0.1, 0.3)  # radial speed / speed
WALK_LEG = (1.0, 4.0)  # [s]
WALK_TURN = (-math.pi / 2.0, math.pi / 2.0)  # [rad]
GO_PHASE = (2.0, 6.0)  # [s]
STOP_PHASE = (0.5, 3.0)  # [s]
GROUP_SIZE = (2, 3)
GROUP_GAP = (0.1, 0.4)  # [m] edge to edge
SOFT_TRIES = 200  # starts also clear of earlier obstacles' starts
HARD_TRIES = 2000  # starts clear of the keep-clear discs only


def _unit(theta: np.ndarray | float) -> np.ndarray:
    """Unit vectors (..., 2) of angles (...) [rad]."""
    theta = np.asarray(theta, dtype=np.float64)
    out = np.empty(theta.shape + (2,))
    np.cos(theta, out=out[..., 0])
    np.sin(theta, out=out[..., 1])
    return out


# ---------------------------------------------------------------------------------- motions
# Each motion class evaluates a batch of M of its kind at once: ``batch(params, t)`` maps times
# t >= 0 (T,) and parameters stacked over motions ((M,) or (M, 2) per field) to unfolded
# positions and velocities (T, M, 2). ``evaluate`` is the batch of one. Batching by class keeps
# ``state(t)`` at a handful of numpy calls whatever the obstacle count.


def _stack(motions: Sequence[Any]) -> dict[str, np.ndarray]:
    return {f.name: np.array([getattr(m, f.name) for m in motions], dtype=np.float64) for f in fields(motions[0])}


class _Batched:
    def evaluate(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Unfolded positions (T, 2) [m] and velocities (T, 2) [m/s] at times ``t`` (T,) >= 0 [s]."""
        p, v = type(self).batch(_stack([self]), np.asarray(t, dtype=np.float64).reshape(-1))
        return p[:, 0], v[:, 0]


@dataclass(frozen=True, eq=False)
class LinearMotion(_Batched):
    """Constant velocity from ``start``."""

    start: np.ndarray  # (2,) [m]
    velocity: np.ndarray  # (2,) [m/s]

    @property
    def peak_speed(self) -> float:
        return float(np.hypot(*self.velocity))

    @staticmethod
    def batch(q: dict[str, np.ndarray], t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        p = q["start"] + t[:, None, None] * q["velocity"]
        return p, np.broadcast_to(q["velocity"], p.shape).copy()


@dataclass(frozen=True, eq=False)
class ArcMotion(_Batched):
    """Constant speed and turn rate (``curved``, ``circular``); a zero turn rate is a line."""

    start: np.ndarray  # (2,) [m]
    heading: float  # [rad] at t = 0
    speed: float  # [m/s]
    turn_rate: float  # [rad/s], positive counter-clockwise

    @property
    def peak_speed(self) -> float:
        return self.speed

    @staticmethod
    def batch(q: dict[str, np.ndarray], t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        h0, w, sp = q["heading"], q["turn_rate"], q["speed"]
        straight = w == 0.0  # only with a zero speed band
        tt = t[:, None]
        th = h0 + w * tt  # (T, M)
        k = np.where(straight, 0.0, sp / np.where(straight, 1.0, w))
        arc = np.empty(th.shape + (2,))
        arc[..., 0] = np.sin(th) - np.sin(h0)
        arc[..., 1] = np.cos(h0) - np.cos(th)
        line = (sp * tt)[..., None] * _unit(h0)
        p = q["start"] + np.where(straight[:, None], line, k[:, None] * arc)
        return p, sp[:, None] * _unit(th)


@dataclass(frozen=True, eq=False)
class RampMotion(_Batched):
    """Straight line; speed changes at ``accel`` from ``speed_start`` to ``speed_end``, then holds."""

    start: np.ndarray  # (2,) [m]
    heading: float  # [rad]
    speed_start: float  # [m/s]
    speed_end: float  # [m/s]
    accel: float  # [m/s^2] > 0, magnitude

    @property
    def peak_speed(self) -> float:
        return max(self.speed_start, self.speed_end)

    @staticmethod
    def batch(q: dict[str, np.ndarray], t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        v0, v1, acc = q["speed_start"], q["speed_end"], q["accel"]
        a = np.copysign(acc, v1 - v0)
        t_ramp = np.abs(v1 - v0) / acc
        tt = t[:, None]
        tr = np.minimum(tt, t_ramp)
        s = v0 * tr + 0.5 * a * tr * tr + v1 * np.maximum(tt - t_ramp, 0.0)
        u = _unit(q["heading"])  # (M, 2)
        return q["start"] + s[..., None] * u, (v0 + a * tr)[..., None] * u


@dataclass(frozen=True, eq=False)
class ZigzagMotion(_Batched):
    """Constant speed, legs of ``leg_s`` alternating ``heading +/- half_angle``; the first is half long."""

    start: np.ndarray  # (2,) [m]
    heading: float  # [rad] mean direction of travel
    speed: float  # [m/s]
    half_angle: float  # [rad]
    leg_s: float  # [s]

    @property
    def peak_speed(self) -> float:
        return self.speed

    @staticmethod
    def _walk(q: dict[str, np.ndarray], s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        h, sp, al, leg = q["heading"], q["speed"], q["half_angle"], q["leg_s"]
        d_plus = (sp * leg)[:, None] * _unit(h + al)  # (M, 2)
        d_minus = (sp * leg)[:, None] * _unit(h - al)
        n = np.floor(s / leg)  # (T, M)
        sign = np.where(n % 2 == 0, 1.0, -1.0)
        v = sp[:, None] * _unit(h + sign * al)
        p = (np.ceil(n / 2.0)[..., None] * d_plus + np.floor(n / 2.0)[..., None] * d_minus
             + (s - n * leg)[..., None] * v)
        return p, v

    @staticmethod
    def batch(q: dict[str, np.ndarray], t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        # Shifted by half a leg so the path is centred on the mean direction through ``start``.
        half = 0.5 * q["leg_s"]
        p0, _ = ZigzagMotion._walk(q, half[None, :])
        p, v = ZigzagMotion._walk(q, t[:, None] + half)
        return q["start"] + p - p0, v


@dataclass(frozen=True, eq=False)
class SinusoidalMotion(_Batched):
    """Forward at ``forward_speed`` along ``heading`` plus ``amplitude * sin(omega t)`` sideways."""

    start: np.ndarray  # (2,) [m]
    heading: float  # [rad]
    forward_speed: float  # [m/s]
    amplitude: float  # [m]
    omega: float  # [rad/s]

    @property
    def peak_speed(self) -> float:
        return float(math.hypot(self.forward_speed, self.amplitude * self.omega))

    @staticmethod
    def batch(q: dict[str, np.ndarray], t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        e_par, e_perp = _unit(q["heading"]), _unit(q["heading"] + math.pi / 2.0)  # (M, 2)
        amp, om, fw = q["amplitude"], q["omega"], q["forward_speed"]
        wt = om * t[:, None]
        lat, lat_v = amp * np.sin(wt), amp * om * np.cos(wt)
        p = q["start"] + (fw * t[:, None])[..., None] * e_par + lat[..., None] * e_perp
        v = fw[:, None] * e_par + lat_v[..., None] * e_perp
        return p, v


@dataclass(frozen=True, eq=False)
class SpiralMotion(_Batched):
    """Constant speed; radius about ``centre`` goes r_in -> r_out -> r_in at ``radial_speed``.

    With r(t) piecewise linear, the polar angle integrates in closed form:
    phi' = tangential / r, so each half cycle adds (tangential / radial) ln(r_out / r_in).
    """

    centre: np.ndarray  # (2,) [m]
    phase: float  # [rad] polar angle at t = 0 (the start is at radius r_in)
    direction: float  # +1 counter-clockwise, -1 clockwise
    r_in: float  # [m]
    r_out: float  # [m]
    radial_speed: float  # [m/s] < speed
    speed: float  # [m/s]

    @property
    def peak_speed(self) -> float:
        return self.speed

    @staticmethod
    def batch(q: dict[str, np.ndarray], t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        rho, r_in, r_out, d = q["radial_speed"], q["r_in"], q["r_out"], q["direction"]
        vt = np.sqrt(np.maximum(q["speed"] ** 2 - rho**2, 0.0))
        half = (r_out - r_in) / rho
        k = np.floor(t[:, None] / half)  # (T, M) completed half cycles
        tau = t[:, None] - k * half
        outward = k % 2 == 0
        r = np.where(outward, r_in + rho * tau, r_out - rho * tau)
        partial = np.where(outward, np.log(r / r_in), np.log(r_out / r))
        phi = q["phase"] + d * (vt / rho) * (k * np.log(r_out / r_in) + partial)
        e_r, e_phi = _unit(phi), _unit(phi + math.pi / 2.0)
        r_dot = np.where(outward, rho, -rho)
        p = q["centre"] + r[..., None] * e_r
        v = r_dot[..., None] * e_r + (d * vt)[:, None] * e_phi
        return p, v


@dataclass(frozen=True, eq=False)
class PiecewiseMotion:
    """Constant velocity between knots drawn up front (``random_walk``, ``stop_and_go``).

    Knot positions are the cumulative sum of the legs, computed once at construction; after the
    last knot the last leg continues.
    """

    knot_times: np.ndarray  # (K,) [s], knot_times[0] == 0, increasing
    knot_positions: np.ndarray  # (K, 2) [m]
    velocities: np.ndarray  # (K, 2) [m/s] velocity from knot k on

    @property
    def peak_speed(self) -> float:
        return float(np.max(np.hypot(self.velocities[:, 0], self.velocities[:, 1])))

    @staticmethod
    def from_legs(start: np.ndarray, durations: np.ndarray, velocities: np.ndarray) -> "PiecewiseMotion":
        """Knots from ``start`` (2,), leg ``durations`` (K,) [s] and leg ``velocities`` (K, 2)."""
        times = np.concatenate([[0.0], np.cumsum(durations)[:-1]])
        steps = durations[:-1, None] * velocities[:-1]
        pos = start + np.concatenate([np.zeros((1, 2)), np.cumsum(steps, axis=0)], axis=0)
        return PiecewiseMotion(times, pos, np.asarray(velocities, dtype=np.float64))

    def evaluate(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Unfolded positions (T, 2) [m] and velocities (T, 2) [m/s] at times ``t`` (T,) >= 0 [s]."""
        t = np.asarray(t, dtype=np.float64).reshape(-1)
        k = np.maximum(np.searchsorted(self.knot_times, t, side="right") - 1, 0)  # t >= 0 = knot 0
        v = self.velocities[k]
        return self.knot_positions[k] + (t - self.knot_times[k])[:, None] * v, v


Motion = LinearMotion | ArcMotion | RampMotion | ZigzagMotion | SinusoidalMotion | SpiralMotion | PiecewiseMotion


def _fold(x: np.ndarray, v: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Mirror-fold positions x (..., 2) into [lo, hi] (broadcast) per axis; velocities flip where mirrored."""
    span = hi - lo
    degenerate = span <= 0.0
    span_ = np.where(degenerate, 1.0, span)
    y = np.mod(x - lo, 2.0 * span_)
    back = y > span_
    xf = lo + np.where(back, 2.0 * span_ - y, y)
    vf = np.where(back, -v, v)
    xf = np.where(degenerate, 0.5 * (lo + hi), xf)
    vf = np.where(degenerate, 0.0, vf)
    return xf, vf


# ------------------------------------------------------------------------------- obstacles


@dataclass(frozen=True, eq=False)
class ScriptedObstacles:
    """C scripted obstacles, drawn by ``draw_scripted``; ``state(t)`` is a pure function of time.

    Obstacle ``i`` is at ``fold(motion_i(t), box_lo_i, box_hi_i) + offsets_i``; members of a group
    share one motion object and one box.
    """

    patterns: tuple[str, ...]  # (C,)
    radii: np.ndarray  # (C,) [m]
    peak_speeds: np.ndarray  # (C,) [m/s] the largest speed each obstacle ever reaches
    groups: np.ndarray  # (C,) int slot of the group's leader, -1 when alone
    offsets: np.ndarray  # (C, 2) [m] fixed world-frame offset from the group reference (0 alone)
    box_lo: np.ndarray  # (C, 2) [m] fold box of the reference point
    box_hi: np.ndarray  # (C, 2) [m]
    motions: tuple[Motion, ...]  # (C,) unfolded motion of each obstacle's reference point
    _plan: Any = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        # Evaluation plan: unique motions (a group shares one), batched by motion class.
        first: dict[int, int] = {}
        for m in self.motions:
            first.setdefault(id(m), len(first))
        to_unique = np.array([first[id(m)] for m in self.motions], dtype=np.int64)
        uniq = list({id(m): m for m in self.motions}.values())
        owner = [int(np.flatnonzero(to_unique == u)[0]) for u in range(len(uniq))]
        by_class: dict[type, list[int]] = {}
        for u, m in enumerate(uniq):
            by_class.setdefault(type(m), []).append(u)
        batches, piecewise = [], []
        for cls, us in by_class.items():
            if cls is PiecewiseMotion:
                piecewise += [(u, uniq[u]) for u in us]
            else:
                batches.append((cls.batch, np.array(us), _stack([uniq[u] for u in us])))
        lo = self.box_lo[owner].reshape(-1, 2)
        hi = self.box_hi[owner].reshape(-1, 2)
        object.__setattr__(self, "_plan", (len(uniq), to_unique, batches, piecewise, lo, hi))

    @property
    def count(self) -> int:
        return len(self.patterns)

    def trajectory(self, times: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Positions and velocities at ``times`` (T,) [s] -> (T, C, 2) [m] and (T, C, 2) [m/s]."""
        t = np.asarray(times, dtype=np.float64).reshape(-1)
        n_u, to_unique, batches, piecewise, lo, hi = self._plan
        neg = t < 0.0
        tp = np.maximum(t, 0.0)
        p = np.zeros((t.shape[0], n_u, 2))
        v = np.zeros((t.shape[0], n_u, 2))
        for batch, us, params in batches:
            p[:, us], v[:, us] = batch(params, tp)
        for u, m in piecewise:
            p[:, u], v[:, u] = m.evaluate(tp)
        if neg.any():  # warm-up: straight at the t = 0+ velocity
            p = np.where(neg[:, None, None], p + t[:, None, None] * v, p)
        p, v = _fold(p, v, lo, hi)
        return p[:, to_unique] + self.offsets, v[:, to_unique]

    def state(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """Positions (C, 2) [m] and velocities (C, 2) [m/s] at time ``t`` [s] (any real t)."""
        p, v = self.trajectory(np.array([t]))
        return p[0], v[0]


# ----------------------------------------------------------------------------------- drawing


def _stream(seed: int, slot: int, part: int) -> np.random.Generator:
    return np.random.Generator(np.random.PCG64(np.random.SeedSequence([int(seed), slot, part])))


def _u(rng: np.random.Generator, band: tuple[float, float]) -> float:
    return float(band[0] + (band[1] - band[0]) * rng.random())


def _clear(points: np.ndarray, radii: np.ndarray, discs: Sequence[tuple[np.ndarray, float]]) -> bool:
    """Every disc (points (k, 2), radii (k,)) lies outside every (centre, radius) in ``discs``."""
    for c, r in discs:
        if np.any(np.hypot(*(points - c).T) < r + radii):
            return False
    return True


def _place(
    draw_start,
    member_offsets: np.ndarray,
    member_radii: np.ndarray,
    lo: np.ndarray,
    hi: np.ndarray,
    keep_clear: list[tuple[np.ndarray, float]],
    taken: list[tuple[np.ndarray, float]],
    slot: int,
):
    """Call ``draw_start()`` -> (reference (2,), extra) until every member is clear; deterministic.

    The check applies to the folded reference (where the obstacle really is at t = 0).
    """
    for attempt in range(HARD_TRIES):
        ref, extra = draw_start()
        folded, _ = _fold(ref[None], np.zeros((1, 2)), lo, hi)
        pts = folded[0] + member_offsets
        if not _clear(pts, member_radii, keep_clear):
            continue
        if attempt < SOFT_TRIES and not _clear(pts, member_radii, taken):
            continue
        return ref, extra
    raise ValueError(
        f"scripted obstacle {slot}: no start clear of the keep-clear discs after {HARD_TRIES} "
        "tries; enlarge the region or shrink robot.keep_clear_radius"
    )


def _box(region: tuple[float, float, float, float], radius: float, slot: int) -> tuple[np.ndarray, np.ndarray]:
    lo = np.array(region[:2], dtype=np.float64) + radius
    hi = np.array(region[2:], dtype=np.float64) - radius
    if np.any(lo > hi):
        raise ValueError(f"scripted obstacle {slot}: region {list(region)} is narrower than its diameter {2 * radius:.2f} m")
    return lo, hi


def _uniform_start(rng: np.random.Generator, lo: np.ndarray, hi: np.ndarray):
    return lambda: (lo + rng.random(2) * (hi - lo), None)


def _single(
    pattern: str,
    ps: np.random.Generator,
    ss: np.random.Generator,
    band: tuple[float, float],
    radius: float,
    lo: np.ndarray,
    hi: np.ndarray,
    horizon_s: float,
    keep_clear: list[tuple[np.ndarray, float]],
    taken: list[tuple[np.ndarray, float]],
    slot: int,
) -> Motion:
    """One obstacle's motion: parameters from ``ps``, then its start from ``ss``."""
    v_lo, v_hi = band
    zero, one_r = np.zeros((1, 2)), np.array([radius])
    heading = _u(ps, (-math.pi, math.pi))
    speed = _u(ps, band)

    def placed(start_fn=None):
        ref, extra = _place(start_fn or _uniform_start(ss, lo, hi), zero, one_r, lo, hi, keep_clear, taken, slot)
        return ref, extra

    if pattern == "linear":
        p0, _ = placed()
        return LinearMotion(p0, speed * _unit(heading))
    if pattern == "curved":
        turn = _u(ps, CURVED_TURN_RADIUS) * (1.0 if ps.random() < 0.5 else -1.0)
        p0, _ = placed()
        return ArcMotion(p0, heading, speed, speed / turn)
    if pattern == "circular":  # the circle is fitted inside the region where it can be
        direction = 1.0 if ps.random() < 0.5 else -1.0
        fit = 0.5 * float(np.min(hi - lo))
        big = _u(ps, CIRCLE_RADIUS)
        circle = min(big, fit) if fit > 0.1 else big  # no room: the fold keeps it inside anyway
        c_lo, c_hi = lo + min(circle, fit), hi - min(circle, fit)

        def start():
            c = c_lo + ss.random(2) * (c_hi - c_lo)
            phi = _u(ss, (-math.pi, math.pi))
            return c + circle * _unit(phi), phi

        p0, phi = placed(start)
        return ArcMotion(p0, phi + direction * math.pi / 2.0, speed, direction * speed / circle)
    if pattern in ("acceleration", "deceleration"):
        quarter = 0.25 * (v_hi - v_lo)
        slow, fast = _u(ps, (v_lo, v_lo + quarter)), _u(ps, (v_hi - quarter, v_hi))
        accel = _u(ps, ACCEL)
        p0, _ = placed()
        a, b = (slow, fast) if pattern == "acceleration" else (fast, slow)
        return RampMotion(p0, heading, a, b, accel)
    if pattern == "zigzag":
        half, leg = _u(ps, ZIGZAG_HALF_ANGLE), _u(ps, ZIGZAG_LEG)
        p0, _ = placed()
        return ZigzagMotion(p0, heading, speed, half, leg)
    if pattern == "sinusoidal":
        tilt = _u(ps, SINE_TILT)
        if v_hi > 0.0:  # keep the slowest point (forward speed) inside the band
            tilt = min(tilt, math.acos(min(v_lo / v_hi, 1.0)))
        peak = _u(ps, (min(v_lo / math.cos(tilt), v_hi), v_hi))
        period = _u(ps, SINE_PERIOD)
        omega = 2.0 * math.pi / period
        p0, _ = placed()
        return SinusoidalMotion(p0, heading, peak * math.cos(tilt), peak * math.sin(tilt) / omega, omega)
    if pattern == "spiral":
        direction = 1.0 if ps.random() < 0.5 else -1.0
        r_in = _u(ps, SPIRAL_R_IN)
        r_out = r_in + _u(ps, SPIRAL_WIDTH)
        share = _u(ps, SPIRAL_RADIAL_SHARE)
        speed = max(speed, 1e-3)
        fit = min(r_out, max(0.5 * float(np.min(hi - lo)), 0.0))
        c_lo, c_hi = lo + fit, hi - fit

        def start():
            c = c_lo + ss.random(2) * (c_hi - c_lo)
            phi = _u(ss, (-math.pi, math.pi))
            return c + r_in * _unit(phi), (c, phi)

        _, (centre, phi) = placed(start)
        return SpiralMotion(centre, phi, direction, r_in, r_out, share * speed, speed)
    if pattern == "random_walk":
        durations, headings = [], [heading]
        while sum(durations) < horizon_s:
            durations.append(_u(ps, WALK_LEG))
            headings.append(headings[-1] + _u(ps, WALK_TURN))
        n = len(durations)
        vel = speed * _unit(np.array(headings[:n]))
        p0, _ = placed()
        return PiecewiseMotion.from_legs(p0, np.array(durations), vel)
    if pattern == "stop_and_go":
        durations, moving = [], []
        while sum(durations) < horizon_s:
            go = len(durations) % 2 == 0  # phases alternate, moving first
            durations.append(_u(ps, GO_PHASE if go else STOP_PHASE))
            moving.append(go)
        vel = np.where(np.array(moving)[:, None], speed * _unit(heading), 0.0)
        p0, _ = placed()
        return PiecewiseMotion.from_legs(p0, np.array(durations), vel)
    raise ValueError(f"unknown scripted pattern {pattern!r}; known: {', '.join(config.ALL_PATTERNS)}")


def draw_scripted(
    seed: int,
    scripted: config.Scripted,
    region: tuple[float, float, float, float],
    count: int,
    keep_clear: Sequence[tuple[Sequence[float] | np.ndarray, float]] = (),
    horizon_s: float = 600.0,
) -> ScriptedObstacles:
    """Draw ``count`` scripted obstacles, every parameter and schedule, at reset.

    Args:
        seed: the episode's scripted-obstacle seed (e.g. ``streams.stream_int(ep, "scripted")``);
            slot ``i`` uses ``SeedSequence([seed, i, 0])`` for parameters, ``[seed, i, 1]`` for
            its start. Taking a seed rather than a generator makes obstacle ``i`` independent of
            ``count`` and of the other obstacles' draws.
        scripted: patterns, speed band [m/s] and radius band [m].
        region: (xmin, ymin, xmax, ymax) [m] where obstacles start and stay (whole disc inside).
        count: number of obstacles C.
        keep_clear: (centre (2,) [m], radius [m]) discs (robot start and goal); an obstacle's
            start disc lies entirely outside each (centre distance >= radius + obstacle radius).
            Starts are also kept off earlier obstacles' starts when possible.
        horizon_s: [s] schedules (random_walk turns, stop_and_go phases) cover at least this;
            after it the last leg continues.

    Returns:
        ScriptedObstacles with C rows.

    Raises:
        ValueError: the region cannot hold an obstacle, or no start clears the keep-clear discs.
    """
    if isinstance(seed, np.random.Generator):
        raise TypeError("draw_scripted takes an integer seed (one stream per obstacle), not a Generator")
    band = (float(scripted.speed[0]), float(scripted.speed[1]))
    patterns_allowed = list(scripted.patterns)
    kc = [(np.asarray(c, dtype=np.float64).reshape(2), float(r)) for c, r in keep_clear]
    taken: list[tuple[np.ndarray, float]] = []
    rows: list[tuple[str, float, float, int, np.ndarray, np.ndarray, np.ndarray, Motion]] = []
    slot = 0
    while slot < count:
        ps, ss = _stream(seed, slot, 0), _stream(seed, slot, 1)
        pattern = patterns_allowed[int(ps.integers(len(patterns_allowed)))]
        if pattern != "group_motion":
            radius = _u(ps, scripted.radius)
            lo, hi = _box(region, radius, slot)
            motion = _single(pattern, ps, ss, band, radius, lo, hi, horizon_s, kc, taken, slot)
            start, _ = _fold(*motion.evaluate(np.zeros(1)), lo, hi)
            taken.append((start[0], radius))
            rows.append((pattern, radius, motion.peak_speed, -1, np.zeros(2), lo, hi, motion))
            slot += 1
            continue
        k = int(ps.integers(GROUP_SIZE[0], GROUP_SIZE[1] + 1))
        radii = np.array([_u(ps, scripted.radius) for _ in range(k)])
        gaps = np.array([_u(ps, GROUP_GAP) for _ in range(k - 1)])
        base = "curved" if ps.random() < 0.5 else "linear"
        heading = _u(ps, (-math.pi, math.pi))
        speed = _u(ps, band)
        turn = _u(ps, CURVED_TURN_RADIUS) * (1.0 if ps.random() < 0.5 else -1.0)
        # Abreast: centres along the perpendicular of the initial heading, edges `gaps` apart.
        along = np.concatenate([[0.0], np.cumsum(radii[:-1] + gaps + radii[1:])])
        offsets = (along - along.mean())[:, None] * _unit(heading + math.pi / 2.0)
        lo = np.max(np.array(region[:2]) + radii[:, None] - offsets, axis=0)
        hi = np.min(np.array(region[2:]) - radii[:, None] - offsets, axis=0)
        if np.any(lo > hi):
            raise ValueError(f"scripted group at slot {slot}: region {list(region)} cannot hold its {k} members")
        ref, _ = _place(_uniform_start(ss, lo, hi), offsets, radii, lo, hi, kc, taken, slot)
        motion = (
            ArcMotion(ref, heading, speed, speed / turn) if base == "curved"
            else LinearMotion(ref, speed * _unit(heading))
        )
        for m in range(k):
            taken.append((ref + offsets[m], float(radii[m])))
            if slot + m < count:  # a group cut off by `count` keeps its layout
                rows.append(("group_motion", float(radii[m]), speed, slot, offsets[m], lo, hi, motion))
        slot += k

    c = len(rows)
    return ScriptedObstacles(
        patterns=tuple(r[0] for r in rows),
        radii=np.array([r[1] for r in rows], dtype=np.float64).reshape(c),
        peak_speeds=np.array([r[2] for r in rows], dtype=np.float64).reshape(c),
        groups=np.array([r[3] for r in rows], dtype=np.int64).reshape(c),
        offsets=np.array([r[4] for r in rows], dtype=np.float64).reshape(c, 2),
        box_lo=np.array([r[5] for r in rows], dtype=np.float64).reshape(c, 2),
        box_hi=np.array([r[6] for r in rows], dtype=np.float64).reshape(c, 2),
        motions=tuple(r[7] for r in rows),
    )
