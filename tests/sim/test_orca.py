"""ORCA participant model: behaviour, exactness, and the vectorised LP against a scalar RVO2 port."""

from __future__ import annotations

import math

import numpy as np
import pytest

from jppd_core.sim.orca import _solve_lp, orca_velocities

DT = 0.1
TAU = 2.0
EPS = 1e-5  # RVO_EPSILON


# ------------------------------------------------------------------ scalar reference (RVO2 port)
# A line is ((px, py), (dx, dy)); a velocity is valid when it lies left of the direction.
def _det(a, b):
    return a[0] * b[1] - a[1] * b[0]


def _ref_lp1(lines, no, radius, opt, direction_opt):
    (px, py), (dx, dy) = lines[no]
    dot = px * dx + py * dy
    disc = dot * dot + radius * radius - (px * px + py * py)
    if disc < 0.0:
        return None
    sq = math.sqrt(disc)
    t_left, t_right = -dot - sq, -dot + sq
    for i in range(no):
        (qx, qy), (ex, ey) = lines[i]
        denom = _det((dx, dy), (ex, ey))
        numer = _det((ex, ey), (px - qx, py - qy))
        if abs(denom) <= EPS:
            if numer < 0.0:
                return None
            continue
        t = numer / denom
        if denom >= 0.0:
            t_right = min(t_right, t)
        else:
            t_left = max(t_left, t)
        if t_left > t_right:
            return None
    if direction_opt:
        t = t_right if opt[0] * dx + opt[1] * dy > 0.0 else t_left
    else:
        t = dx * (opt[0] - px) + dy * (opt[1] - py)
        t = t_left if t < t_left else (t_right if t > t_right else t)
    return (px + t * dx, py + t * dy)


def _ref_lp2(lines, radius, opt, direction_opt):
    if direction_opt:
        result = (opt[0] * radius, opt[1] * radius)
    elif opt[0] * opt[0] + opt[1] * opt[1] > radius * radius:
        norm = math.sqrt(opt[0] * opt[0] + opt[1] * opt[1])
        result = ((opt[0] / norm) * radius, (opt[1] / norm) * radius)
    else:
        result = (opt[0], opt[1])
    for i, ((px, py), d) in enumerate(lines):
        if _det(d, (px - result[0], py - result[1])) > 0.0:
            new = _ref_lp1(lines, i, radius, opt, direction_opt)
            if new is None:
                return i, result
            result = new
    return len(lines), result


def _ref_lp3(lines, n_obst, begin, radius, result):
    distance = 0.0
    for i in range(begin, len(lines)):
        (pix, piy), (dix, diy) = lines[i]
        if _det((dix, diy), (pix - result[0], piy - result[1])) > distance:
            proj = list(lines[:n_obst])
            for j in range(n_obst, i):
                (pjx, pjy), (djx, djy) = lines[j]
                determinant = _det((dix, diy), (djx, djy))
                if abs(determinant) <= EPS:
                    if dix * djx + diy * djy > 0.0:
                        continue
                    point = (0.5 * (pix + pjx), 0.5 * (piy + pjy))
                else:
                    s = _det((djx, djy), (pix - pjx, piy - pjy)) / determinant
                    point = (pix + s * dix, piy + s * diy)
                gx, gy = djx - dix, djy - diy
                g = math.sqrt(gx * gx + gy * gy)
                proj.append((point, (gx / g, gy / g)))
            fail, new = _ref_lp2(proj, radius, (-diy, dix), True)
            if fail >= len(proj):
                result = new
            distance = _det((dix, diy), (pix - result[0], piy - result[1]))
    return result


def _ref_solve(lines, n_obst, radius, pref):
    fail, result = _ref_lp2(lines, radius, pref, False)
    if fail < len(lines):
        result = _ref_lp3(lines, n_obst, fail, radius, result)
    return result


