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

import math

import numpy as np

from jppd_core.sim.agents import agent_arrays
from jppd_core.sim.geometry import segment_terms

# RVO_EPSILON: below this |det| two lines count as parallel.
_PARALLEL_EPS = 1e-5
# A cut-off-centre offset this small has no direction of its own (coincident agents).
_TINY = 1e-12
_EPS = float(np.finfo(np.float64).eps)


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

    agents = act.nonzero()[0]  # everyone who can be a neighbour
    todo = act if rows is None else act & np.asarray(rows, dtype=bool).reshape(n)
    rows_ = todo.nonzero()[0]
    if not rows_.size:
        return out
    # Work only on the rows asked for; neighbours are drawn from active agents only.
    perc_all = np.asarray(perceives, dtype=bool).reshape(n, n)
    resp_all = np.asarray(responsibility, dtype=np.float64).reshape(n, n)
    if agents.size == n:  # everyone active: the agents are the rows of the inputs themselves
        pos_a, vel_a, rad_a, me = pos, vel, rad, rows_
        perc, resp = perc_all[rows_], resp_all[rows_]
    else:
        pos_a, vel_a, rad_a = pos[agents], vel[agents], rad[agents]
        me = np.searchsorted(agents, rows_)  # each row's own column among the agents
        perc, resp = perc_all[rows_[:, None], agents], resp_all[rows_[:, None], agents]
    pref_r, vmax_r = pref[rows_], vmax[rows_]
    if rows_.size == 1:  # one row (the orca planner's robot): scalar arithmetic, no array overhead
        one = _one_row(pos, rad, pref_r[0], vmax_r[0], segments, segment_visible, int(rows_[0]), pos_a, vel_a,
                       rad_a, perc[0], resp[0], agents, int(me[0]), time_horizon, static_time_horizon, dt,
                       max_neighbours)
        if one is not None:
            out[rows_[0], 0], out[rows_[0], 1] = one
            return out

    s_lines = _static_lines(pos[rows_], rad[rows_], vmax_r, segments, segment_visible, rows_, static_time_horizon, dt)
    a_lines = _agent_lines(pos_a, vel_a, rad_a, perc, resp, agents, me, time_horizon, dt, max_neighbours)
    vx, vy = _solve_rows(s_lines, a_lines, rows_.size, vmax_r, pref_r)
    out[rows_, 0] = vx
    out[rows_, 1] = vy
    return out


def _solve_rows(s_lines, a_lines, m, vmax_r, pref_r) -> tuple[np.ndarray, np.ndarray]:
    """The clipped LP solution of each of the M rows from its static and agent lines.

    Each row's linear program runs in Python floats (``_one_lp2``, ``_one_clip``: the array path's
    operations, line order and ties); the rows it does not reproduce bit for bit (LP3, a +0 / -0
    bound tie, lines not finite or huge) go the array path (``_solve_padded``), which computes each
    row alone whatever the other rows are. ``tests/sim/test_batched.py`` checks the two agree.
    """
    res = _scalar_rows(s_lines, a_lines, m, vmax_r, pref_r)
    if res is None:
        return _solve_padded(s_lines, a_lines, m, vmax_r, pref_r, None)
    vx, vy, rest = res
    if rest:
        sub = np.array(rest)
        bx, by = _solve_padded(s_lines, a_lines, m, vmax_r, pref_r, sub)
        vx[sub], vy[sub] = bx, by
    return vx, vy


