"""ORCA reactive motion for simulated participants, vectorised over agents.

The algorithm is that of van den Berg, Guy, Lin & Manocha, "Reciprocal n-body collision
avoidance" (ISRR 2011), as implemented in the RVO2 library (``Agent::computeNewVelocity``):

1. one ORCA half-plane per neighbour (the ``max_neighbours`` nearest perceived agents), with the
   collision case (``dist < combined radius``) projected on the cut-off circle of the decision
   period ``dt``; the half-plane is shifted by ``responsibility[i, j] * u`` (RVO2 uses 0.5);
2. static half-planes first, then agent half-planes, into the 2D incremental linear program
   ``linearProgram2`` (closest velocity to the preferred one inside the max-speed disc);
3. when that is infeasible, ``linearProgram3``: the velocity minimising the largest violation of
   the agent half-planes while the static half-planes stay hard.

Static obstacles are loose segments (no polygon adjacency), so instead of RVO2's obstacle
velocity obstacles each nearby visible segment gives one half-plane: with ``c`` the closest
point of the segment, ``d = |c - p|`` and ``n = (c - p) / d``, the constraint is
``v . n <= (d - r) / static_time_horizon``. The whole segment lies in ``{x : (x - p) . n >= d}``
(projection onto a convex set), so for any velocity satisfying it the disc of radius ``r``
cannot touch the segment within ``static_time_horizon``; tangential motion stays free, so agents
slide along walls. An agent already in contact (``d < r``) uses ``(d - r) / dt``: it must get
out within one decision period, as RVO2 does for agent overlaps.

Vectorisation: the incremental LPs are run for all agents at once. Each agent's constraints sit
in one row of padded (M, L) arrays with a validity mask (static lines in the leading columns).
``linearProgram1``'s interval on a line depends on the lines only, so it is computed for every
line of every row in one (M, L, L) pass (the scan over earlier lines is a masked min/max: exact
and order independent); the incremental loops then let each row jump to its own next violated
line, so Python iterates once per violation of the worst row, not once per line. Rows are
updated with ``np.where`` only. Every row therefore performs exactly the floating-point
operations of the scalar algorithm on its own lines, whatever the other rows hold or how wide the
padding is. Two guarantees follow: results equal a scalar RVO2 port to rounding (the tests check
1e-9), and an agent that is not perceived, or not among the nearest perceived, has no influence
at all (not even through a signed zero or a NaN in a masked slot). No reduction here is a
floating-point sum, and nothing goes through BLAS.

Symmetry: like RVO2, two agents on exactly collinear head-on courses slow down face to face
instead of passing (the velocity obstacle has no preferred side); RVO2's examples perturb the
preferred velocities slightly, and the simulator's behaviours should do the same (seeded).
"""

from __future__ import annotations

import numpy as np

from jppd_core.sim.agents import agent_arrays

# RVO_EPSILON: below this |det| two lines count as parallel.
_PARALLEL_EPS = 1e-5
# A cut-off-centre offset this small has no direction of its own (coincident agents).
_TINY = 1e-12


