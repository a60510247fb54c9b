"""The network's view of one control cycle: canonical frame, slots, condition and joint targets.

The same functions build the condition at run time (from ``Observation`` + ``Tracks``) and in
training (from recorded episodes), so what the network sees never differs between the two.

Canonical frame: the robot's current position is the origin and the x-axis points at the goal
(for both bases; the unicycle's heading enters as ``cos``/``sin`` in the ego features). All
positions are in metres in that frame.

Slots: the participants with the smallest clearance ``||p_i|| - r_i - r_r`` take the ``n_max``
slots (closest surface first, DEVIATIONS.md); the rest are dropped from the network (the safety
filter and the selector still see them). With more participants than slots, ``slot_rule:
approach`` lets those come closest within ``APPROACH_HORIZON_S`` at constant velocities take
the slots instead (``slot_order``): a walker 4 m away heading at the robot matters more than
one 2 m away walking off. Either way the chosen ones sit in the slots closest surface first, so
with ``n_max`` or fewer participants both rules give the same condition.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from jppd_joint.ego_context import extra_features

CLASS_CODES = {"pedestrian": 0, "wheelchair": 1, "cart": 2, "scripted": 3}
N_CLASSES = 4
EGO_FEATURES = 11
AGENT_FEATURES = 3 + N_CLASSES  # radius, vx, vy, class one-hot (history is separate)
GOAL_CLIP = 10.0  # [m] goal distances beyond this look the same
SDF_CLIP = 2.0  # [m] static distances beyond this look the same


@dataclass(frozen=True)
class FeatureSpec:
    """Sizes of the condition (from the model config)."""

    n_max: int = 12
    history: int = 8  # H
    horizon: int = 16  # K
    dt: float = 0.1  # [s]
    grid: int = 16  # G x G static distance grid
    grid_resolution: float = 0.5  # [m] per cell
    ego_extras: tuple[str, ...] = ()  # optional ego features (ego_context.py): route, rest, progress
    slot_rule: str = "clearance"  # who takes the slots when they are too few: clearance | approach


@dataclass
class Condition:
    """The condition ``c_t`` of one cycle (numpy, float32), canonical frame.

    ego: (EGO_FEATURES + extras,) (``ego_context.extras_size``); agent_hist: (n_max, H, 2) [m] positions relative to the robot;
    hist_valid: (n_max, H) bool; agent_feat: (n_max, AGENT_FEATURES); valid: (n_max,) bool
    (True = present); grid: (G, G) clipped static distance [m] / SDF_CLIP; slot_ids: (n_max,)
    source index of each slot (-1 empty); start: (n_max + 1, 2) [m] each row's current position.
    """

    ego: np.ndarray
    agent_hist: np.ndarray
    hist_valid: np.ndarray
    agent_feat: np.ndarray
    valid: np.ndarray
    grid: np.ndarray
    slot_ids: np.ndarray
    start: np.ndarray
    dropped: int = 0


APPROACH_HORIZON_S = 3.0  # [s] look-ahead of ``slot_rule: approach``


def slot_order(clearance: np.ndarray, rel_pos: np.ndarray, rel_vel: np.ndarray, radii: np.ndarray,
               robot_radius: float, n_max: int, rule: str) -> np.ndarray:
    """Indices of the participants that take the slots, closest surface (``clearance`` (N,) [m]) first.

    ``rule`` ``approach``: when N > n_max, the n_max whose smallest clearance over the next
    ``APPROACH_HORIZON_S`` (positions ``rel_pos`` and velocities ``rel_vel`` (N, 2) relative to
    the robot, [m] and [m/s], held constant) is smallest; ties by the current clearance.
    """
    by_clearance = np.argsort(clearance, kind="stable")
    if rule == "clearance" or len(clearance) <= n_max:
        return by_clearance[:n_max]
    speed2 = np.einsum("ij,ij->i", rel_vel, rel_vel)
    t_star = np.clip(-np.einsum("ij,ij->i", rel_pos, rel_vel) / np.maximum(speed2, 1e-12), 0.0, APPROACH_HORIZON_S)
    closest = np.linalg.norm(rel_pos + rel_vel * t_star[:, None], axis=-1) - radii - robot_radius
    chosen = np.lexsort((clearance, np.minimum(closest, clearance)))[:n_max]
    return chosen[np.argsort(clearance[chosen], kind="stable")]


def canonical_rotation(goal: np.ndarray) -> np.ndarray:
    """(2, 2) rotation taking frame vectors to the canonical frame (x toward ``goal``, (2,) [m])."""
    ang = math.atan2(float(goal[1]), float(goal[0])) if float(np.hypot(goal[0], goal[1])) > 1e-6 else 0.0
    c, s = math.cos(ang), math.sin(ang)
    return np.array([[c, s], [-s, c]])


def local_goal(goal: np.ndarray, reach: float) -> np.ndarray:
    """The goal pulled within ``reach`` [m] of the origin (the CLF target; (2,) [m])."""
    d = float(np.hypot(goal[0], goal[1]))
    return goal if d <= reach else goal * (reach / d)


def static_distance(points: np.ndarray, segments: np.ndarray, discs: np.ndarray) -> np.ndarray:
    """Distance [m] from points (P, 2) to the nearest segment (S, 2, 2) or disc (D, 3) surface.

    Negative inside a disc; walls and polygon edges are zero-thickness. ``inf`` without geometry.
    """
    out = np.full(points.shape[0], np.inf)
    if len(segments):
        a, b = segments[None, :, 0], segments[None, :, 1]
        ab = b - a
        t = np.clip(np.sum((points[:, None] - a) * ab, -1) / np.maximum(np.sum(ab * ab, -1), 1e-12), 0, 1)
        d = np.linalg.norm(points[:, None] - (a + t[..., None] * ab), axis=-1)
        out = np.minimum(out, d.min(axis=1))
    if len(discs):
        d = np.linalg.norm(points[:, None] - discs[None, :, :2], axis=-1) - discs[None, :, 2]
        out = np.minimum(out, d.min(axis=1))
    return out


def grid_points(spec: FeatureSpec) -> np.ndarray:
    """(G*G, 2) [m] cell centres of the static grid, centred on the robot (canonical frame)."""
    half = spec.grid * spec.grid_resolution / 2
    c = -half + spec.grid_resolution * (np.arange(spec.grid) + 0.5)
    xx, yy = np.meshgrid(c, c, indexing="ij")
    return np.stack([xx.ravel(), yy.ravel()], axis=-1)


def build_condition(
    spec: FeatureSpec,
    *,
    robot_velocity: np.ndarray,
    robot_heading: float,
    goal: np.ndarray,
    robot_radius: float,
    max_speed: float,
    holonomic: bool,
    positions: np.ndarray,
    velocities: np.ndarray,
    radii: np.ndarray,
    classes: np.ndarray,
    history: np.ndarray,
    history_valid: np.ndarray,
    segments: np.ndarray,
    discs: np.ndarray,
    route_point: np.ndarray | None = None,
    clocks: tuple[float, ...] = (),
) -> tuple[Condition, np.ndarray]:
    """One cycle's condition, all inputs in a robot-centred frame (robot at the origin).

    Args:
        robot_velocity: (2,) [m/s]; robot_heading: [rad]; goal: (2,) [m] relative to the robot.
        positions, velocities: (N, 2) participants [m], [m/s]; radii (N,) [m]; classes (N,) int
            codes of ``CLASS_CODES``; history (N, H, 2) [m] oldest first, last = current;
            history_valid (N, H) bool.
        segments: (S, 2, 2) [m] static edges; discs: (D, 3) [m] static discs.
        route_point, clocks: the ``spec.ego_extras`` inputs from ``ego_context.EgoContext``
            (route point (2,) [m] relative to the robot; the clocks already scaled).
    Returns:
        (condition, rotation): ``rotation`` (2, 2) maps the input frame to the canonical frame.
    """
    rot = canonical_rotation(goal)
    g = rot @ np.asarray(goal, float)
    v = rot @ np.asarray(robot_velocity, float)
    heading = robot_heading - math.atan2(float(goal[1]), float(goal[0]))
    reach = max_speed * spec.horizon * spec.dt
    lg = local_goal(g, reach)
    gd = float(np.hypot(g[0], g[1]))
    ego = np.array([v[0], v[1], math.cos(heading), math.sin(heading), min(gd, GOAL_CLIP) / GOAL_CLIP,
                    lg[0], lg[1], max_speed, robot_radius, float(holonomic), 1.0], dtype=np.float32)
    if spec.ego_extras:
        n_clocks = sum(e in spec.ego_extras for e in ("rest", "progress"))
        if ("route" in spec.ego_extras and route_point is None) or len(clocks) != n_clocks:
            raise ValueError(f"build_condition: the model reads ego_extras {list(spec.ego_extras)}; "
                             "pass route_point and clocks from an ego_context.EgoContext")
        ego = np.concatenate([ego, extra_features(spec.ego_extras, route_point, clocks, rot)])

    n = len(radii)
    pos = np.asarray(positions, float).reshape(n, 2) @ rot.T
    vel = np.asarray(velocities, float).reshape(n, 2) @ rot.T
    clearance = np.linalg.norm(pos, axis=-1) - np.asarray(radii, float) - robot_radius
    order = slot_order(clearance, pos, vel - v, np.asarray(radii, float), robot_radius, spec.n_max, spec.slot_rule)
    h = spec.history
    agent_hist = np.zeros((spec.n_max, h, 2), np.float32)
    hist_valid = np.zeros((spec.n_max, h), bool)
    agent_feat = np.zeros((spec.n_max, AGENT_FEATURES), np.float32)
    valid = np.zeros(spec.n_max, bool)
    slot_ids = np.full(spec.n_max, -1, np.int64)
    start = np.zeros((spec.n_max + 1, 2), np.float32)
    hv = np.asarray(history_valid, bool)
    hv = hv.reshape(n, hv.shape[-1] if hv.ndim == 2 else h)  # (N, H_in); H_in may differ from H
    hist = np.asarray(history, float).reshape(n, hv.shape[1], 2)[:, -h:] @ rot.T
    hv = hv[:, -h:]
    for slot, i in enumerate(order):
        hh = hist[i]
        m = hv[i]
        agent_hist[slot, -hh.shape[0]:] = np.where(m[:, None], hh, 0.0)
        hist_valid[slot, -hh.shape[0]:] = m
        agent_feat[slot, 0] = radii[i]
        agent_feat[slot, 1:3] = vel[i]
        agent_feat[slot, 3 + int(classes[i])] = 1.0
        valid[slot] = True
        slot_ids[slot] = i
        start[slot + 1] = pos[i]
    cells = grid_points(spec)
    sdf = np.clip(static_distance(cells, np.asarray(segments, float) @ rot.T if len(segments) else segments,
                                  rotate_discs(discs, rot)), -SDF_CLIP, SDF_CLIP) / SDF_CLIP
    grid = sdf.reshape(spec.grid, spec.grid).astype(np.float32)
    cond = Condition(ego, agent_hist, hist_valid, agent_feat, valid, grid, slot_ids, start,
                     dropped=max(n - spec.n_max, 0))
    return cond, rot


def rotate_discs(discs: np.ndarray, rot: np.ndarray) -> np.ndarray:
    """Discs (D, 3) [m] with their centres rotated by ``rot`` (2, 2); radii unchanged."""
    discs = np.asarray(discs, float).reshape(-1, 3)
    if not len(discs):
        return discs
    out = discs.copy()
    out[:, :2] = discs[:, :2] @ rot.T
    return out


def stack_conditions(conds: list[Condition]) -> dict[str, np.ndarray]:
    """Batch conditions into arrays with a leading batch axis (the model's input dict)."""
    return {
        "ego": np.stack([c.ego for c in conds]),
        "agent_hist": np.stack([c.agent_hist for c in conds]),
        "hist_valid": np.stack([c.hist_valid for c in conds]),
        "agent_feat": np.stack([c.agent_feat for c in conds]),
        "valid": np.stack([c.valid for c in conds]),
        "grid": np.stack([c.grid for c in conds]),
    }