def _scalar_rows(s_lines, a_lines, m, vmax_r, pref_r):
    """``_solve_rows``' scalar part: (vx, vy, rows left to the array path), or None when any line,
    speed limit or preferred velocity is not finite or huge (then every row goes the array path)."""
    parts = [p for p in (s_lines, a_lines) if p[0]]
    flat = [vmax_r, pref_r.ravel()]
    for p in parts:
        flat += p[3:]
    if not np.abs(np.concatenate(flat)).max() < _BIG:  # (NaN compares False: the array path)
        return None
    # The valid slots are row-major: a row's lines are a slice of each part, static ones first.
    cut = np.arange(m + 1)
    groups = []
    for p in (s_lines, a_lines):
        if p[0]:
            groups.append((list(zip(p[3].tolist(), p[4].tolist(), p[5].tolist(), p[6].tolist())),
                           p[1].searchsorted(cut).tolist()))
        else:
            groups.append(([], [0] * (m + 1)))
    (s_all, s_at), (a_all, a_at) = groups
    vms = vmax_r.tolist()
    opt = pref_r.tolist()
    vx, vy = np.empty(m), np.empty(m)
    rest = []
    for r in range(m):
        vm = vms[r]
        s0, s1 = s_at[r], s_at[r + 1]
        lines = s_all[s0:s1] + a_all[a_at[r]:a_at[r + 1]]
        try:
            x, y = _one_lp(lines, s1 - s0, vm, opt[r][0], opt[r][1])
            vx[r], vy[r] = _one_clip(x, y, vm)
        except (_Fallback, ZeroDivisionError, ValueError, OverflowError):
            rest.append(r)
    return vx, vy, rest


def _solve_padded(s_lines, a_lines, m, vmax_r, pref_r, sub):
    """The array path: the rows ``sub`` (None: all M) solved on padded (rows, L) line arrays."""
    n_static, n_agent = s_lines[0], a_lines[0]
    # One (M, L) line array each, static lines in the leading columns, masked slots holding the
    # finite unit line (0, 0) + t (1, 0); each part's valid slots lead its columns.
    n_lines = n_static + n_agent
    px, py, dy = np.zeros(m * n_lines), np.zeros(m * n_lines), np.zeros(m * n_lines)
    dx = np.ones(m * n_lines)
    valid = np.zeros(m * n_lines, dtype=bool)
    for offset, part in ((0, s_lines), (n_static, a_lines)):
        if part[0]:
            at = part[1] * n_lines + (offset + part[2])
            px[at], py[at], dx[at], dy[at] = part[3], part[4], part[5], part[6]
            valid[at] = True
    shape = (m, n_lines)
    px, py, dx, dy, valid = (a.reshape(shape) for a in (px, py, dx, dy, valid))
    if sub is not None:  # each row's arithmetic is its own: the same whatever other rows are there
        px, py, dx, dy, valid, vmax_r, pref_r = (a[sub] for a in (px, py, dx, dy, valid, vmax_r, pref_r))
    vx, vy = _solve_lp(px, py, dx, dy, valid, n_static, vmax_r, pref_r[:, 0], pref_r[:, 1])
    return _clip_speed(vx, vy, vmax_r)


# ------------------------------------------------------------------------------- one row
class _Fallback(Exception):
    """The scalar path met a case it does not reproduce bit for bit (the array path takes it)."""


_BIG = 1e50  # inputs beyond this (or non-finite) go the array path: no overflow in the scalar one


def _finite(*arrays: np.ndarray) -> bool:
    """Every element finite and below ``_BIG`` in magnitude (one pass over all of them)."""
    flat = np.concatenate([np.asarray(a, dtype=np.float64).ravel() for a in arrays])
    return bool(np.abs(flat).max(initial=0.0) < _BIG)


def _one_row(pos, rad, pref, vmax, segments, segment_visible, row, pos_a, vel_a, rad_a, perc, resp, ids, me,
             time_horizon, static_time_horizon, dt, max_neighbours):
    """``orca_velocities`` for one row as Python floats: the arithmetic of the array path, element
    for element in the same order (IEEE double either way; ``sqrt`` correctly rounded in both), the
    same line order and the same ties. Returns (vx, vy), or None where it does not apply (the
    linear program needs ``linearProgram3``, an input is not finite or huge, or two bounds on a
    line are +0 and -0, whose minimum's sign would follow numpy's reduction order); the caller takes
    the array path. ``tests/sim/test_batched.py`` checks it against that path."""
    seg = None
    if segments is not None:
        seg = np.asarray(segments, dtype=np.float64).reshape(-1, 2, 2)
        if seg.shape[0] == 0:
            seg = None
    check = [pos_a, vel_a, rad_a, resp, pref, vmax]
    if seg is not None:
        check.append(seg)
    if not _finite(*check):
        return None
    try:
        lines = []
        x0, y0 = pos[row].tolist()
        r0 = float(rad[row])
        vm = float(vmax)
        if seg is not None:
            lines = _one_static(seg, segment_visible, row, x0, y0, r0, vm, static_time_horizon, dt)
        n_static = len(lines)
        lines += _one_agent(pos_a, vel_a, rad_a, perc, resp, ids, me, time_horizon, dt, max_neighbours)
        ox, oy = pref.tolist()
        x, y = _one_lp(lines, n_static, vm, ox, oy)
        return _one_clip(x, y, vm)
    except (_Fallback, ZeroDivisionError, ValueError, OverflowError):
        return None


