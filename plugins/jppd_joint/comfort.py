"""Comfortable braking: the command's deceleration capped unless the cap makes the next second worse.

Each cycle the planner draws fresh samples, and the command of the selected one can ask for a
velocity far below the current one; the actuator then brakes at its limit, and every such cycle
is a hard brake (EVALUATION.md: deceleration along the velocity above 0.7 x ``max_accel``). The
teacher the model imitates brakes like that too (docs/results/jppd.md, "The teacher").

``comfortable_velocity`` keeps the command's change across the current velocity and caps its
decrease along it at ``comfort`` x ``max_accel`` x dt, but only if the capped command is as safe
as the raw one over a short look-ahead: both are rolled out as the actuator would track them
(the raw one at ``max_accel``, the capped one at the comfortable rate) against the tracks'
constant-velocity futures and the static geometry, and the cap is taken only when its smallest
surface clearance stays above ``margin`` or is no smaller than the raw command's. So a brake
that buys clearance is never softened; one that buys nothing is.
"""

from __future__ import annotations

from typing import Callable

import numpy as np


def rollout(v0: np.ndarray, target: np.ndarray, rate: float, dt: float, steps: int) -> np.ndarray:
    """(steps, 2) [m] positions from the origin of a body at velocity ``v0`` (2,) [m/s] that
    moves its velocity towards ``target`` (2,) by at most ``rate`` * dt [m/s] per step."""
    out = np.empty((steps, 2))
    v, p = np.asarray(v0, float).copy(), np.zeros(2)
    for k in range(steps):
        dv = target - v
        n = float(np.hypot(*dv))
        v = target.copy() if n <= rate * dt else v + dv * (rate * dt / n)
        p = p + v * dt
        out[k] = p
    return out


def min_clearance(path: np.ndarray, track_pos: np.ndarray, track_vel: np.ndarray, radii: np.ndarray,
                  robot_radius: float, dt: float, static_distance: Callable[[np.ndarray], np.ndarray]) -> float:
    """Smallest surface clearance [m] of ``path`` (K, 2) against the tracks (C, 2) moving at their
    velocities (C, 2) and the static geometry (``static_distance``: (K, 2) -> (K,) distance [m] of
    each point to the nearest static surface)."""
    k = np.arange(1, len(path) + 1)[:, None, None] * dt
    if len(track_pos):
        futures = track_pos[None] + track_vel[None] * k  # (K, C, 2)
        people = float((np.linalg.norm(path[:, None] - futures, axis=-1) - radii[None] - robot_radius).min())
    else:
        people = np.inf
    return min(people, float(static_distance(path).min()) - robot_radius)


def comfortable_velocity(v0: np.ndarray, command: np.ndarray, max_accel: float, comfort: float,
                         dt: float, steps: int, margin: float,
                         clearance: Callable[[np.ndarray], float]) -> tuple[np.ndarray, bool]:
    """(velocity (2,) [m/s], capped): the command with its deceleration along ``v0`` capped at
    ``comfort`` x ``max_accel``, or ``command`` itself (False) when it brakes no harder or the cap
    is less safe.

    ``clearance`` maps a (steps, 2) path to its smallest surface clearance [m] (``min_clearance``).
    """
    v0 = np.asarray(v0, float)
    command = np.asarray(command, float)
    speed = float(np.hypot(*v0))
    if speed < 1e-6:
        return command, False
    along = v0 / speed
    dv = command - v0
    drop = -float(dv @ along)  # [m/s] decrease of the speed along the current motion
    cap = comfort * max_accel * dt
    if drop <= cap:
        return command, False
    capped_target = command + along * (drop - cap)  # the same change across the motion, a gentler one along it
    soft = clearance(rollout(v0, command, comfort * max_accel, dt, steps))
    if soft < margin and soft < clearance(rollout(v0, command, max_accel, dt, steps)):
        return command, False
    return capped_target, True


__all__ = ["comfortable_velocity", "min_clearance", "rollout"]
