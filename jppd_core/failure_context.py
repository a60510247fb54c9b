"""What a failed episode's record says about how it failed (``failure_context``; docs/metrics.md).

Observes a finished episode, never steers it. For a collision or a timeout, ``failure_context``
returns a small JSON-safe dict of facts read from the ``EpisodeHistory`` (and, for a contact with
a prop, the played scenario's props), enough for ``benchmarks/failure_cases.py`` to name a
dominant cause from the records alone:

* who was touched and how it moved relative to the robot (``relative_heading_deg``);
* how long the participant touched had been in line of sight and range before contact
  (``visible_s``, ``first_visible_s``), or how long since it was last seen (``lost_s``);
* its rank by clearance among the participants the robot could see, at 0, 0.5, ..., 3 s before
  contact (``clearance_rank``): a planner with ``n`` slots filled smallest clearance first (JPPD's
  rule) left it out when its rank was above ``n``;
* how long before contact it last turned round sharply (``reversal_s``);
* for a prop: its shape, and whether the robot touched a corner rather than a face.

Times are seconds before the contact (the last recorded state), distances metres. Successful
episodes get None, so their records stay as they were.
"""

from __future__ import annotations

import math
from typing import Any, Sequence

import numpy as np

from jppd_core import config
from jppd_core.history import EpisodeHistory

RANK_OFFSETS_S = (0.0, 0.5, 1.0, 1.5, 2.0, 2.5, 3.0)  # [s] before contact, where ranks are sampled
REVERSAL_WINDOW_S = 0.3  # [s] a turn must complete within this to count as a sudden reversal
REVERSAL_COS = -0.5  # velocities before and after a reversal are more than 120 deg apart
# [m/s] both velocities at least this fast: turning +0.4 -> -0.4 m/s within 0.3 s takes over
# 2.6 m/s^2, beyond the simulated people's 1.5 m/s^2, so an easing turn (or a stop and restart) is none
REVERSAL_MIN_SPEED = 0.4
MOVING_SPEED = 0.1  # [m/s] slower than this, a body has no heading
CORNER_TOL_M = 0.02  # [m] contact point this close to a vertex: a corner contact


def failure_context(h: EpisodeHistory, props: Sequence[Any] = ()) -> dict[str, Any] | None:
    """Facts about a failed episode, or None when it succeeded.

    Args:
        h: the recorded episode.
        props: the played scenario's ``world.props`` (config prop models), to describe a contact
            with a prop; a contact with a wall or an unknown prop has ``static.shape`` ``wall``.
    Returns:
        ``{"outcome", "robot_speed", "goal_distance_m", "visible_count_max", "participant",
        "class", "relative_heading_deg", "visible_s", "first_visible_s", "lost_s",
        "clearance_rank", "reversal_s", "static"}``; participant fields are None unless the robot
        touched a participant, ``static`` None unless it touched a prop or wall.
    """
    if h.outcome == "success":
        return None
    end = len(h.times) - 1
    visible = [set(np.asarray(v, dtype=np.int64).tolist()) for v in h.visible_ids]
    last_k = len(visible) - 1
    window = int(round(RANK_OFFSETS_S[-1] / h.control_period))
    counts = [len(v) for v in visible[max(0, last_k - window):]]
    out: dict[str, Any] = {
        "outcome": h.outcome,
        "robot_speed": _r(np.linalg.norm(h.robot_velocities[end])),
        "goal_distance_m": _r(np.linalg.norm(h.robot_positions[end] - np.asarray(h.goal))),
        "visible_count_max": max(counts) if counts else 0,
        "participant": None, "class": None, "relative_heading_deg": None, "visible_s": None,
        "first_visible_s": None, "lost_s": None, "clearance_rank": None, "reversal_s": None,
        "static": None,
    }
    who = (h.collision_with or "") if h.outcome == "collision" else ""
    if who.startswith("participant:"):
        i = int(who.split(":", 1)[1])
        out.update(_participant_facts(h, i, visible))
    elif who == "static":
        out["static"] = _static_contact(h.robot_positions[end], h.robot_radius, props)
    return out


def _r(x: Any, nd: int = 3) -> float | None:
    x = float(x)
    return round(x, nd) if math.isfinite(x) else None


def _participant_facts(h: EpisodeHistory, i: int, visible: list[set[int]]) -> dict[str, Any]:
    dt = h.control_period
    last_k = len(visible) - 1
    seen = [i in v for v in visible]
    run = 0  # cycles of the visible run that reaches the last cycle
    while run <= last_k and seen[last_k - run]:
        run += 1
    first = next((k for k, s in enumerate(seen) if s), None)
    last_seen = next((k for k in range(last_k, -1, -1) if seen[k]), None)
    clear = np.asarray(h.min_clearance_per_cycle, dtype=np.float64)
    ranks = []
    for off in RANK_OFFSETS_S:
        k = last_k - int(round(off / dt))
        if k < 0 or not seen[k]:
            ranks.append(None)
            continue
        ids = np.fromiter(visible[k], dtype=np.int64)
        ranks.append(int(np.count_nonzero(clear[k, ids] < clear[k, i])) + 1)
    return {
        "participant": i,
        "class": h.participant_classes[i] if i < len(h.participant_classes) else None,
        "relative_heading_deg": _relative_heading(h, i),
        "visible_s": _r(run * dt),
        "first_visible_s": None if first is None else _r((last_k - first + 1) * dt),
        "lost_s": None if last_seen is None or last_seen == last_k else _r((last_k - last_seen) * dt),
        "clearance_rank": ranks,
        "reversal_s": reversal_before(h.times, h.participants.velocities[:, i], h.participants.active[:, i]),
    }