def _one_static(seg, segment_visible, row, px, py, r, vm, sth, dt):
    """``_static_lines`` of one row: [(px, py, dx, dy)] nearest first (ties by segment index)."""
    ax_, ay_, bx_, by_ = seg[:, 0, 0].tolist(), seg[:, 0, 1].tolist(), seg[:, 1, 0].tolist(), seg[:, 1, 1].tolist()
    vis = None
    if segment_visible is not None:
        vis = np.asarray(segment_visible, dtype=bool).reshape(-1, seg.shape[0])[row].tolist()
    found = []
    for s in range(len(ax_)):
        if vis is not None and not vis[s]:
            continue
        ax, ay = ax_[s], ay_[s]
        abx, aby = bx_[s] - ax, by_[s] - ay
        ab_sq = abx * abx + aby * aby
        if ab_sq > 0.0:
            t = ((px - ax) * abx + (py - ay) * aby) / ab_sq
        else:
            t = 0.0
        t = 0.0 if t < 0.0 else (1.0 if t > 1.0 else t)  # np.clip
        cx = (ax + t * abx) - px
        cy = (ay + t * aby) - py
        d = math.sqrt(cx * cx + cy * cy)
        gap = d - r
        bound = gap / sth if gap > 0.0 else gap / dt
        if d > _TINY and bound < vm:
            found.append((d, s, cx, cy, bound))
    found.sort(key=lambda f: f[0])  # stable: ties by index, as argsort(kind="stable")
    out = []
    for d, _, cx, cy, b in found:
        nx = cx / d
        ny = cy / d
        out.append((b * nx, b * ny, -ny, nx))
    return out


def _one_agent(pos, vel, rad, perc, resp, ids, me, time_horizon, dt, max_neighbours):
    """``_agent_lines`` of one row: [(px, py, dx, dy)] of the nearest perceived agents, nearest first."""
    n_a = pos.shape[0]
    k_max = max(0, min(int(max_neighbours), n_a - 1))
    if k_max == 0:
        return []
    cand = perc.tolist()
    cand[me] = False
    xs, ys = pos[:, 0].tolist(), pos[:, 1].tolist()
    mx, my = xs[me], ys[me]
    near = []
    for j in range(n_a):
        if cand[j]:
            rx, ry = xs[j] - mx, ys[j] - my
            near.append((rx * rx + ry * ry, j))
    if not near:
        return []
    near.sort(key=lambda f: f[0])  # stable (ties by index)
    near = near[:k_max]
    vx_, vy_ = vel[:, 0].tolist(), vel[:, 1].tolist()
    rad_ = rad.tolist()
    share_ = resp.tolist()
    ids_ = ids.tolist()
    vix, viy = vx_[me], vy_[me]
    ri = rad_[me]
    inv_tau = 1.0 / time_horizon
    inv_dt = 1.0 / dt
    out = []
    for _, j in near:
        relx, rely = xs[j] - mx, ys[j] - my
        rvx, rvy = vix - vx_[j], viy - vy_[j]
        comb = ri + rad_[j]
        share = share_[j]
        dist_sq = relx * relx + rely * rely
        comb_sq = comb * comb
        if dist_sq > comb_sq:
            wx = rvx - inv_tau * relx
            wy = rvy - inv_tau * rely
            w_sq = wx * wx + wy * wy
            dot1 = wx * relx + wy * rely
            if dot1 < 0.0 and dot1 * dot1 > comb_sq * w_sq:
                w_len = math.sqrt(w_sq)
                ux_c = wx / w_len
                uy_c = wy / w_len
                cut_s = comb * inv_tau - w_len
                dx, dy, ux, uy = uy_c, -ux_c, cut_s * ux_c, cut_s * uy_c
            else:
                leg = math.sqrt(dist_sq - comb_sq)
                xl, yc, xc, yl = relx * leg, rely * comb, relx * comb, rely * leg
                if (relx * wy - rely * wx) > 0.0:
                    dx = (xl - yc) / dist_sq
                    dy = (xc + yl) / dist_sq
                else:
                    dx = -((xl + yc) / dist_sq)
                    dy = -((yl - xc) / dist_sq)
                dot2 = rvx * dx + rvy * dy
                ux = dot2 * dx - rvx
                uy = dot2 * dy - rvy
        else:
            wcx = rvx - inv_dt * relx
            wcy = rvy - inv_dt * rely
            wc_len = math.sqrt(wcx * wcx + wcy * wcy)
            if wc_len > _TINY:
                cux, cuy = wcx / wc_len, wcy / wc_len
            else:
                d_len = math.sqrt(dist_sq)
                if d_len > _TINY:
                    cux, cuy = -relx / d_len, -rely / d_len
                else:
                    cux, cuy = (1.0 if ids_[me] < ids_[j] else -1.0), 0.0
            col_s = comb * inv_dt - wc_len
            dx, dy, ux, uy = cuy, -cux, col_s * cux, col_s * cuy
        out.append((vix + share * ux, viy + share * uy, dx, dy))
    return out