def _ref_orca_agent(i, pos, vel, rad, pref, vmax, perc, resp, segs, vis, tau_s, k_max, active):
    """Scalar ORCA for agent i: the same constraints as the package, built one at a time."""
    lines_s = []
    for s in range(len(segs)):
        if not vis[i, s]:
            continue
        (ax, ay), (bx, by) = segs[s]
        abx, aby = bx - ax, by - ay
        ab_sq = abx * abx + aby * aby
        t = ((pos[i, 0] - ax) * abx + (pos[i, 1] - ay) * aby) / ab_sq if ab_sq > 0.0 else 0.0
        t = min(max(t, 0.0), 1.0)
        cx, cy = (ax + t * abx) - pos[i, 0], (ay + t * aby) - pos[i, 1]
        d = math.sqrt(cx * cx + cy * cy)
        gap = d - rad[i]
        b = gap / tau_s if gap > 0.0 else gap / DT
        if d > 1e-12 and b < vmax[i]:
            nx, ny = cx / d, cy / d
            lines_s.append((d, s, ((b * nx, b * ny), (-ny, nx))))
    lines_s.sort(key=lambda e: (e[0], e[1]))
    nb = [
        ((pos[j, 0] - pos[i, 0]) ** 2 + (pos[j, 1] - pos[i, 1]) ** 2, j)
        for j in range(len(pos))
        if j != i and perc[i, j] and active[j]
    ]
    nb.sort()
    lines_a = []
    for _, j in nb[:k_max]:
        rp = (pos[j, 0] - pos[i, 0], pos[j, 1] - pos[i, 1])
        rv = (vel[i, 0] - vel[j, 0], vel[i, 1] - vel[j, 1])
        dist_sq = rp[0] * rp[0] + rp[1] * rp[1]
        comb = rad[i] + rad[j]
        comb_sq = comb * comb
        if dist_sq > comb_sq:
            w = (rv[0] - (1.0 / TAU) * rp[0], rv[1] - (1.0 / TAU) * rp[1])
            w_sq = w[0] * w[0] + w[1] * w[1]
            dot1 = w[0] * rp[0] + w[1] * rp[1]
            if dot1 < 0.0 and dot1 * dot1 > comb_sq * w_sq:
                wl = math.sqrt(w_sq)
                uw = (w[0] / wl, w[1] / wl)
                direction = (uw[1], -uw[0])
                u = ((comb * (1.0 / TAU) - wl) * uw[0], (comb * (1.0 / TAU) - wl) * uw[1])
            else:
                leg = math.sqrt(dist_sq - comb_sq)
                if _det(rp, w) > 0.0:
                    direction = (
                        (rp[0] * leg - rp[1] * comb) / dist_sq,
                        (rp[0] * comb + rp[1] * leg) / dist_sq,
                    )
                else:
                    direction = (
                        -((rp[0] * leg + rp[1] * comb) / dist_sq),
                        -((-rp[0] * comb + rp[1] * leg) / dist_sq),
                    )
                dot2 = rv[0] * direction[0] + rv[1] * direction[1]
                u = (dot2 * direction[0] - rv[0], dot2 * direction[1] - rv[1])
        else:
            w = (rv[0] - (1.0 / DT) * rp[0], rv[1] - (1.0 / DT) * rp[1])
            wl = math.sqrt(w[0] * w[0] + w[1] * w[1])
            uw = (w[0] / wl, w[1] / wl)
            direction = (uw[1], -uw[0])
            u = ((comb * (1.0 / DT) - wl) * uw[0], (comb * (1.0 / DT) - wl) * uw[1])
        share = resp[i, j]
        lines_a.append(((vel[i, 0] + share * u[0], vel[i, 1] + share * u[1]), direction))
    lines = [e[2] for e in lines_s] + lines_a
    return _ref_solve(lines, len(lines_s), vmax[i], (pref[i, 0], pref[i, 1]))


# ------------------------------------------------------------------------------------ helpers
def _unit_pref(pos, goal, speed):
    d = goal - pos
    n = np.sqrt(d[:, 0] ** 2 + d[:, 1] ** 2)
    return d / np.maximum(n, 1e-9)[:, None] * np.minimum(speed, n / 0.5)[:, None]


def _simulate(pos, goal, rad, vmax, perc, resp, steps=100, segs=None, vis=None, pref_fn=None):
    """Integrate positions with the returned velocities; returns (T+1, N, 2) positions."""
    pos = pos.astype(float).copy()
    vel = np.zeros_like(pos)
    traj = [pos.copy()]
    for _ in range(steps):
        pref = _unit_pref(pos, goal, vmax) if pref_fn is None else pref_fn(pos)
        vel = orca_velocities(pos, vel, rad, pref, vmax, perc, resp, TAU, DT, segs, vis)
        pos = pos + vel * DT
        traj.append(pos.copy())
    return np.array(traj)