def orca_velocities(
    positions: np.ndarray,
    velocities: np.ndarray,
    radii: np.ndarray,
    pref_velocities: np.ndarray,
    max_speeds: np.ndarray,
    perceives: np.ndarray,
    responsibility: np.ndarray,
    time_horizon: float,
    dt: float,
    segments: np.ndarray | None = None,
    segment_visible: np.ndarray | None = None,
    static_time_horizon: float = 1.0,
    max_neighbours: int = 10,
    active: np.ndarray | None = None,
    rows: np.ndarray | None = None,
) -> np.ndarray:
    """New ORCA velocities of N agents for one decision period.

    Args:
        positions: (N, 2) [m] agent centres.
        velocities: (N, 2) [m/s] current velocities.
        radii: (N,) [m].
        pref_velocities: (N, 2) [m/s] preferred velocities.
        max_speeds: (N,) [m/s] speed limits (>= 0).
        perceives: (N, N) bool, ``perceives[i, j]``: agent i reacts to agent j (diagonal ignored).
        responsibility: (N, N) in [0, 1], share of the avoidance agent i takes for the pair
            (i, j): 0.5 reciprocal, 1.0 when j does not react; 0 keeps a half-plane through
            i's current velocity (i does not make the situation worse).
        time_horizon: [s] horizon of the agent velocity obstacles (> 0).
        dt: [s] decision period, used for agents already overlapping (> 0).
        segments: (S, 2, 2) [m] static wall and prop edges, or None.
        segment_visible: (N, S) bool, segments agent i takes into account; None: all.
        static_time_horizon: [s] an agent may not reach a segment sooner than this (> 0).
        max_neighbours: nearest perceived agents used per agent.
        active: (N,) bool rows to compute; inactive rows keep their velocity and are nobody's
            neighbour. None: all active.
        rows: (N,) bool, compute only the active rows also set here (the others keep their
            velocity but stay everyone's potential neighbour). Each row's result is the same
            with or without it. None: every active row.

    Returns:
        (N, 2) [m/s] new velocities, ``|v_i| <= max_speeds[i]`` for active rows.

    Raises:
        ValueError: a non-positive horizon or period, or arrays of mismatched shapes.
    """
    if not (time_horizon > 0.0 and dt > 0.0 and static_time_horizon > 0.0):
        raise ValueError(
            "orca_velocities: time_horizon, dt and static_time_horizon must be > 0 [s], got "
            f"{time_horizon}, {dt}, {static_time_horizon}"
        )
    a = agent_arrays(positions, velocities, radii, pref_velocities, max_speeds, active)
    pos, vel, rad, pref, vmax, act, n = a.pos, a.vel, a.rad, a.pref, a.vmax, a.act, a.n
    out = vel.copy()
    if n == 0 or not act.any():
        return out

    agents = np.flatnonzero(act)  # everyone who can be a neighbour
    todo = act if rows is None else act & np.asarray(rows, dtype=bool).reshape(n)
    if not todo.any():
        return out
    rows_ = np.flatnonzero(todo)
    # Work only on the rows asked for; neighbours are drawn from active agents only.
    pos_a, vel_a, rad_a = pos[agents], vel[agents], rad[agents]
    pref_r, vmax_r = pref[rows_], vmax[rows_]
    perc = np.asarray(perceives, dtype=bool).reshape(n, n)[np.ix_(rows_, agents)]
    resp = np.asarray(responsibility, dtype=np.float64).reshape(n, n)[np.ix_(rows_, agents)]
    me = np.searchsorted(agents, rows_)  # each row's own column among the agents

    s_lines = _static_lines(pos[rows_], rad[rows_], vmax_r, segments, segment_visible, rows_, static_time_horizon, dt)
    a_lines = _agent_lines(pos_a, vel_a, rad_a, perc, resp, agents, me, time_horizon, dt, max_neighbours)
    px, py, dx, dy, valid = (np.concatenate([s, a], axis=1) for s, a in zip(s_lines, a_lines))
    n_static = s_lines[0].shape[1]

    vx, vy = _solve_lp(px, py, dx, dy, valid, n_static, vmax_r, pref_r[:, 0], pref_r[:, 1])
    vx, vy = _clip_speed(vx, vy, vmax_r)
    out[rows_, 0] = vx
    out[rows_, 1] = vy
    return out