def _one_lp1(lines, k, radius, optx, opty, direction_opt=False):
    """``_lp1_all``'s answer for line k of one row: (ok, x, y)."""
    pxk, pyk, dxk, dyk = lines[k]
    dot = pxk * dxk + pyk * dyk
    disc = dot * dot + radius * radius - (pxk * pxk + pyk * pyk)
    ok = disc >= 0.0
    sq = math.sqrt(disc) if ok else 0.0
    t_left = -dot - sq
    t_right = -dot + sq
    lo, hi = -math.inf, math.inf  # the masked min / max reductions over the earlier lines
    for m in range(k):
        pxm, pym, dxm, dym = lines[m]
        denom = dxk * dym - dyk * dxm
        numer = dxm * (pyk - pym) - dym * (pxk - pxm)
        if abs(denom) <= _PARALLEL_EPS:
            if numer < 0.0:
                ok = False
            continue
        t = numer / denom
        if denom >= 0.0:
            if t < hi:
                hi = t
            elif t == 0.0 and hi == 0.0 and math.copysign(1.0, t) != math.copysign(1.0, hi):
                raise _Fallback  # +0 and -0: the reduction's sign would follow numpy's order
        elif t > lo:
            lo = t
        elif t == 0.0 and lo == 0.0 and math.copysign(1.0, t) != math.copysign(1.0, lo):
            raise _Fallback
    t_right = t_right if t_right < hi else hi  # np.minimum(a, b) is a if a < b else b
    t_left = t_left if t_left > lo else lo  # np.maximum(a, b) is a if a > b else b
    ok = ok and not (t_left > t_right)
    if direction_opt:
        t = t_right if optx * dxk + opty * dyk > 0.0 else t_left
    else:
        t = dxk * (optx - pxk) + dyk * (opty - pyk)
        t = t_left if t < t_left else (t_right if t > t_right else t)
    return ok, pxk + t * dxk, pyk + t * dyk


def _one_lp2(lines, radius, optx, opty, direction_opt=False):
    """``_lp2`` of one row: (x, y, the index of the line whose LP1 failed, len(lines) when none)."""
    if direction_opt:
        rx, ry = optx * radius, opty * radius
    else:
        o_sq = optx * optx + opty * opty
        if o_sq > radius * radius:
            norm = math.sqrt(o_sq)
            rx, ry = (optx / norm) * radius, (opty / norm) * radius
        else:
            rx, ry = optx, opty
    for k, (px, py, dx, dy) in enumerate(lines):
        if (dx * (py - ry) - dy * (px - rx)) > 0.0:
            ok, x, y = _one_lp1(lines, k, radius, optx, opty, direction_opt)
            if not ok:
                return rx, ry, k
            rx, ry = x, y
    return rx, ry, len(lines)