def _clearance(traj, rad, i, j):
    d = traj[:, i] - traj[:, j]
    return np.sqrt(d[:, 0] ** 2 + d[:, 1] ** 2) - rad[i] - rad[j]


def _box(x0, y0, x1, y1):
    p = [(x0, y0), (x1, y0), (x1, y1), (x0, y1)]
    return [(p[k], p[(k + 1) % 4]) for k in range(4)]


def _random_scene(rng, n, n_seg_boxes=3):
    pos = rng.uniform(-2.5, 2.5, (n, 2))
    vel = rng.normal(0.0, 0.6, (n, 2))
    rad = rng.uniform(0.2, 0.45, n)
    pref = rng.normal(0.0, 1.0, (n, 2))
    vmax = rng.uniform(0.3, 1.8, n)
    perc = rng.random((n, n)) < 0.8
    resp = np.where(rng.random((n, n)) < 0.7, 0.5, 1.0)
    segs = _box(-3.5, -3.5, 3.5, 3.5)
    for _ in range(n_seg_boxes):
        c = rng.uniform(-2.5, 2.5, 2)
        segs += _box(c[0] - 0.3, c[1] - 0.2, c[0] + 0.3, c[1] + 0.2)
    segs = np.array(segs)
    vis = rng.random((n, len(segs))) < 0.8
    return pos, vel, rad, pref, vmax, perc, resp, segs, vis


# -------------------------------------------------------------------------------- behaviour
def test_head_on_pair_passes_with_positive_clearance():
    # A 5 cm offset: exact collinearity is ORCA's known symmetric deadlock (RVO2 perturbs too).
    pos = np.array([[-4.0, 0.05], [4.0, -0.05]])
    goal = np.array([[4.0, 0.05], [-4.0, -0.05]])
    rad = np.array([0.25, 0.3])
    vmax = np.array([1.3, 1.2])
    traj = _simulate(pos, goal, rad, vmax, np.ones((2, 2), bool), np.full((2, 2), 0.5))
    assert _clearance(traj, rad, 0, 1).min() > 0.0
    assert traj[-1, 0, 0] > 3.5 and traj[-1, 1, 0] < -3.5  # they crossed and arrived


def test_reactive_agent_avoids_stationary_non_reactive_agent():
    rad = np.array([0.25, 0.3])
    vmax = np.array([1.4, 0.0])
    perc = np.array([[False, True], [False, False]])  # 1 reacts to nobody
    resp = np.array([[0.0, 1.0], [0.0, 0.0]])
    for offset in (0.0, 0.1):
        pos = np.array([[-4.0, offset], [0.0, 0.0]])
        goal = np.array([[4.0, offset], [0.0, 0.0]])
        traj = _simulate(pos, goal, rad, vmax, perc, resp)
        assert _clearance(traj, rad, 0, 1).min() > 0.0
        assert np.array_equal(traj[-1, 1], [0.0, 0.0])
    assert traj[-1, 0, 0] > 3.5  # with an offset it gets past


def test_inattentive_agent_collides():
    rad = np.array([0.25, 0.3])
    vmax = np.array([1.4, 0.0])
    perc = np.zeros((2, 2), bool)
    pos = np.array([[-4.0, 0.1], [0.0, 0.0]])
    goal = np.array([[4.0, 0.1], [0.0, 0.0]])
    traj = _simulate(pos, goal, rad, vmax, perc, np.ones((2, 2)))
    assert _clearance(traj, rad, 0, 1).min() < -0.3


def test_agent_along_corridor_wall_does_not_penetrate():
    # A 1.8 m corridor; the preferred velocity points 15 degrees into the lower wall.
    segs = np.array([[[-10.0, 0.0], [10.0, 0.0]], [[-10.0, 1.8], [10.0, 1.8]]])
    rad = np.array([0.3])
    vmax = np.array([1.5])
    ang = math.radians(-15.0)
    pref = np.array([[1.5 * math.cos(ang), 1.5 * math.sin(ang)]])
    traj = _simulate(
        np.array([[-8.0, 0.6]]), None, rad, vmax, np.zeros((1, 1), bool), np.ones((1, 1)),
        segs=segs, pref_fn=lambda p: pref,
    )
    gap = traj[:, 0, 1] - rad[0]
    assert gap.min() > 0.0
    assert gap[-1] < 0.05  # it did press against the wall, sliding along it
    assert traj[-1, 0, 0] > 4.0