# ------------------------------------------------------------------------------ constraints
def _agent_lines(
    pos: np.ndarray,
    vel: np.ndarray,
    rad: np.ndarray,
    perceives: np.ndarray,
    resp: np.ndarray,
    ids: np.ndarray,
    me: np.ndarray,
    time_horizon: float,
    dt: float,
    max_neighbours: int,
) -> tuple[np.ndarray, ...]:
    """ORCA half-planes of the nearest perceived neighbours, nearest first.

    Args: the A agents' pos, vel, rad and ids; perceives and resp (M, A) of the M rows computed;
    me (M,) each row's own index among the agents.

    Returns px, py, dx, dy (M, K) and valid (M, K); the valid ones lead each row.
    """
    m = me.shape[0]
    k_max = max(0, min(int(max_neighbours), pos.shape[0] - 1))
    cand = perceives.copy()
    cand[np.arange(m), me] = False
    if k_max == 0 or not cand.any():
        z = np.zeros((m, 0))
        return z, z, z, z, np.zeros((m, 0), dtype=bool)
    pos_m, vel_m, rad_m, ids_m = pos[me], vel[me], rad[me], ids[me]

    relx_all = pos[None, :, 0] - pos_m[:, None, 0]
    rely_all = pos[None, :, 1] - pos_m[:, None, 1]
    # Non-candidates sort last (stable: ties by index), so they never displace a candidate.
    key = np.where(cand, relx_all * relx_all + rely_all * rely_all, np.inf)
    order = np.argsort(key, axis=1, kind="stable")[:, :k_max]
    at = np.arange(m)[:, None]  # row index for gathering along axis 1 (np.take_along_axis)
    valid = cand[at, order]
    k = int(valid.sum(axis=1).max())
    order, valid = order[:, :k], valid[:, :k]

    # Masked slots get harmless stand-in geometry (far apart, at rest) so that nothing computed
    # for them can be NaN; their results are discarded below anyway.
    relx = np.where(valid, relx_all[at, order], 1.0e3)
    rely = np.where(valid, rely_all[at, order], 0.0)
    rvx = np.where(valid, vel_m[:, None, 0] - vel[order, 0], 0.0)
    rvy = np.where(valid, vel_m[:, None, 1] - vel[order, 1], 0.0)
    comb = np.where(valid, rad_m[:, None] + rad[order], 1.0)
    share = np.where(valid, resp[at, order], 0.5)
    below = ids_m[:, None] < ids[order]  # only breaks the tie of exactly coincident agents

    dist_sq = relx * relx + rely * rely
    comb_sq = comb * comb
    inv_tau = 1.0 / time_horizon
    inv_dt = 1.0 / dt
    apart = dist_sq > comb_sq

    # No collision: w from the cut-off centre relPos / tau to the relative velocity.
    wx = rvx - inv_tau * relx
    wy = rvy - inv_tau * rely
    w_sq = wx * wx + wy * wy
    dot1 = wx * relx + wy * rely
    on_cutoff = apart & (dot1 < 0.0) & (dot1 * dot1 > comb_sq * w_sq)
    w_len = np.sqrt(w_sq)
    w_len_safe = np.where(on_cutoff, w_len, 1.0)
    ux_c = wx / w_len_safe
    uy_c = wy / w_len_safe
    cut_dx, cut_dy = uy_c, -ux_c
    cut_s = comb * inv_tau - w_len

    leg = np.sqrt(np.where(apart, dist_sq - comb_sq, 0.0))
    left = (relx * wy - rely * wx) > 0.0
    dist_sq_safe = np.where(apart, dist_sq, 1.0)
    left_dx = (relx * leg - rely * comb) / dist_sq_safe
    left_dy = (relx * comb + rely * leg) / dist_sq_safe
    right_dx = -((relx * leg + rely * comb) / dist_sq_safe)
    right_dy = -((-relx * comb + rely * leg) / dist_sq_safe)
    leg_dx = np.where(left, left_dx, right_dx)
    leg_dy = np.where(left, left_dy, right_dy)
    dot2 = rvx * leg_dx + rvy * leg_dy
    leg_ux = dot2 * leg_dx - rvx
    leg_uy = dot2 * leg_dy - rvy

    # Collision: project on the cut-off circle of the decision period.
    wcx = rvx - inv_dt * relx
    wcy = rvy - inv_dt * rely
    wc_len = np.sqrt(wcx * wcx + wcy * wcy)
    has_w = wc_len > _TINY
    wc_safe = np.where(has_w, wc_len, 1.0)
    # With no direction of their own (relVel == relPos / dt) the agents separate along the
    # line of centres; exactly coincident ones split along x by index, each the opposite way.
    d_len = np.sqrt(dist_sq)
    has_d = d_len > _TINY
    d_safe = np.where(has_d, d_len, 1.0)
    fb_x = np.where(has_d, -relx / d_safe, np.where(below, 1.0, -1.0))
    fb_y = np.where(has_d, -rely / d_safe, 0.0)
    col_ux_unit = np.where(has_w, wcx / wc_safe, fb_x)
    col_uy_unit = np.where(has_w, wcy / wc_safe, fb_y)
    col_s = comb * inv_dt - wc_len

    dx = np.where(apart, np.where(on_cutoff, cut_dx, leg_dx), col_uy_unit)
    dy = np.where(apart, np.where(on_cutoff, cut_dy, leg_dy), -col_ux_unit)
    ux = np.where(apart, np.where(on_cutoff, cut_s * ux_c, leg_ux), col_s * col_ux_unit)
    uy = np.where(apart, np.where(on_cutoff, cut_s * uy_c, leg_uy), col_s * col_uy_unit)
    px = vel_m[:, None, 0] + share * ux
    py = vel_m[:, None, 1] + share * uy
    return _benign(px, py, dx, dy, valid)