def _one_lp3(lines, n_static, begin, radius, rx, ry):
    """``_lp3`` of one row from its failing line ``begin``: (x, y). The lines of one projection are
    the row's static lines, then each agent line before the violated one that is kept, in order
    (``_lp3``'s valid slots of ``keep``)."""
    distance = 0.0
    for i in range(begin, len(lines)):
        pkx, pky, dkx, dky = lines[i]
        if not (dkx * (pky - ry) - dky * (pkx - rx)) > distance:
            continue
        proj = lines[:n_static]
        for j in range(n_static, i):
            qx, qy, ex, ey = lines[j]
            det = dkx * ey - dky * ex
            if abs(det) <= _PARALLEL_EPS:
                if (dkx * ex + dky * ey) > 0.0:
                    continue  # parallel, the same way: no line
                lx = 0.5 * (pkx + qx)
                ly = 0.5 * (pky + qy)
            else:
                tt = (ex * (pky - qy) - ey * (pkx - qx)) / det
                lx = pkx + tt * dkx
                ly = pky + tt * dky
            gx = ex - dkx
            gy = ey - dky
            g_len = math.sqrt(gx * gx + gy * gy)
            g = g_len if g_len > 0.0 else 1.0
            proj.append((lx, ly, gx / g, gy / g))
        x, y, fail = _one_lp2(proj, radius, -dky, dkx, True)
        if fail >= len(proj):  # a failure here is floating-point noise (RVO2): keep the result
            rx, ry = x, y
        distance = dkx * (pky - ry) - dky * (pkx - rx)
    return rx, ry


def _one_lp(lines, n_static, radius, optx, opty):
    """``_solve_lp`` of one row: linearProgram2, then linearProgram3 where it fails."""
    rx, ry, fail = _one_lp2(lines, radius, optx, opty)
    if fail < len(lines):
        rx, ry = _one_lp3(lines, n_static, fail, radius, rx, ry)
    return rx, ry


def _one_clip(vx, vy, vmax):
    """``_clip_speed`` of one row."""
    sp = math.sqrt(vx * vx + vy * vy)
    scale = vmax / sp if sp > vmax else 1.0
    vx2, vy2 = vx * scale, vy * scale
    if math.sqrt(vx2 * vx2 + vy2 * vy2) > vmax:
        scale = scale * (1.0 - 4.0 * _EPS)
    return vx * scale, vy * scale


