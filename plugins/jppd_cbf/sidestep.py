"""Stepping out of the path of someone closing in from behind (``cbf_qp``'s ``sidestep_*`` parameters).

Why: when the tracks go stale the filter brakes (SAFETY.md rule 5). A person walking close behind
the robot, a little faster than it, then runs into its back before it has stopped (safety campaign
v7, figure 5: seeds 89 and 422). From that state no command helps: the follower's barrier asks the
robot to move away faster than braking allows, so the state must not arise. People step out of
the path of someone overtaking them, and so does the filter: the target of its QP (the command it
stays closest to) is the nominal plus a sideways velocity away from the follower's path. The
barriers still decide what is safe, so the sidestep never pushes into a wall or another person;
it is a preference, not a constraint, and never counts as a barrier violation.

Who qualifies (planning frame, robot centre at the origin): participant ``j`` at ``q`` walking at
``w`` (speed ``s >= MIN_SPEED``, heading ``e = w / s``) with the robot ahead of it (``a = -q . e >
0``), the robot moving the same way (``v . e > 0``: being overtaken, not a head-on encounter,
which the barriers handle), closing (``c = s - v . e >= min_closing``), inside its path (lateral
offset ``l = e x (-q)``, ``|l| < R = r_robot + r_j + clearance``) and due soon (``(a - r_robot -
r_j) / c <= horizon``). The most urgent one (shortest time) sets the sidestep: a velocity
``min(gain (R - |l|), max_speed)`` along the side the robot already leans to (``sign(l)``; the
follower's right where it is exactly behind), of which the nominal's own component on that side
counts.
"""

from __future__ import annotations

import numpy as np

from jppd_cbf.barriers import row_norms

MIN_SPEED = 0.2  # [m/s] slower participants are not overtaking anyone


def sidestep(positions: np.ndarray, velocities: np.ndarray, radii: np.ndarray, robot_radius: float,
             robot_velocity: np.ndarray, target: np.ndarray, horizon: float, clearance: float, gain: float,
             max_speed: float, min_closing: float) -> np.ndarray:
    """The velocity to add to the QP's target, ``(2,)`` [m/s] (zeros when nobody qualifies).

    positions, velocities: ``(N, 2)`` [m, m/s] of the tracked participants in the planning frame
    (robot centre at the origin); radii: ``(N,)`` [m]; robot_velocity, target: ``(2,)`` [m/s], the
    robot's velocity now and the nominal (of the robot centre).
    """
    shift = np.zeros(2)
    if horizon <= 0.0 or len(radii) == 0:
        return shift
    q = np.asarray(positions, dtype=np.float64)
    w = np.asarray(velocities, dtype=np.float64)
    speed = row_norms(w)
    moving = speed >= MIN_SPEED
    e = w / np.where(moving, speed, 1.0)[:, None]
    along = -np.einsum("ij,ij->i", q, e)  # robot's distance ahead of j along j's heading [m]
    lateral = e[:, 0] * -q[:, 1] - e[:, 1] * -q[:, 0]  # robot's signed offset from j's path (left +) [m]
    with_them = e @ robot_velocity
    closing = speed - with_them
    reach = np.asarray(radii, dtype=np.float64) + robot_radius
    wide = reach + clearance
    time = np.maximum(along - reach, 0.0) / np.maximum(closing, min_closing)
    qualifies = (moving & (along > 0.0) & (with_them > 0.0) & (closing >= min_closing)
                 & (np.abs(lateral) < wide) & (time <= horizon))
    if not qualifies.any():
        return shift
    j = int(qualifies.nonzero()[0][np.argmin(time[qualifies])])
    side = 1.0 if lateral[j] > 0.0 else -1.0
    normal = side * np.array([-e[j, 1], e[j, 0]])  # unit, away from j's path
    wanted = min(gain * (wide[j] - abs(lateral[j])), max_speed)
    return max(wanted - float(normal @ target), 0.0) * normal
