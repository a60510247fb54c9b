"""Seeded random filter scenes for the tests and benchmarks of ``cbf_qp`` (SAFETY.md figures 1, 2).

``feasible_scene`` draws a scene whose barriers can all hold: it first draws a command ``u*``
inside the hard set, then places participants, wall segments and disc props and shifts each
participant's velocity (or pushes each static obstacle away) until ``u*`` satisfies its barrier.
``conflict_scene`` puts two participants on opposite sides of the robot closing in, so the two
barriers cannot hold together. ``reference_violations`` re-evaluates a command against a scene
from the raw geometry, written independently of the filter's row construction.

Everything is in the planning frame (robot at the origin, heading 0).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from jppd_core.interfaces import FilterInput
from jppd_core.types import (
    Command,
    Detections,
    Frame2D,
    Goal,
    Observation,
    Odometry,
    RobotLimits,
    RobotState,
    StaticMap,
    Tracks,
)

COS16 = math.cos(math.pi / 16)


@dataclass(frozen=True)
class Scene:
    """One filter problem (planning frame) with the filter parameters it was drawn for."""

    limits: RobotLimits
    dt: float  # [s]
    v_now: np.ndarray  # (2,) [m/s]
    positions: np.ndarray  # (N, 2) [m]
    velocities: np.ndarray  # (N, 2) [m/s]
    radii: np.ndarray  # (N,) [m]
    segments: np.ndarray  # (S, 2, 2) [m]
    discs: np.ndarray  # (D, 3) [m]
    nominal: Command
    alpha: float  # [1/s]
    margin: float  # [m]
    lookahead: float  # [m] (unicycle)
    u_star: np.ndarray | None = None  # (2,) a decision that satisfies everything (feasible scenes)
    stamp: float = 0.0

    def request(self) -> FilterInput:
        """The scene as the filter sees it."""
        n = len(self.radii)
        tracks = Tracks(stamp=self.stamp, ids=np.arange(n, dtype=np.int64), positions=self.positions,
                        velocities=self.velocities, radii=self.radii, covariances=np.tile(np.eye(4) * 1e-4, (n, 1, 1)),
                        history=self.positions[:, None, :], history_valid=np.ones((n, 1), bool), history_dt=self.dt)
        frame = Frame2D(np.zeros(2), 0.0)
        obs = Observation(
            stamp=self.stamp, frame=frame,
            robot=RobotState(self.stamp, np.zeros(2), self.v_now, 0.0, 0.0),
            goal=Goal(np.array([5.0, 0.0]), 0.3), scan=None,
            odometry=Odometry(self.stamp, self.v_now, 0.0, np.zeros(3)),
            detections=Detections(self.stamp, np.zeros(0, np.int64), np.zeros((0, 2)), np.zeros((0, 2)),
                                  np.zeros(0), ()),
            static_map=StaticMap(self.segments, self.discs, ()),
        )
        return FilterInput(observation=obs, tracks=tracks, nominal=self.nominal, plan=None)

    def reference(self) -> tuple[np.ndarray, np.ndarray, float]:
        """(point (2,) [m], J (2, 2), radius [m]) of the barrier's reference point."""
        if self.limits.kinematics == "unicycle":
            return np.array([self.lookahead, 0.0]), np.diag([1.0, self.lookahead]), self.limits.radius + self.lookahead
        return np.zeros(2), np.eye(2), self.limits.radius


def _segment_points(p: np.ndarray, seg: np.ndarray) -> np.ndarray:
    a, b = seg[:, 0], seg[:, 1]
    e = b - a
    t = np.clip(np.sum((p - a) * e, axis=1) / np.maximum(np.sum(e * e, axis=1), 1e-300), 0.0, 1.0)
    return a + t[:, None] * e