# ------------------------------------------------------------------------------ constraints
# The constraint builders return (C, row, column, px, py, dx, dy): C columns, and the row, column
# and line of each valid slot (row-major); the other slots are masked.
_NO_LINES = (0, np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0), np.zeros(0), np.zeros(0), np.zeros(0))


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
) -> tuple:
    """ORCA half-planes of the nearest perceived neighbours, nearest first.

    Args: the A agents' pos, vel, rad and ids; perceives and resp (M, A) of the M rows computed;
    me (M,) each row's own index among the agents.

    Returns K and the valid slots of (M, K) line arrays (see ``_NO_LINES``); the valid ones lead
    each row. Only the valid pairs are computed (the operations per pair are the same whatever
    else the arrays hold), and a branch none of them takes is not computed at all.
    """
    m = me.shape[0]
    n_a = pos.shape[0]
    k_max = max(0, min(int(max_neighbours), n_a - 1))
    row0 = np.arange(m) * n_a  # flat index of each row's column 0
    cand = perceives.copy()
    cand.ravel()[row0 + me] = False
    if k_max == 0 or not cand.any():
        return _NO_LINES
    x, y = pos[:, 0], pos[:, 1]
    relx_all = x - x[me][:, None]  # (M, A) relPos, pos[j] - pos[me]
    rely_all = y - y[me][:, None]
    dsq_all = relx_all * relx_all + rely_all * rely_all
    # Non-candidates sort last (stable: ties by index), so they never displace a candidate.
    key = np.where(cand, dsq_all, np.inf)
    order = key.argsort(axis=1, kind="stable")[:, :k_max]
    at = order + row0[:, None]
    valid = cand.ravel()[at]
    k = int(valid.sum(axis=1).max())
    order, valid, at = order[:, :k], valid[:, :k], at[:, :k]
    ri, kj = valid.nonzero()  # the valid slots, row-major
    j = order[valid]  # the neighbour in each
    at = at[valid]  # its flat (row, agent) index
    mi = me[ri]

    # The pairs' relPos and its square from the (M, A) arrays (the same differences and products)
    relx, rely, dist_sq = relx_all.ravel()[at], rely_all.ravel()[at], dsq_all.ravel()[at]
    vx_, vy_ = vel[:, 0], vel[:, 1]
    vix, viy = vx_[mi], vy_[mi]
    rvx = vix - vx_[j]  # relVel
    rvy = viy - vy_[j]
    comb = rad[mi] + rad[j]
    share = resp.ravel()[at]

    comb_sq = comb * comb
    inv_tau = 1.0 / time_horizon
    inv_dt = 1.0 / dt
    apart = dist_sq > comb_sq
    all_apart = bool(apart.all())

    # No collision: w from the cut-off centre relPos / tau to the relative velocity.
    wx = rvx - inv_tau * relx
    wy = rvy - inv_tau * rely
    w_sq = wx * wx + wy * wy
    dot1 = wx * relx + wy * rely
    on_cutoff = apart & (dot1 < 0.0) & (dot1 * dot1 > comb_sq * w_sq)
    w_len = np.sqrt(w_sq)

    if all_apart:
        leg = np.sqrt(dist_sq - comb_sq)
        dist_sq_safe = dist_sq
    else:
        leg = np.sqrt(np.where(apart, dist_sq - comb_sq, 0.0))
        dist_sq_safe = np.where(apart, dist_sq, 1.0)
    left = (relx * wy - rely * wx) > 0.0
    xl, yc, xc, yl = relx * leg, rely * comb, relx * comb, rely * leg
    # right_dy = -((-relx * comb + rely * leg) / dss): (-relx) * comb + rely * leg is yl - xc exactly
    dx = np.where(left, (xl - yc) / dist_sq_safe, -((xl + yc) / dist_sq_safe))
    dy = np.where(left, (xc + yl) / dist_sq_safe, -((yl - xc) / dist_sq_safe))
    dot2 = rvx * dx + rvy * dy
    ux = dot2 * dx - rvx
    uy = dot2 * dy - rvy

    if on_cutoff.any():
        w_len_safe = np.where(on_cutoff, w_len, 1.0)
        ux_c = wx / w_len_safe
        uy_c = wy / w_len_safe
        cut_s = comb * inv_tau - w_len
        dx = np.where(on_cutoff, uy_c, dx)
        dy = np.where(on_cutoff, -ux_c, dy)
        ux = np.where(on_cutoff, cut_s * ux_c, ux)
        uy = np.where(on_cutoff, cut_s * uy_c, uy)

    if not all_apart:
        # Collision: project on the cut-off circle of the decision period.
        wcx = rvx - inv_dt * relx
        wcy = rvy - inv_dt * rely
        wc_len = np.sqrt(wcx * wcx + wcy * wcy)
        has_w = wc_len > _TINY
        wc_safe = np.where(has_w, wc_len, 1.0)
        # With no direction of their own (relVel == relPos / dt) the agents separate along the
        # line of centres; exactly coincident ones split along x by index, each the opposite way.
        below = ids[mi] < ids[j]  # only breaks the tie of exactly coincident agents
        d_len = np.sqrt(dist_sq)
        has_d = d_len > _TINY
        d_safe = np.where(has_d, d_len, 1.0)
        fb_x = np.where(has_d, -relx / d_safe, np.where(below, 1.0, -1.0))
        fb_y = np.where(has_d, -rely / d_safe, 0.0)
        col_ux_unit = np.where(has_w, wcx / wc_safe, fb_x)
        col_uy_unit = np.where(has_w, wcy / wc_safe, fb_y)
        col_s = comb * inv_dt - wc_len
        dx = np.where(apart, dx, col_uy_unit)
        dy = np.where(apart, dy, -col_ux_unit)
        ux = np.where(apart, ux, col_s * col_ux_unit)
        uy = np.where(apart, uy, col_s * col_uy_unit)
    px = vix + share * ux
    py = viy + share * uy
    return k, ri, kj, px, py, dx, dy


