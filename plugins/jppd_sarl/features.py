"""SARL's state and one-step lookahead in numpy: the rotated joint state, static points, the
action set, constant-velocity propagation and the reward.

The *rotated frame* of a decision (the original's ``rotate``): origin at the robot, x-axis toward
the goal. Every quantity below is in it.

Self state (7,): ``dg`` distance to the goal [m], ``v_pref`` (the robot's ``max_speed``) [m/s],
``vx, vy`` the robot's velocity [m/s], ``radius`` [m], ``cos(theta), sin(theta)`` of the robot's
heading ``theta`` (the original feeds ``theta`` itself; cos / sin avoid its wrap at +-pi).

Entity state (7,), one per entity: ``px, py`` its centre [m], ``vx, vy`` its velocity [m/s],
``radius`` [m], ``da`` centre distance to the robot [m], ``radius + robot radius`` [m]. The network
sees each entity row beside the self state (14 values, the original's 13 plus the heading pair).

Entities: the ``max_humans`` tracked participants nearest the robot (centre distance, within
``sensing_range``), then up to ``max_static`` *static points* (the original has none): for each
wall segment, polygon edge and disc prop of the static map its point closest to the robot; those
within ``static_radius`` of the robot's centre, nearest first, points closer than 1 mm to a nearer
one dropped (a box corner is the closest point of two edges), enter as entities of radius 0 and
velocity 0. The lookahead moves them like everyone else: at their (zero) velocity.

One-step lookahead (the original's, with two changes said here): each action is a velocity
command; the robot's next velocity is that command after the acceleration limit
(``|v1 - v0| <= max_accel dt``, as the simulator's actuator applies it: the original sets it
outright), its next position ``v1 dt``; every entity moves at its tracked velocity for ``dt``
(constant velocity, as the original). Collisions are the closest approach within the step. An
action that collides or reaches the goal is terminal: its value is its reward alone (the original
adds the next state's value to every action).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from jppd_core.types import Observation, RobotLimits, StaticMap, Tracks
from jppd_sarl.sarl_config import RewardConfig, StateConfig

SELF_DIM = 7
ENTITY_DIM = 7


@dataclass(frozen=True)
class Scene:
    """One decision's situation in its rotated frame (robot at the origin, goal on +x)."""

    rotation: np.ndarray  # (2, 2) planning frame -> rotated frame, ``v_rot = rotation @ v_plan``
    goal_distance: float  # [m]
    goal_tolerance: float  # [m]
    velocity: np.ndarray  # (2,) [m/s] the robot's
    heading: float  # [rad] the robot's heading
    radius: float  # [m] the robot's
    v_pref: float  # [m/s] the robot's max_speed
    max_accel: float  # [m/s^2]
    positions: np.ndarray  # (E, 2) [m] entity centres: humans first, then static points
    velocities: np.ndarray  # (E, 2) [m/s]
    radii: np.ndarray  # (E,) [m]
    humans: int  # the first ``humans`` entities are participants

    @property
    def entities(self) -> int:
        return int(self.radii.shape[0])


def _rotation(angle: float) -> np.ndarray:
    """(2, 2) the matrix that expresses planning-frame vectors in a frame turned by ``angle``."""
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, s], [-s, c]])


def static_points(static_map: StaticMap, origin: np.ndarray, radius: float, count: int) -> np.ndarray:
    """(S, 2) [m] the static points of a map (its frame), nearest ``origin`` first (module docstring).

    Args:
        static_map: walls, polygons and discs.
        origin: (2,) [m] the robot's centre.
        radius: [m] points farther from ``origin`` are left out.
        count: at most this many points.
    """
    if count <= 0:
        return np.zeros((0, 2))
    o = np.asarray(origin, dtype=np.float64).reshape(2)
    edges = static_map.edges.reshape(-1, 2, 2)
    a, b = edges[:, 0], edges[:, 1]
    ab = b - a
    t = np.clip(np.einsum("ij,ij->i", o - a, ab) / np.maximum(np.einsum("ij,ij->i", ab, ab), 1e-12), 0.0, 1.0)
    parts = [a + t[:, None] * ab]
    discs = static_map.discs.reshape(-1, 3)
    if len(discs):
        off = o - discs[:, :2]
        dist = np.maximum(np.linalg.norm(off, axis=1), 1e-9)
        parts.append(discs[:, :2] + off * (discs[:, 2] / dist)[:, None])
    points = np.concatenate(parts)
    d = np.linalg.norm(points - o, axis=1)
    keep = d <= radius
    points, d = points[keep], d[keep]
    order = np.lexsort((points[:, 1], points[:, 0], d))  # ties broken by coordinates: deterministic
    chosen: list[np.ndarray] = []
    for p in points[order]:
        if all(float(np.hypot(*(p - q))) >= 1e-3 for q in chosen):
            chosen.append(p)
            if len(chosen) == count:
                break
    return np.array(chosen).reshape(-1, 2)


