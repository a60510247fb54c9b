"""Social force reactive motion for simulated participants, vectorised over agents.

Model: the social force model of Helbing & Molnar, "Social force model for pedestrian dynamics",
Phys. Rev. E 51, 4282 (1995) (driving term, exponential wall potential, their agent parameters),
with the elliptical interaction of *specification II* of Johansson, Helbing & Shukla,
"Specification of the social force pedestrian model by evolutionary adjustment to video tracking
data", Adv. Complex Syst. 10, 271 (2007): the ellipse around j stretches along the *relative*
velocity, so an approach is anticipated whoever moves (HM1995's specification I uses j's own
velocity and lets a fast walker run into a standing person). The anisotropy is the continuous
field-of-view weight ``lambda + (1 - lambda) (1 + cos phi) / 2`` of Helbing et al. (2000) as used
by Johansson et al. (2007). Per agent i, in [m/s^2]:

    a_i = (v0_i - v_i) / tau                                       driving term (v0 = preferred)
        + sum_j w_ij * (V0 / sigma) exp(-b_ij / sigma) grad b_ij   other agents
        + sum_s (U0 / R) exp(-c_is / R) n_is                       walls and prop edges

- ``2 b_ij = sqrt((|g| + |g - y|)^2 - |y|^2)`` with ``y = (v_j - v_i) * step_time``. The published
  models treat people as points; to respect the radii, ``g`` is the *gap* vector, the centre
  offset ``x_i - x_j`` shortened by ``r_i + r_j``, so for equal velocities ``b`` is the edge-to-edge
  clearance and the push at contact is ``V0 / sigma``. ``grad b`` is taken with respect to ``g``.
- ``phi_ij`` is the angle between i's desired direction and the direction to j: someone straight
  behind weighs ``lambda`` (HM1995's c = 0.5).
- ``c_is`` is the clearance from i's disc to segment s (0 when overlapping: the push saturates at
  ``U0 / R``), ``n_is`` the unit vector from the segment's closest point to i.

Integration: one explicit Euler step of length ``dt``, then the speed is clipped to the limit.
Beyond ``cutoff`` (centre distance for agents, distance to the segment for walls), or where
``perceives`` / ``segment_visible`` is False, a term is exactly 0.0 (selected, never
multiplied), so an unperceived agent and one far away give bit-identical results; row sums run
over (N, N) arrays whose shape does not depend on who is perceived.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from jppd_core.sim.agents import agent_arrays
from jppd_core.sim.geometry import segment_terms

# Below this a direction is undefined (coincident points, the ridge of an ellipse).
_TINY = 1e-9


@dataclass(frozen=True)
class SocialForceParams:
    """Social force parameters (see the module docstring for the equations)."""

    relaxation_time: float = 0.5  # tau [s] to reach the preferred velocity (HM1995)
    agent_strength: float = 2.1  # V0 [m^2/s^2] (HM1995); the push at contact is V0 / sigma = 7 m/s^2
    agent_range: float = 0.3  # sigma [m] (HM1995)
    step_time: float = 2.0  # [s] Delta t stretching the ellipse along the relative velocity (HM1995)
    anisotropy: float = 0.5  # lambda in [0, 1]: weight of an agent straight behind (HM1995's c)
    # U0 [m^2/s^2] and R [m] of the wall potential. HM1995's 10 and 0.2 are for point walkers;
    # on the clearance of a disc they hold everyone >= 0.5 m off walls, which leaves no room to
    # pass in a 1.8 m corridor. 2 and 0.1 let two walkers pass there and still stop a 1.8 m/s
    # walker heading straight at a wall about 0.1 m short of it (benchmarks/README.md).
    wall_strength: float = 2.0
    wall_range: float = 0.1
    cutoff: float = 4.0  # [m] hard range of every interaction
    # Cap of |grad b| [-], unbounded at the tip of the ellipse (a cusp of the potential), where a
    # single Euler step would otherwise see an arbitrarily large push.
    max_gradient: float = 3.0


def social_force_velocities(
    positions: np.ndarray,
    velocities: np.ndarray,
    radii: np.ndarray,
    pref_velocities: np.ndarray,
    max_speeds: np.ndarray,
    perceives: np.ndarray,
    dt: float,
    segments: np.ndarray | None = None,
    segment_visible: np.ndarray | None = None,
    params: SocialForceParams = SocialForceParams(),
    active: np.ndarray | None = None,
    rows: np.ndarray | None = None,
) -> np.ndarray:
    """New social-force velocities of N agents after one decision period.

    Args:
        positions: (N, 2) [m] agent centres.
        velocities: (N, 2) [m/s] current velocities.
        radii: (N,) [m].
        pref_velocities: (N, 2) [m/s] preferred velocities (desired direction times desired speed).
        max_speeds: (N,) [m/s] speed limits (>= 0).
        perceives: (N, N) bool, ``perceives[i, j]``: agent i reacts to agent j (diagonal ignored).
        dt: [s] decision period, the Euler step.
        segments: (S, 2, 2) [m] static wall and prop edges, or None.
        segment_visible: (N, S) bool, segments agent i takes into account; None: all.
        params: model parameters.
        active: (N,) bool rows to compute; inactive rows keep their velocity and exert no force.
            None: all active.
        rows: (N,) bool, compute only the active rows also set here (the others keep their
            velocity but still exert their forces). Each row's result is the same with or
            without it. None: every active row.

    Returns:
        (N, 2) [m/s] new velocities, ``|v_i| <= max_speeds[i]`` for active rows.

    Raises:
        ValueError: a non-positive period, time constant or range, or mismatched array shapes.
    """
    p = params
    if not (dt > 0.0 and p.relaxation_time > 0.0 and p.agent_range > 0.0 and p.wall_range > 0.0):
        raise ValueError(
            "social_force_velocities: dt, relaxation_time, agent_range and wall_range must be > 0, "
            f"got {dt}, {p.relaxation_time}, {p.agent_range}, {p.wall_range}"
        )
    a = agent_arrays(positions, velocities, radii, pref_velocities, max_speeds, active)
    pos, vel, rad, pref, vmax, act, n = a.pos, a.vel, a.rad, a.pref, a.vmax, a.act, a.n
    out = vel.copy()
    if n == 0 or not act.any():
        return out

    agents = act.nonzero()[0]  # everyone who exerts a force
    todo = act if rows is None else act & np.asarray(rows, dtype=bool).reshape(n)
    rows = todo.nonzero()[0]
    if not rows.size:
        return out
    pos_a, vel_a, rad_a, pref_a, vmax_a = pos[rows], vel[rows], rad[rows], pref[rows], vmax[rows]
    perc_all = np.asarray(perceives, dtype=bool).reshape(n, n)
    if agents.size == n:  # everyone active: the agents are the rows of the inputs themselves
        me, perc_a, pos_f, vel_f, rad_f = rows, perc_all[rows], pos, vel, rad
    else:
        me = np.searchsorted(agents, rows)  # each row's own column among the agents
        perc_a, pos_f, vel_f, rad_f = perc_all[rows[:, None], agents], pos[agents], vel[agents], rad[agents]

    ax = (pref_a[:, 0] - vel_a[:, 0]) / p.relaxation_time
    ay = (pref_a[:, 1] - vel_a[:, 1]) / p.relaxation_time
    fx, fy = _agent_forces(pos_f, vel_f, rad_f, pref_a, perc_a, me, p)
    ax, ay = ax + fx, ay + fy
    if segments is not None and len(segments):
        seg = np.asarray(segments, dtype=np.float64).reshape(-1, 2, 2)
        vis = None if segment_visible is None else np.asarray(segment_visible, dtype=bool).reshape(n, -1)[rows]
        wx, wy = _wall_forces(pos_a, rad_a, seg, vis, p)
        ax, ay = ax + wx, ay + wy

    vx = vel_a[:, 0] + dt * ax
    vy = vel_a[:, 1] + dt * ay
    vx, vy = _clip_speed(vx, vy, vmax_a)
    out[rows, 0] = vx
    out[rows, 1] = vy
    return out


def _agent_forces(pos, vel, rad, pref, perceives, me, p: SocialForceParams):
    """Sum over perceived neighbours of the weighted elliptical repulsion; (M,), (M,) [m/s^2].

    pos, vel, rad: the A agents; pref (M, 2) and perceives (M, A) of the M rows computed, ``me``
    (M,) each row's own index among the agents. The terms are computed for the used pairs only
    and summed over (M, A) rows that hold 0.0 elsewhere.
    """
    m = me.shape[0]
    a = pos.shape[0]
    pos_m = pos[me]
    rx = pos_m[:, None, 0] - pos[None, :, 0]  # from j to i
    ry = pos_m[:, None, 1] - pos[None, :, 1]
    dist = np.sqrt(rx * rx + ry * ry)
    use = perceives & (dist < p.cutoff)
    use.ravel()[np.arange(m) * a + me] = False
    if not use.any():
        return np.zeros(m), np.zeros(m)
    ri, j = use.nonzero()  # the pairs used, row-major
    at = ri * a + j
    mi = me[ri]
    dist, rx, ry = dist.ravel()[at], rx.ravel()[at], ry.ravel()[at]
    has_dir = dist > _TINY
    if has_dir.all():
        ex, ey = rx / dist, ry / dist
    else:
        d_safe = np.where(has_dir, dist, 1.0)
        # Exactly coincident agents split along x by index, each the opposite way.
        ex = np.where(has_dir, rx / d_safe, np.where(mi < j, -1.0, 1.0))
        ey = np.where(has_dir, ry / d_safe, 0.0)
    gap = np.maximum(dist - (rad[mi] + rad[j]), 0.0)
    gx, gy = gap * ex, gap * ey
    y = (vel[j] - vel[mi]) * p.step_time
    yx, yy = y[:, 0], y[:, 1]

    hx, hy = gx - yx, gy - yy
    h = np.sqrt(hx * hx + hy * hy)
    s = gap + h
    b = 0.5 * np.sqrt(np.maximum(s * s - (yx * yx + yy * yy), 0.0))
    # grad_g b = s / (4 b) (g/|g| + h/|h|); where that is 0/0 (touching, on the ridge of the
    # ellipse, at the tip of j's step) push straight apart.
    regular = (b > _TINY) & (h > _TINY) & (gap > _TINY)
    if regular.all():
        k = s / (4.0 * b)
        grad_x = k * (ex + hx / h)
        grad_y = k * (ey + hy / h)
    else:
        h_safe = np.where(regular, h, 1.0)
        b_safe = np.where(regular, b, 1.0)
        k = s / (4.0 * b_safe)
        grad_x = np.where(regular, k * (ex + hx / h_safe), ex)
        grad_y = np.where(regular, k * (ey + hy / h_safe), ey)
    g_norm = np.sqrt(grad_x * grad_x + grad_y * grad_y)
    over = g_norm > p.max_gradient
    if over.any():
        cap = np.where(over, p.max_gradient / np.where(over, g_norm, 1.0), 1.0)
        grad_x, grad_y = grad_x * cap, grad_y * cap

    # Anisotropy: cos of the angle between i's desired direction and the direction to j (-e).
    sp = np.sqrt(pref[:, 0] * pref[:, 0] + pref[:, 1] * pref[:, 1])
    moving = sp > _TINY
    sp_safe = np.where(moving, sp, 1.0)
    cos_phi = -(ex * (pref[:, 0] / sp_safe)[ri] + ey * (pref[:, 1] / sp_safe)[ri])
    lam = p.anisotropy
    weight = np.where(moving[ri], lam + (1.0 - lam) * (1.0 + cos_phi) * 0.5, 1.0)

    mag = weight * (p.agent_strength / p.agent_range) * np.exp(-b / p.agent_range)
    fx = np.zeros(m * a)
    fy = np.zeros(m * a)
    fx[at] = mag * grad_x
    fy[at] = mag * grad_y
    return fx.reshape(m, a).sum(axis=1), fy.reshape(m, a).sum(axis=1)


def _wall_forces(pos, rad, seg, vis, p: SocialForceParams):
    """Sum over visible segments within the cutoff of the exponential wall push; (M,), (M,).

    Computed for the (agent, segment) pairs used only, summed over (M, S) rows holding 0.0 elsewhere.
    """
    ax, ay, abx, aby, ab_safe, has_len, all_len = segment_terms(seg)
    px, py = pos[:, 0, None], pos[:, 1, None]
    t = ((px - ax) * abx + (py - ay) * aby) / ab_safe
    t = (t if all_len else np.where(has_len, t, 0.0)).clip(0.0, 1.0)
    nx = px - (ax + t * abx)  # from the closest point to the agent
    ny = py - (ay + t * aby)
    d = np.sqrt(nx * nx + ny * ny)
    # An agent centred exactly on a segment has no side to be pushed to.
    use = (d < p.cutoff) & (d > _TINY)
    if vis is not None:
        use &= vis
    m, n_seg = d.shape
    if not use.any():
        return np.zeros(m), np.zeros(m)
    ri, _ = use.nonzero()
    at = use.ravel().nonzero()[0]
    d, nx, ny = d.ravel()[at], nx.ravel()[at], ny.ravel()[at]
    # The push saturates at contact (as the agent term does at b = 0), so a deep overlap cannot
    # overflow the exponential.
    clearance = np.maximum(d - rad[ri], 0.0)
    mag = (p.wall_strength / p.wall_range) * np.exp(-clearance / p.wall_range)
    fx = np.zeros(m * n_seg)
    fy = np.zeros(m * n_seg)
    fx[at] = mag * (nx / d)
    fy[at] = mag * (ny / d)
    return fx.reshape(m, n_seg).sum(axis=1), fy.reshape(m, n_seg).sum(axis=1)


def _clip_speed(vx: np.ndarray, vy: np.ndarray, vmax: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Scale rows faster than ``vmax`` back onto the limit, never one ulp above it."""
    sp = np.sqrt(vx * vx + vy * vy)
    over = sp > vmax
    scale = np.where(over, vmax / np.where(over, sp, 1.0), 1.0)
    vx2, vy2 = vx * scale, vy * scale
    still = np.sqrt(vx2 * vx2 + vy2 * vy2) > vmax
    scale = np.where(still, scale * (1.0 - 4.0 * np.finfo(np.float64).eps), scale)
    return vx * scale, vy * scale