def _static_lines(
    pos: np.ndarray,
    rad: np.ndarray,
    vmax: np.ndarray,
    segments: np.ndarray | None,
    segment_visible: np.ndarray | None,
    ids: np.ndarray,
    static_time_horizon: float,
    dt: float,
) -> tuple:
    """One half-plane per visible segment that can bind within the speed disc, nearest first.

    Returns Q and the valid slots of (M, Q) line arrays (see ``_NO_LINES``); the valid ones lead
    each row.
    """
    m = pos.shape[0]
    if segments is None:
        return _NO_LINES
    seg = np.asarray(segments, dtype=np.float64).reshape(-1, 2, 2)
    n_seg = seg.shape[0]
    if n_seg == 0:
        return _NO_LINES
    ax, ay, abx, aby, ab_safe, has_len, all_len = segment_terms(seg)
    px, py = pos[:, 0, None], pos[:, 1, None]
    t = ((px - ax) * abx + (py - ay) * aby) / ab_safe
    t = (t if all_len else np.where(has_len, t, 0.0)).clip(0.0, 1.0)
    cx = (ax + t * abx) - px
    cy = (ay + t * aby) - py
    d = np.sqrt(cx * cx + cy * cy)
    gap = d - rad[:, None]
    bound = np.where(gap > 0.0, gap / static_time_horizon, gap / dt)
    # A half-plane that misses the open speed disc never binds; an agent centred exactly on
    # a segment has no side to be pushed to and keeps none.
    valid = (d > _TINY) & (bound < vmax[:, None])
    if segment_visible is not None:
        valid &= np.asarray(segment_visible, dtype=bool).reshape(-1, n_seg)[ids]
    if not valid.any():
        return _NO_LINES
    order = np.where(valid, d, np.inf).argsort(axis=1, kind="stable")
    flat = order + (np.arange(m) * n_seg)[:, None]
    valid = valid.ravel()[flat]
    q = int(valid.sum(axis=1).max())
    flat, valid = flat[:, :q], valid[:, :q]
    ri, qj = valid.nonzero()
    at = flat[valid]
    d = d.ravel()[at]
    nx = cx.ravel()[at] / d
    ny = cy.ravel()[at] / d
    b = bound.ravel()[at]
    # Valid side of an RVO2 line is left of its direction: direction (-n_y, n_x), point b n.
    return q, ri, qj, b * nx, b * ny, -ny, nx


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
    rx, ry, fail = _lp2(px, py, dx, dy, valid, radius, optx, opty, False, None)
    bad = (fail < px.shape[1]).nonzero()[0]
    if bad.size:
        # Only the infeasible rows go on; every row's arithmetic is its own either way.
        sub = [a[bad] for a in (px, py, dx, dy, valid)]
        bx, by = _lp3(*sub, n_static, fail[bad], radius[bad], rx[bad], ry[bad])
        rx, ry = rx.copy(), ry.copy()
        rx[bad], ry[bad] = bx, by
    return rx, ry


_LOWER: dict[int, np.ndarray] = {}  # n -> (1, n, n) bool, strictly lower triangle


def _strictly_lower(n: int) -> np.ndarray:
    tri = _LOWER.get(n)
    if tri is None:
        tri = _LOWER.setdefault(n, np.tri(n, n, -1, dtype=bool)[None])
    return tri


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
    dxk, dyk, dxm, dym = dx[:, :, None], dy[:, :, None], dx[:, None, :], dy[:, None, :]
    denom = dxk * dym - dyk * dxm
    numer = dxm * (py[:, :, None] - py[:, None, :]) - dym * (px[:, :, None] - px[:, None, :])
    before = valid[:, None, :] & _strictly_lower(n_lines)
    par = np.abs(denom) <= _PARALLEL_EPS
    before_par = before & par
    if before_par.any():
        ok &= ~np.logical_or.reduce(before_par & (numer < 0.0), axis=2)
    t = numer / np.where(par, 1.0, denom)
    bounding = before & ~par
    bounds_right = denom >= 0.0
    right_t = np.where(bounding & bounds_right, t, np.inf)
    left_t = np.where(bounding & ~bounds_right, t, -np.inf)
    t_right = np.minimum(t_right, np.minimum.reduce(right_t, axis=2, initial=np.inf))
    t_left = np.maximum(t_left, np.maximum.reduce(left_t, axis=2, initial=-np.inf))
    ok &= ~(t_left > t_right)
    if direction_opt:
        t = np.where(optx[:, None] * dx + opty[:, None] * dy > 0.0, t_right, t_left)
    else:
        t = dx * (optx[:, None] - px) + dy * (opty[:, None] - py)
        t = np.where(t < t_left, t_left, np.where(t > t_right, t_right, t))
    return ok, px + t * dx, py + t * dy