def scene_from(observation: Observation, tracks: Tracks, limits: RobotLimits, cfg: StateConfig) -> Scene:
    """The decision's ``Scene`` from one cycle's observation and tracks (both in the planning frame)."""
    robot = observation.robot
    to_goal = observation.goal.position - robot.position
    angle = math.atan2(float(to_goal[1]), float(to_goal[0]))
    rot = _rotation(angle)
    off = tracks.positions - robot.position
    dist = np.linalg.norm(off, axis=1)
    near = np.flatnonzero(dist <= cfg.sensing_range)
    humans = near[np.argsort(dist[near], kind="stable")][: cfg.max_humans]
    points = static_points(observation.static_map, robot.position, cfg.static_radius, cfg.max_static)
    positions = np.concatenate([off[humans], points - robot.position]) @ rot.T
    velocities = np.concatenate([tracks.velocities[humans], np.zeros_like(points)]) @ rot.T
    radii = np.concatenate([tracks.radii[humans], np.zeros(len(points))])
    return Scene(rotation=rot, goal_distance=float(np.hypot(*to_goal)), goal_tolerance=float(observation.goal.tolerance),
                 velocity=rot @ robot.velocity, heading=float(robot.heading) - angle, radius=float(limits.radius),
                 v_pref=float(limits.max_speed), max_accel=float(limits.max_accel), positions=positions,
                 velocities=velocities, radii=radii, humans=int(len(humans)))


def joint_state(scene: Scene) -> tuple[np.ndarray, np.ndarray]:
    """(self state (7,), entity states (E, 7)) float32 of a scene (module docstring)."""
    own = np.array([scene.goal_distance, scene.v_pref, scene.velocity[0], scene.velocity[1], scene.radius,
                    math.cos(scene.heading), math.sin(scene.heading)], dtype=np.float32)
    p = scene.positions
    ent = np.column_stack([p, scene.velocities, scene.radii, np.linalg.norm(p, axis=1),
                           scene.radii + scene.radius]).astype(np.float32).reshape(-1, ENTITY_DIM)
    return own, ent


def action_set(v_pref: float, cfg: StateConfig) -> np.ndarray:
    """(1 + headings * speeds, 2) [m/s] velocity commands in the rotated frame: stop first, then
    every heading (0 = toward the goal) times every exponentially spaced speed."""
    i = np.arange(1, cfg.speeds + 1)
    speeds = (np.exp(i / cfg.speeds) - 1.0) / (math.e - 1.0) * v_pref
    headings = 2 * np.pi * np.arange(cfg.headings) / cfg.headings
    h, s = np.meshgrid(headings, speeds, indexing="ij")
    moves = np.stack([s * np.cos(h), s * np.sin(h)], axis=-1).reshape(-1, 2)
    return np.concatenate([np.zeros((1, 2)), moves])


def discount(dt: float, v_pref: float, cfg: RewardConfig) -> float:
    """The original's per-decision discount ``gamma ** (dt v_pref)``."""
    return float(cfg.gamma ** (dt * v_pref))


def discomfort(clearance: np.ndarray, dt: float, cfg: RewardConfig) -> np.ndarray:
    """The discomfort reward (<= 0) of the smallest participant clearance [m] of each decision."""
    d = np.asarray(clearance, dtype=np.float64)
    scale = cfg.discomfort_factor * dt / cfg.reward_dt
    return np.where(d < cfg.discomfort_dist, (np.minimum(d, cfg.discomfort_dist) - cfg.discomfort_dist) * scale, 0.0)