def test_walls_take_precedence_over_agents():
    # A non-reactive agent sweeps across the corridor into agent 0 against the wall: the LP
    # becomes infeasible, yet linearProgram3 keeps the wall line hard.
    segs = np.array([[[-10.0, 0.0], [10.0, 0.0]]])
    rad = np.array([0.3, 0.4])
    vmax = np.array([0.3, 1.0])  # too slow to get out of the way in time
    perc = np.array([[False, True], [False, False]])
    resp = np.array([[0.0, 1.0], [0.0, 0.0]])
    pos = np.array([[0.0, 0.35], [0.0, 2.0]])
    goal = np.array([[0.0, 0.35], [0.0, -5.0]])
    traj = _simulate(pos, goal, rad, vmax, perc, resp, steps=40, segs=segs)
    assert (traj[:, 0, 1] - rad[0]).min() > 0.0


def test_output_never_exceeds_max_speed_and_inactive_rows_unchanged():
    rng = np.random.default_rng(7)
    for _ in range(60):
        n = int(rng.integers(2, 14))
        pos, vel, rad, pref, vmax, perc, resp, segs, vis = _random_scene(rng, n)
        pos *= 0.5  # crowded: many overlaps and infeasible programs
        act = rng.random(n) < 0.75
        vel[~act] = np.nan  # whatever an inactive row holds must not leak anywhere
        out = orca_velocities(pos, vel, rad, pref, vmax, perc, resp, TAU, DT, segs, vis, active=act)
        sp = np.sqrt(out[act, 0] ** 2 + out[act, 1] ** 2)
        assert np.all(sp <= vmax[act])
        assert np.all(np.isfinite(out[act]))
        assert np.array_equal(out[~act], vel[~act], equal_nan=True)


def test_inactive_agent_is_nobodys_neighbour():
    rng = np.random.default_rng(3)
    pos, vel, rad, pref, vmax, perc, resp, segs, vis = _random_scene(rng, 8)
    perc[:] = True
    act = np.ones(8, bool)
    act[2] = False
    far = pos.copy()
    far[2] = (500.0, 500.0)
    a = orca_velocities(pos, vel, rad, pref, vmax, perc, resp, TAU, DT, segs, vis, active=act)
    b = orca_velocities(far, vel, rad, pref, vmax, perc, resp, TAU, DT, segs, vis, active=act)
    assert np.array_equal(a, b)


@pytest.mark.parametrize("max_neighbours", [3, 10])
@pytest.mark.parametrize("seed", range(4))
def test_unperceived_agent_equals_far_away_agent_bit_for_bit(seed, max_neighbours):
    rng = np.random.default_rng(seed)
    n, j, kn = 9, 4, max_neighbours
    pos, vel, rad, pref, vmax, perc, resp, segs, vis = _random_scene(rng, n)
    perc[:, j] = False
    perc[j, :] = False  # j is non-reactive, so its own row is the same in both runs too
    vis[j, :] = False
    far = pos.copy()
    far[j] = (1.0e3, -1.0e3)
    near = pos.copy()
    near[j] = pos[(j + 1) % n] + (0.1, 0.0)  # overlapping someone: the strongest possible effect
    state_far, state_near = (far, vel.copy()), (near, vel.copy())
    for _ in range(30):  # stays identical along a whole rollout
        outs = []
        for p, v in (state_far, state_near):
            outs.append(
                orca_velocities(p, v, rad, pref, vmax, perc, resp, TAU, DT, segs, vis, max_neighbours=kn)
            )
        assert np.array_equal(outs[0], outs[1])
        state_far = (state_far[0] + outs[0] * DT, outs[0])
        state_near = (state_near[0] + outs[1] * DT, outs[1])
    # Perceived by one agent k only: everyone else's rows are still untouched.
    k = (j + 1) % n  # the agent j overlaps
    perc_k = perc.copy()
    perc_k[k, j] = True
    a = orca_velocities(far, vel, rad, pref, vmax, perc, resp, TAU, DT, segs, vis, max_neighbours=kn)
    b = orca_velocities(near, vel, rad, pref, vmax, perc_k, resp, TAU, DT, segs, vis, max_neighbours=kn)
    others = np.array([i for i in range(n) if i != k])
    assert np.array_equal(a[others], b[others])
    assert not np.array_equal(a[k], b[k])  # and k does react (the test is not vacuous)