def _static_lines(
    pos: np.ndarray,
    rad: np.ndarray,
    vmax: np.ndarray,
    segments: np.ndarray | None,
    segment_visible: np.ndarray | None,
    ids: np.ndarray,
    static_time_horizon: float,
    dt: float,
) -> tuple[np.ndarray, ...]:
    """One half-plane per visible segment that can bind within the speed disc, nearest first.

    Returns px, py, dx, dy (M, Q) and valid (M, Q); the valid ones lead each row.
    """
    m = pos.shape[0]
    seg = np.zeros((0, 2, 2)) if segments is None else np.asarray(segments, dtype=np.float64)
    seg = seg.reshape(-1, 2, 2)
    n_seg = seg.shape[0]
    if n_seg == 0:
        z = np.zeros((m, 0))
        return z, z, z, z, np.zeros((m, 0), dtype=bool)
    vis = (
        np.ones((m, n_seg), dtype=bool)
        if segment_visible is None
        else np.asarray(segment_visible, dtype=bool).reshape(-1, n_seg)[ids]
    )
    ax, ay = seg[:, 0, 0], seg[:, 0, 1]
    abx, aby = seg[:, 1, 0] - ax, seg[:, 1, 1] - ay
    ab_sq = abx * abx + aby * aby
    ab_safe = np.where(ab_sq > 0.0, ab_sq, 1.0)
    t = ((pos[:, None, 0] - ax) * abx + (pos[:, None, 1] - ay) * aby) / ab_safe
    t = np.clip(np.where(ab_sq > 0.0, t, 0.0), 0.0, 1.0)
    cx = (ax + t * abx) - pos[:, None, 0]
    cy = (ay + t * aby) - pos[:, None, 1]
    d = np.sqrt(cx * cx + cy * cy)
    gap = d - rad[:, None]
    bound = np.where(gap > 0.0, gap / static_time_horizon, gap / dt)
    # A half-plane that misses the open speed disc never binds; an agent centred exactly on
    # a segment has no side to be pushed to and keeps none.
    valid = vis & (d > _TINY) & (bound < vmax[:, None])
    if not valid.any():
        z = np.zeros((m, 0))
        return z, z, z, z, np.zeros((m, 0), dtype=bool)
    order = np.argsort(np.where(valid, d, np.inf), axis=1, kind="stable")
    at = np.arange(m)[:, None]  # row index for gathering along axis 1 (np.take_along_axis)
    valid = valid[at, order]
    q = int(valid.sum(axis=1).max())
    order, valid = order[:, :q], valid[:, :q]
    d = d[at, order]
    d_safe = np.where(valid, d, 1.0)
    nx = cx[at, order] / d_safe
    ny = cy[at, order] / d_safe
    b = bound[at, order]
    # Valid side of an RVO2 line is left of its direction: direction (-n_y, n_x), point b n.
    return _benign(b * nx, b * ny, -ny, nx, valid)


def _benign(px, py, dx, dy, valid) -> tuple[np.ndarray, ...]:
    """Replace masked slots by a finite unit line so no NaN or inf can appear downstream."""
    return (
        np.where(valid, px, 0.0),
        np.where(valid, py, 0.0),
        np.where(valid, dx, 1.0),
        np.where(valid, dy, 0.0),
        valid,
    )