def step_reward(outcome: str | None, participant_clearance: float, dt: float, cfg: RewardConfig) -> float:
    """The reward of one simulated decision: its outcome (``collision`` / ``success``) or its discomfort.

    Args:
        outcome: the episode's outcome after this step, or None while it runs (``timeout``: none).
        participant_clearance: [m] the smallest clearance to any participant within the step (inf: none).
    """
    if outcome == "collision":
        return cfg.collision
    if outcome == "success":
        return cfg.goal
    if not math.isfinite(participant_clearance):
        return 0.0
    return float(discomfort(np.array([participant_clearance]), dt, cfg)[0])


@dataclass(frozen=True)
class Lookahead:
    """Every action's next state, reward and terminality (A actions, E entities)."""

    own: np.ndarray  # (A, 7) float32 next self states
    entities: np.ndarray  # (A, E, 7) float32 next entity states
    reward: np.ndarray  # (A,)
    terminal: np.ndarray  # (A,) bool: collides or reaches the goal
    velocity: np.ndarray  # (A, 2) [m/s] the robot's next velocity (after the acceleration limit)


def propagate(scene: Scene, actions: np.ndarray, dt: float, cfg: RewardConfig) -> Lookahead:
    """One-step lookahead of every action (module docstring).

    Args:
        scene: the decision's scene.
        actions: (A, 2) [m/s] velocity commands in its rotated frame.
        dt: [s] the step (the control period).
        cfg: the reward.
    """
    v0 = scene.velocity
    dv = actions - v0
    norm = np.linalg.norm(dv, axis=1, keepdims=True)
    step = scene.max_accel * dt
    v1 = v0 + dv * np.minimum(1.0, step / np.maximum(norm, 1e-12))  # (A, 2)
    p1 = v1 * dt
    p, v, r = scene.positions, scene.velocities, scene.radii
    rel_v = v[None] - v1[:, None]  # (A, E, 2)
    vv = np.einsum("aei,aei->ae", rel_v, rel_v)
    t = np.clip(-np.einsum("ei,aei->ae", p, rel_v) / np.maximum(vv, 1e-12), 0.0, dt)
    closest = np.linalg.norm(p[None] + rel_v * t[..., None], axis=-1) - (r + scene.radius)[None]  # (A, E)
    collide = (closest < 0).any(axis=1) if scene.entities else np.zeros(len(actions), bool)
    goal = np.array([scene.goal_distance, 0.0])
    g1 = goal - p1
    dg = np.linalg.norm(g1, axis=1)
    reached = dg <= scene.goal_tolerance
    d_h = closest[:, : scene.humans].min(axis=1) if scene.humans else np.full(len(actions), np.inf)
    reward = np.where(collide, cfg.collision, np.where(reached, cfg.goal, discomfort(d_h, dt, cfg)))
    phi = np.arctan2(g1[:, 1], g1[:, 0])
    c, s = np.cos(phi), np.sin(phi)

    def turn(x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return c * x + s * y, -s * x + c * y

    vx, vy = turn(v1[:, 0], v1[:, 1])
    h = scene.heading - phi
    own = np.column_stack([dg, np.full(len(actions), scene.v_pref), vx, vy, np.full(len(actions), scene.radius),
                           np.cos(h), np.sin(h)]).astype(np.float32)
    q = p[None] + v[None] * dt - p1[:, None]  # (A, E, 2) entity centres relative to the moved robot
    qx, qy = turn(q[..., 0].T, q[..., 1].T)  # (E, A) so the (A,) cos / sin broadcast
    ux, uy = turn(np.broadcast_to(v[:, 0, None], qx.shape), np.broadcast_to(v[:, 1, None], qx.shape))
    n_a, n_e = len(actions), scene.entities
    ent = np.empty((n_a, n_e, ENTITY_DIM), np.float32)
    ent[..., 0], ent[..., 1], ent[..., 2], ent[..., 3] = qx.T, qy.T, ux.T, uy.T
    ent[..., 4] = r[None]
    ent[..., 5] = np.hypot(qx.T, qy.T)
    ent[..., 6] = (r + scene.radius)[None]
    return Lookahead(own=own, entities=ent, reward=reward, terminal=collide | reached, velocity=v1)