def reference_violations(scene: Scene, command: Command) -> dict[str, float]:
    """Largest violation of each constraint family by ``command`` (<= 0: holds), from raw geometry.

    Barriers: ``-(2 (p - o) . (J u - w) + alpha h) / (2 ||p - o||)`` [m/s] per obstacle.
    Hard: speed over ``max_speed`` (holonomic: the inscribed 16-gon's bound along the polygon
    normals, unicycle: the box), acceleration over ``max_accel dt`` [m/s], yaw rate over its limit.
    """
    lim, dt = scene.limits, scene.dt
    p, J, r_ref = scene.reference()
    if lim.kinematics == "unicycle":
        u = np.array([command.vx, command.yaw_rate])
    else:
        u = np.array([command.vx, command.vy])
    vel = J @ u
    obs_c = [scene.positions, _segment_points(p, scene.segments) if len(scene.segments) else np.zeros((0, 2)),
             scene.discs[:, :2]]
    obs_r = [scene.radii, np.zeros(len(scene.segments)), scene.discs[:, 2]]
    obs_w = [scene.velocities, np.zeros((len(scene.segments), 2)), np.zeros((len(scene.discs), 2))]
    worst = -np.inf
    for c, r, w in zip(obs_c, obs_r, obs_w):
        for k in range(len(r)):
            d = p - c[k]
            dist = math.hypot(d[0], d[1])
            h = dist * dist - (r_ref + r[k] + scene.margin) ** 2
            cond = 2.0 * float(d @ (vel - w[k])) + scene.alpha * h
            worst = max(worst, -cond / (2.0 * max(dist, 1e-12)))
    out = {"barrier": worst}
    if lim.kinematics == "unicycle":
        out["speed"] = max(u[0] - lim.max_speed, -u[0])
        out["accel"] = abs(u[0] - scene.v_now[0]) - lim.max_accel * dt
        out["yaw_rate"] = abs(u[1]) - lim.max_yaw_rate
        out["lateral"] = abs(command.vy)
    else:
        out["speed"] = math.hypot(u[0], u[1]) - lim.max_speed
        out["accel"] = math.hypot(u[0] - scene.v_now[0], u[1] - scene.v_now[1]) - lim.max_accel * dt
    return out


# ------------------------------------------------------------------------------- drawing
def _random_limits(rng: np.random.Generator, kinematics: str) -> RobotLimits:
    return RobotLimits(kinematics, float(rng.uniform(0.15, 0.35)), float(rng.uniform(0.6, 1.5)),
                       float(rng.uniform(0.8, 2.5)), float(rng.uniform(0.8, 2.0)))


def draw_limits(rng: np.random.Generator, kinematics: str) -> RobotLimits:
    """Limits of a random small base (radius 0.15-0.35 m, 0.6-1.5 m/s, 0.8-2.5 m/s^2)."""
    return _random_limits(rng, kinematics)


def _hard_point(rng: np.random.Generator, lim: RobotLimits, dt: float, v_now: np.ndarray) -> np.ndarray:
    step = lim.max_accel * dt
    if lim.kinematics == "unicycle":
        lo, hi = max(0.0, v_now[0] - step), min(lim.max_speed, v_now[0] + step)
        return np.array([rng.uniform(lo, hi), rng.uniform(-lim.max_yaw_rate, lim.max_yaw_rate)])
    while True:  # inside both inscribed polygons (their inscribed circles are enough)
        ang, r = rng.uniform(0, 2 * math.pi), step * COS16 * math.sqrt(rng.uniform(0, 0.98))
        u = v_now + r * np.array([math.cos(ang), math.sin(ang)])
        if math.hypot(*u) <= lim.max_speed * COS16 * 0.999:
            return u


def feasible_scene(rng: np.random.Generator, limits: RobotLimits, dt: float = 0.1, alpha: float = 1.5,
                   margin: float = 0.05, lookahead: float = 0.15, max_participants: int = 12,
                   max_static: int = 6) -> Scene:
    """A random scene in which ``u_star`` satisfies every barrier and hard constraint."""
    lim = limits
    if lim.kinematics == "unicycle":
        v_now = np.array([rng.uniform(0.0, lim.max_speed), 0.0])
    else:
        ang, sp = rng.uniform(0, 2 * math.pi), rng.uniform(0.0, lim.max_speed * COS16 * 0.999)
        v_now = sp * np.array([math.cos(ang), math.sin(ang)])
    u_star = _hard_point(rng, lim, dt, v_now)
    base = Scene(lim, dt, v_now, np.zeros((0, 2)), np.zeros((0, 2)), np.zeros(0), np.zeros((0, 2, 2)),
                 np.zeros((0, 3)), Command.stop(), alpha, margin, lookahead)
    p, J, r_ref = base.reference()
    vel_star = J @ u_star
    n = int(rng.integers(0, max_participants + 1))
    radii = rng.uniform(0.15, 0.4, n)
    ang = rng.uniform(0, 2 * math.pi, n)
    dist = r_ref + radii + margin + rng.uniform(0.0, 3.0, n)
    positions = p + dist[:, None] * np.stack([np.cos(ang), np.sin(ang)], axis=1)
    velocities = rng.uniform(-1.2, 1.2, (n, 2))
    for k in range(n):
        d = p - positions[k]
        dn = d / np.linalg.norm(d)
        h = dist[k] ** 2 - (r_ref + radii[k] + margin) ** 2
        limit = float(dn @ vel_star) + alpha * h / (2 * dist[k])  # d . w must not exceed this
        excess = float(dn @ velocities[k]) - limit
        if excess > 0:
            slack = 0.0 if rng.random() < 0.2 else rng.uniform(0.0, 0.3)
            velocities[k] -= dn * (excess + slack)
    segs, discs = [], []
    for _ in range(int(rng.integers(0, max_static + 1))):
        phi = rng.uniform(0, 2 * math.pi)
        out = np.array([math.cos(phi), math.sin(phi)])  # from p toward the obstacle
        is_disc = rng.random() < 0.3
        r = rng.uniform(0.1, 0.5) if is_disc else 0.0
        R = r_ref + r + margin
        D = R + rng.uniform(0.02, 1.5)
        c0 = float(out @ vel_star)  # approach speed of u* toward the obstacle
        need = c0 / alpha + math.sqrt((c0 / alpha) ** 2 + R * R) if c0 > 0 else 0.0
        D = max(D, need * (1.0 + 1e-9) + (0.0 if rng.random() < 0.2 else rng.uniform(0.0, 0.2)))
        if D - R > 1.9:
            continue
        c = p + D * out
        if is_disc:
            discs.append([c[0], c[1], r])
        else:
            tangent = np.array([-out[1], out[0]])
            a, b = rng.uniform(0.1, 2.0), rng.uniform(0.1, 2.0)
            segs.append([c - a * tangent, c + b * tangent])
    if lim.kinematics == "unicycle":
        nominal = Command(float(rng.uniform(-0.2, 1.3 * lim.max_speed)), 0.0,
                          float(rng.uniform(-1.5, 1.5) * lim.max_yaw_rate))
    else:
        ang, sp = rng.uniform(0, 2 * math.pi), lim.max_speed * 1.5 * math.sqrt(rng.uniform())
        nominal = Command(float(sp * math.cos(ang)), float(sp * math.sin(ang)), 0.0)
    return Scene(lim, dt, v_now, positions, velocities, radii, np.array(segs, dtype=float).reshape(-1, 2, 2),
                 np.array(discs, dtype=float).reshape(-1, 3), nominal, alpha, margin, lookahead, u_star)