def _relative_heading(h: EpisodeHistory, i: int) -> float | None:
    """[deg] angle between the participant's and the robot's velocity at contact: 180 head-on."""
    vp = np.asarray(h.participants.velocities[-1, i], dtype=np.float64)
    vr = np.asarray(h.robot_velocities[-1], dtype=np.float64)
    sp, sr = float(np.linalg.norm(vp)), float(np.linalg.norm(vr))
    if sp < MOVING_SPEED or sr < MOVING_SPEED:
        return None
    return _r(math.degrees(math.acos(max(-1.0, min(1.0, float(vp @ vr) / (sp * sr))))), 1)


def reversal_before(times: np.ndarray, vel: np.ndarray, active: np.ndarray) -> float | None:
    """[s] from the last sudden reversal of one body to the last state, or None if it never reversed.

    A reversal completes at state row k when some row j in (k - w, k), ``w`` the rows in
    ``REVERSAL_WINDOW_S``, moved at least ``REVERSAL_MIN_SPEED`` in a direction more than 120 deg
    from row k's (same speed floor), the body active at both; the reversal is dated by the first
    row of such a run of rows.

    Args:
        times: (T + 1,) [s]; vel: (T + 1, 2) [m/s]; active: (T + 1,) bool.
    """
    v = np.asarray(vel, dtype=np.float64)
    speed = np.linalg.norm(v, axis=1)
    ok = np.asarray(active, dtype=bool) & (speed >= REVERSAL_MIN_SPEED)
    dt = float(times[1] - times[0]) if len(times) > 1 else 1.0
    w = max(1, int(math.floor(REVERSAL_WINDOW_S / dt + 1e-9)))

    def turned(k: int) -> bool:
        return bool(ok[k]) and any(ok[j] and float(v[j] @ v[k]) < REVERSAL_COS * speed[j] * speed[k]
                                   for j in range(max(0, k - w), k))

    k = next((k for k in range(len(v) - 1, 0, -1) if turned(k)), None)
    if k is None:
        return None
    while k > 1 and turned(k - 1):  # the rows after one turn all see it: date it by the first
        k -= 1
    return _r(times[-1] - times[k])


def _static_contact(p: np.ndarray, radius: float, props: Sequence[Any]) -> dict[str, Any]:
    """The prop the robot (centre ``p``, ``radius`` [m]) touches, and whether at a corner.

    Returns ``{"shape": "box" | "polygon" | "disc" | "wall", "prop": index | None, "corner": bool
    | None}``: the prop nearest to the robot's edge if one is within 5 cm of it, else a wall.
    """
    best: tuple[float, dict[str, Any]] = (0.05, {"shape": "wall", "prop": None, "corner": None})
    for idx, prop in enumerate(props):
        if isinstance(prop, config.DiscProp):
            gap = float(np.linalg.norm(p - np.asarray(prop.center))) - prop.radius - radius
            fact = {"shape": "disc", "prop": idx, "corner": False}
        else:
            verts = _vertices(prop)
            q = _closest_on_polygon(p, verts)
            gap = float(np.linalg.norm(p - q)) - radius
            corner = bool(np.min(np.linalg.norm(verts - q, axis=1)) <= CORNER_TOL_M)
            fact = {"shape": prop.shape, "prop": idx, "corner": corner}
        if gap < best[0]:
            best = (gap, fact)
    return best[1]


def _vertices(prop: Any) -> np.ndarray:
    """(V, 2) [m] a box's or polygon's corners, in order."""
    if isinstance(prop, config.BoxProp):
        (x0, y0), (x1, y1) = prop.min, prop.max
        return np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]], dtype=np.float64)
    return np.asarray(prop.vertices, dtype=np.float64)


def _closest_on_polygon(p: np.ndarray, verts: np.ndarray) -> np.ndarray:
    """The point of the polygon's boundary closest to ``p`` (2,) [m]."""
    a, b = verts, np.roll(verts, -1, axis=0)
    ab = b - a
    t = np.clip(np.sum((p - a) * ab, axis=1) / np.maximum(np.sum(ab * ab, axis=1), 1e-12), 0.0, 1.0)
    q = a + t[:, None] * ab
    return q[int(np.argmin(np.linalg.norm(q - p, axis=1)))]