# ------------------------------------------------------------------------ linear programs
def _solve_lp(
    px: np.ndarray,
    py: np.ndarray,
    dx: np.ndarray,
    dy: np.ndarray,
    valid: np.ndarray,
    n_static: int,
    radius: np.ndarray,
    optx: np.ndarray,
    opty: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """RVO2's linearProgram2 with the linearProgram3 fallback, for every row at once.

    Args:
        px, py, dx, dy: (M, L) line points and unit directions; a row's velocity must lie left
            of each of its valid lines.
        valid: (M, L) bool; masked slots are skipped.
        n_static: the first ``n_static`` columns are static (hard) lines, the rest agent lines.
        radius: (M,) [m/s] speed limit; optx, opty: (M,) preferred velocity.

    Returns:
        vx, vy: (M,) the LP solution per row.
    """
    rows = np.ones(px.shape[0], dtype=bool)
    rx, ry, fail = _lp2(px, py, dx, dy, valid, radius, optx, opty, False, rows)
    bad = np.flatnonzero(fail < px.shape[1])
    if bad.size:
        # Only the infeasible rows go on; every row's arithmetic is its own either way.
        sub = [a[bad] for a in (px, py, dx, dy, valid)]
        bx, by = _lp3(*sub, n_static, fail[bad], radius[bad], rx[bad], ry[bad])
        rx, ry = rx.copy(), ry.copy()
        rx[bad], ry[bad] = bx, by
    return rx, ry


def _lp1_all(px, py, dx, dy, valid, radius, optx, opty, direction_opt):
    """RVO2 linearProgram1 on every line of every row, each bounded by the valid lines before it.

    LP1's feasible interval on a line depends on the lines alone, not on the running result of
    LP2, so all of them are computed in one (M, L, L) pass. The scan over the earlier lines is a
    masked min/max (exact); tLeft only grows and tRight only shrinks, so one final check equals
    RVO2's early exit.

    Returns ok (M, L) and the optimum on each line (x, y) (M, L), meaningful where ok.
    """
    n_lines = px.shape[1]
    dot = px * dx + py * dy
    disc = dot * dot + (radius * radius)[:, None] - (px * px + py * py)
    ok = disc >= 0.0
    sq = np.sqrt(np.where(ok, disc, 0.0))
    t_left = -dot - sq
    t_right = -dot + sq
    # [row, k, m]: line m bounding line k; only m < k counts.
    denom = dx[:, :, None] * dy[:, None, :] - dy[:, :, None] * dx[:, None, :]
    numer = (dx[:, None, :] * (py[:, :, None] - py[:, None, :])
             - dy[:, None, :] * (px[:, :, None] - px[:, None, :]))
    before = valid[:, None, :] & np.tri(n_lines, n_lines, -1, dtype=bool)[None]
    par = np.abs(denom) <= _PARALLEL_EPS
    ok &= ~np.any(before & par & (numer < 0.0), axis=2)
    t = numer / np.where(par, 1.0, denom)
    bounding = before & ~par
    bounds_right = denom >= 0.0
    t_right = np.minimum(t_right, np.where(bounding & bounds_right, t, np.inf).min(axis=2, initial=np.inf))
    t_left = np.maximum(t_left, np.where(bounding & ~bounds_right, t, -np.inf).max(axis=2, initial=-np.inf))
    ok &= ~(t_left > t_right)
    if direction_opt:
        t = np.where(optx[:, None] * dx + opty[:, None] * dy > 0.0, t_right, t_left)
    else:
        t = dx * (optx[:, None] - px) + dy * (opty[:, None] - py)
        t = np.where(t < t_left, t_left, np.where(t > t_right, t_right, t))
    return ok, px + t * dx, py + t * dy


def _lp2(px, py, dx, dy, valid, radius, optx, opty, direction_opt, rows):
    """RVO2 linearProgram2 for the rows in ``rows``.

    The result only changes at a violated line, so instead of visiting every line each row
    jumps to its next violated one; the Python loop runs once per violation of the worst row.

    Returns the result (x, y) and, per row, the first line whose LP1 failed (L when none).
    """
    m, n_lines = px.shape
    if direction_opt:
        rx, ry = optx * radius, opty * radius
    else:
        o_sq = optx * optx + opty * opty
        too_fast = o_sq > radius * radius
        norm = np.where(too_fast, np.sqrt(o_sq), 1.0)
        rx = np.where(too_fast, (optx / norm) * radius, optx)
        ry = np.where(too_fast, (opty / norm) * radius, opty)
    fail = np.full(m, n_lines)
    if n_lines == 0:
        return rx, ry, fail
    todo = valid & rows[:, None]  # lines each row has still to visit
    cols = np.arange(n_lines)
    at = np.arange(m)
    lp1 = None
    while True:
        viol = todo & ((dx * (py - ry[:, None]) - dy * (px - rx[:, None])) > 0.0)
        hit = viol.any(axis=1)
        if not hit.any():
            return rx, ry, fail
        k = np.argmax(viol, axis=1)
        if lp1 is None:
            lp1 = _lp1_all(px, py, dx, dy, valid, radius, optx, opty, direction_opt)
        ok_k = lp1[0][at, k]
        upd = hit & ok_k
        rx = np.where(upd, lp1[1][at, k], rx)
        ry = np.where(upd, lp1[2][at, k], ry)
        bad = hit & ~ok_k
        fail = np.where(bad, k, fail)
        # Lines up to k are done; a failed row stops (RVO2 returns at the first failure).
        todo &= (cols[None, :] > k[:, None]) | ~hit[:, None]
        todo &= ~bad[:, None]


def _lp3(px, py, dx, dy, valid, n_static, begin, radius, rx, ry):
    """RVO2 linearProgram3 from each row's failing line ``begin``; static lines stay hard.

    Like ``_lp2``, each row jumps to its next line violated by more than the current distance;
    the rows of one pass may be at different lines k, so the projected lines of every agent line
    j are built for all j and masked to j < k row by row.
    """
    m, n_lines = px.shape
    s = n_static
    cols = np.arange(n_lines)
    at = np.arange(m)
    distance = np.zeros(m)
    todo = valid & (cols[None, :] >= begin[:, None])
    ex, ey, qx, qy = dx[:, s:], dy[:, s:], px[:, s:], py[:, s:]
    while True:
        viol = todo & ((dx * (py - ry[:, None]) - dy * (px - rx[:, None])) > distance[:, None])
        hit = viol.any(axis=1)
        if not hit.any():
            return rx, ry
        k = np.argmax(viol, axis=1)
        pkx, pky, dkx, dky = px[at, k], py[at, k], dx[at, k], dy[at, k]
        # Project every agent line j < k onto line k (their intersection, bisector direction).
        det_kj = dkx[:, None] * ey - dky[:, None] * ex
        par = np.abs(det_kj) <= _PARALLEL_EPS
        same_way = (dkx[:, None] * ex + dky[:, None] * ey) > 0.0
        keep = valid[:, s:] & (cols[None, s:] < k[:, None]) & ~(par & same_way)
        tt = (ex * (pky[:, None] - qy) - ey * (pkx[:, None] - qx)) / np.where(par, 1.0, det_kj)
        lpx = np.where(par, 0.5 * (pkx[:, None] + qx), pkx[:, None] + tt * dkx[:, None])
        lpy = np.where(par, 0.5 * (pky[:, None] + qy), pky[:, None] + tt * dky[:, None])
        gx = ex - dkx[:, None]
        gy = ey - dky[:, None]
        g_len = np.sqrt(gx * gx + gy * gy)
        g_safe = np.where(keep & (g_len > 0.0), g_len, 1.0)
        proj = _benign(lpx, lpy, gx / g_safe, gy / g_safe, keep)
        lines = [np.concatenate([a[:, :s], b], axis=1) for a, b in zip((px, py, dx, dy, valid), proj)]
        nx, ny, fail = _lp2(*lines, radius, -dky, dkx, True, hit)
        # A failure here is floating-point noise (RVO2): keep the previous result.
        good = hit & (fail >= n_lines)
        rx = np.where(good, nx, rx)
        ry = np.where(good, ny, ry)
        distance = np.where(hit, dkx * (pky - ry) - dky * (pkx - rx), distance)
        todo &= (cols[None, :] > k[:, None]) | ~hit[:, None]


def _clip_speed(vx: np.ndarray, vy: np.ndarray, vmax: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Scale rows faster than ``vmax`` back onto the limit (LP points on the disc can be 1 ulp out)."""
    sp = np.sqrt(vx * vx + vy * vy)
    over = sp > vmax
    scale = np.where(over, vmax / np.where(over, sp, 1.0), 1.0)
    vx2, vy2 = vx * scale, vy * scale
    # Rounding of the product can still land one ulp above the limit: shave it.
    still = np.sqrt(vx2 * vx2 + vy2 * vy2) > vmax
    scale = np.where(still, scale * (1.0 - 4.0 * np.finfo(np.float64).eps), scale)
    return vx * scale, vy * scale