# ----------------------------------------------------------------- vectorised vs reference
def _random_lp_case(rng):
    n_s = int(rng.integers(0, 4))
    n_a = int(rng.integers(0, 13))
    radius = float(rng.uniform(0.2, 2.0))
    lines = []
    for _ in range(n_s):
        a = rng.uniform(0, 2 * math.pi)
        nx, ny = math.cos(a), math.sin(a)
        b = float(rng.uniform(-0.2, 1.5)) * radius
        lines.append(((b * nx, b * ny), (-ny, nx)))
    for _ in range(n_a):
        a = rng.uniform(0, 2 * math.pi)
        d = (math.cos(a), math.sin(a))
        if lines and rng.random() < 0.1:  # exact and near parallels exercise the EPS branches
            d0 = lines[int(rng.integers(len(lines)))][1]
            sgn = 1.0 if rng.random() < 0.5 else -1.0
            d = (sgn * d0[0], sgn * d0[1])
        lines.append((tuple(rng.uniform(-1.5, 1.5, 2) * radius), d))
    pref = tuple(rng.normal(0, 1.2, 2) * radius)
    return lines, n_s, radius, pref


def test_vectorised_lp_matches_scalar_reference():
    rng = np.random.default_rng(2024)
    cases = [_random_lp_case(rng) for _ in range(400)]
    s_cols, a_cols = 5, 18  # wider than any case: the rest are holes holding NaN
    m, width = len(cases), s_cols + a_cols
    arr = {k: np.full((m, width), np.nan) for k in ("px", "py", "dx", "dy")}
    valid = np.zeros((m, width), bool)
    radius, ox, oy = np.zeros(m), np.zeros(m), np.zeros(m)
    for r, (lines, n_s, rad, pref) in enumerate(cases):
        cols = np.concatenate([
            np.sort(rng.choice(s_cols, n_s, replace=False)),
            s_cols + np.sort(rng.choice(a_cols, len(lines) - n_s, replace=False)),
        ]).astype(int)
        for c, ((px, py), (dx, dy)) in zip(cols, lines):
            arr["px"][r, c], arr["py"][r, c], arr["dx"][r, c], arr["dy"][r, c] = px, py, dx, dy
            valid[r, c] = True
        radius[r], ox[r], oy[r] = rad, pref[0], pref[1]
    vx, vy = _solve_lp(arr["px"], arr["py"], arr["dx"], arr["dy"], valid, s_cols, radius, ox, oy)
    n_lp3 = 0
    for r, (lines, n_s, rad, pref) in enumerate(cases):
        ref = _ref_solve(lines, n_s, rad, pref)
        n_lp3 += _ref_lp2(lines, rad, pref, False)[0] < len(lines)
        assert abs(vx[r] - ref[0]) <= 1e-9 and abs(vy[r] - ref[1]) <= 1e-9, (r, (vx[r], vy[r]), ref)
    assert 40 <= n_lp3 <= 360  # both the feasible and the linearProgram3 paths are covered


def test_orca_velocities_match_scalar_reference():
    rng = np.random.default_rng(11)
    k_max = 5
    for _ in range(40):
        n = int(rng.integers(1, 12))
        pos, vel, rad, pref, vmax, perc, resp, segs, vis = _random_scene(rng, n)
        act = rng.random(n) < 0.85
        out = orca_velocities(
            pos, vel, rad, pref, vmax, perc, resp, TAU, DT, segs, vis,
            static_time_horizon=0.8, max_neighbours=k_max, active=act,
        )
        for i in np.flatnonzero(act):
            ref = _ref_orca_agent(i, pos, vel, rad, pref, vmax, perc, resp, segs, vis, 0.8, k_max, act)
            sp = math.hypot(*ref)
            if sp > vmax[i]:  # the package also clips onto the speed limit
                ref = (ref[0] * vmax[i] / sp, ref[1] * vmax[i] / sp)
            assert np.allclose(out[i], ref, rtol=0.0, atol=1e-9), (i, out[i], ref)


def test_non_positive_horizon_is_rejected():
    args = (np.zeros((1, 2)), np.zeros((1, 2)), np.ones(1), np.zeros((1, 2)), np.ones(1),
            np.zeros((1, 1), bool), np.ones((1, 1)))
    with pytest.raises(ValueError, match="time_horizon"):
        orca_velocities(*args, 0.0, DT)
    with pytest.raises(ValueError, match="dt"):
        orca_velocities(*args, TAU, 0.0)