def _lp2(px, py, dx, dy, valid, radius, optx, opty, direction_opt, rows):
    """RVO2 linearProgram2 for the rows in ``rows`` (None: every row).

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
        if too_fast.any():
            norm = np.where(too_fast, np.sqrt(o_sq), 1.0)
            rx = np.where(too_fast, (optx / norm) * radius, optx)
            ry = np.where(too_fast, (opty / norm) * radius, opty)
        else:
            rx, ry = optx.copy(), opty.copy()
    fail = np.full(m, n_lines)
    if n_lines == 0:
        return rx, ry, fail
    todo = valid.copy() if rows is None else valid & rows[:, None]  # lines each row has still to visit
    cols = np.arange(n_lines)
    first = np.arange(m) * n_lines  # flat index of each row's column 0
    lp1 = None
    while True:
        viol = todo & ((dx * (py - ry[:, None]) - dy * (px - rx[:, None])) > 0.0)
        k = viol.argmax(axis=1)
        at = first + k
        hit = viol.ravel()[at]  # the first violated line, if any
        if not hit.any():
            return rx, ry, fail
        if lp1 is None:
            # A row without a violation now never gets one (its result stays), so LP1 is needed
            # for the rows hit in this first pass only: row by row the same arithmetic.
            hr = hit.nonzero()[0]
            if hr.size < m:
                sub = [a[hr] for a in (px, py, dx, dy, valid, radius, optx, opty)]
                lp1 = [a.ravel() for a in _lp1_all(*sub, direction_opt)]
                row_at = np.zeros(m, dtype=np.int64)  # a row's first column in the LP1 arrays
                row_at[hr] = np.arange(hr.size) * n_lines
            else:
                lp1 = [a.ravel() for a in _lp1_all(px, py, dx, dy, valid, radius, optx, opty, direction_opt)]
                row_at = first
        at1 = row_at + k  # (rows not hit read some other row's line: masked by hit below)
        ok_k = lp1[0][at1]
        upd = hit & ok_k
        rx = np.where(upd, lp1[1][at1], rx)
        ry = np.where(upd, lp1[2][at1], ry)
        bad = hit & ~ok_k
        fail = np.where(bad, k, fail)
        # Lines up to k are done; a failed row stops (RVO2 returns at the first failure). A row
        # without a violation keeps its result, so what is left of its lines does not matter.
        todo &= cols > np.where(bad, n_lines, k)[:, None]


def _lp3(px, py, dx, dy, valid, n_static, begin, radius, rx, ry):
    """RVO2 linearProgram3 from each row's failing line ``begin``; static lines stay hard.

    Like ``_lp2``, each row jumps to its next line violated by more than the current distance;
    the rows of one pass may be at different lines k, so the projected lines of every agent line
    j are built for all j and masked to j < k row by row.
    """
    m, n_lines = px.shape
    s = n_static
    cols = np.arange(n_lines)
    first = np.arange(m) * n_lines
    distance = np.zeros(m)
    todo = valid & (cols[None, :] >= begin[:, None])
    ex, ey, qx, qy = dx[:, s:], dy[:, s:], px[:, s:], py[:, s:]
    flat = [a.ravel() for a in (px, py, dx, dy)]
    static = [a[:, :s] for a in (px, py, dx, dy, valid)]
    while True:
        viol = todo & ((dx * (py - ry[:, None]) - dy * (px - rx[:, None])) > distance[:, None])
        k = viol.argmax(axis=1)
        at = first + k
        hit = viol.ravel()[at]
        if not hit.any():
            return rx, ry
        pkx, pky, dkx, dky = (a[at] for a in flat)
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
        lines = [np.concatenate([a, b], axis=1) for a, b in zip(static, proj)]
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