def conflict_scene(rng: np.random.Generator, limits: RobotLimits, dt: float = 0.1, alpha: float = 1.5,
                   margin: float = 0.05, lookahead: float = 0.15, extra_participants: int = 4) -> Scene:
    """Two participants on opposite sides closing in on the robot: their barriers cannot both hold."""
    lim = limits
    if lim.kinematics == "unicycle":
        v_now = np.array([rng.uniform(0.0, lim.max_speed), 0.0])
        phi = math.pi / 2 + rng.uniform(-0.3, 0.3)  # from the sides: turning cannot dodge both
    else:
        ang, sp = rng.uniform(0, 2 * math.pi), rng.uniform(0.0, lim.max_speed * COS16 * 0.99)
        v_now = sp * np.array([math.cos(ang), math.sin(ang)])
        phi = rng.uniform(0, 2 * math.pi)
    base = Scene(lim, dt, v_now, np.zeros((0, 2)), np.zeros((0, 2)), np.zeros(0), np.zeros((0, 2, 2)),
                 np.zeros((0, 3)), Command.stop(), alpha, margin, lookahead)
    p, _, r_ref = base.reference()
    axis = np.array([math.cos(phi), math.sin(phi)])
    while True:
        radii = rng.uniform(0.2, 0.35, 2)
        gaps = rng.uniform(0.0, 0.25, 2)
        speeds = rng.uniform(0.8, 1.5, 2)
        dist = r_ref + radii + margin + gaps
        h = dist**2 - (r_ref + radii + margin) ** 2
        # opposite unit rows d.u >= c_i - alpha h_i / (2 D_i): infeasible when the sum is > 0
        if float(np.sum(speeds - alpha * h / (2 * dist))) > 0.05:
            break
    positions = [p + dist[0] * axis, p - dist[1] * axis]
    velocities = [-speeds[0] * axis, speeds[1] * axis]
    rad = list(radii)
    for _ in range(int(rng.integers(0, extra_participants + 1))):
        ang = rng.uniform(0, 2 * math.pi)
        positions.append(p + rng.uniform(2.0, 4.0) * np.array([math.cos(ang), math.sin(ang)]))
        velocities.append(rng.uniform(-0.5, 0.5, 2))
        rad.append(rng.uniform(0.2, 0.3))
    if lim.kinematics == "unicycle":
        nominal = Command(float(rng.uniform(0.0, lim.max_speed)), 0.0, float(rng.uniform(-1, 1) * lim.max_yaw_rate))
    else:
        nominal = Command(float(rng.uniform(-1, 1) * lim.max_speed * 0.7), float(rng.uniform(-1, 1) * lim.max_speed * 0.7),
                          0.0)
    return Scene(lim, dt, v_now, np.array(positions), np.array(velocities), np.array(rad), np.zeros((0, 2, 2)),
                 np.zeros((0, 3)), nominal, alpha, margin, lookahead)
