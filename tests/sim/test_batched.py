"""The batched simulator paths equal their one-at-a-time definitions exactly (issue 18)."""

from __future__ import annotations

import numpy as np
import pytest

from jppd_core import config
from jppd_core.sim import lidar, simulator_fingerprint
from jppd_core.sim.geometry import swept_static_clearance, swept_static_clearances
from jppd_core.sim.orca import orca_velocities
from jppd_core.sim.population import MAX_TRIES, _free_point
from jppd_core.sim.social_force import social_force_velocities
from jppd_core.types import StaticMap


def random_map(rng: np.random.Generator) -> StaticMap:
    segs = rng.random((int(rng.integers(0, 10)), 2, 2)) * 10
    segs[: len(segs) // 2, 1, 1] = segs[: len(segs) // 2, 0, 1]  # some axis-aligned walls
    discs = np.column_stack([rng.random((2, 2)) * 10, rng.uniform(0.1, 0.6, 2)])
    box = np.array([[4.0, 4.0], [5.0, 4.0], [5.0, 4.6], [4.0, 4.6]])
    return StaticMap(segments=segs, discs=discs, polygons=(box,))


def test_simulator_fingerprint_is_stable_hex() -> None:
    fp = simulator_fingerprint()
    assert len(fp) == 16 and int(fp, 16) >= 0
    assert simulator_fingerprint() == fp


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_visible_pairs_equals_visible_per_pair(seed: int) -> None:
    rng = np.random.default_rng(seed)
    for _ in range(60):
        m = random_map(rng)
        n = int(rng.integers(0, 25))
        obs = rng.random((n, 2)) * 10
        tgt = rng.random((n, 2)) * 10
        if n > 2:
            tgt[0] = np.round(tgt[0])
            obs[1] = np.round(obs[1])
        r = rng.uniform(0.0, 0.4, n)
        got = lidar.visible_pairs(obs, tgt, r, m.all_segments(), m.discs)
        want = [bool(lidar.visible(obs[k], tgt[k : k + 1], r[k : k + 1], m.all_segments(), m.discs)[0]) for k in range(n)]
        assert got.tolist() == want


@pytest.mark.parametrize("seed", [0, 1])
def test_swept_static_clearances_equal_the_single_sweep(seed: int) -> None:
    rng = np.random.default_rng(seed)
    m = random_map(rng)
    p0 = rng.random((400, 2)) * 10
    p1 = p0 + rng.normal(size=(400, 2)) * 0.6
    p1[::5] = p0[::5]  # standing still
    got = swept_static_clearances(p0, p1, 0.2, m)
    want = np.array([swept_static_clearance(a, b, 0.2, m) for a, b in zip(p0, p1)])
    assert np.array_equal(got, want)


@pytest.mark.parametrize("seed", [0, 1])
def test_motion_models_rows_subset_equals_the_full_call(seed: int) -> None:
    """``rows=`` computes only those rows, bit-identical to the full call; the rest keep their velocity."""
    rng = np.random.default_rng(seed)
    for trial in range(40):
        n = int(rng.integers(1, 30))
        pos = rng.random((n, 2)) * rng.choice([2.0, 8.0])
        if trial % 4 == 0 and n > 2:
            pos[1] = pos[0]  # coincident agents
        vel = rng.normal(size=(n, 2)) * 0.8
        rad = rng.uniform(0.15, 0.4, n)
        pref = rng.normal(size=(n, 2))
        vmax = rng.uniform(0.5, 1.8, n)
        perc = rng.random((n, n)) < 0.7
        resp = np.where(rng.random((n, n)) < 0.5, 0.5, 1.0)
        act = rng.random(n) < 0.85
        rows = rng.random(n) < 0.5
        segs = rng.random((int(rng.integers(0, 8)), 2, 2)) * 8
        sel = act & rows
        full = orca_velocities(pos, vel, rad, pref, vmax, perc, resp, 2.0, 0.1, segments=segs, active=act)
        part = orca_velocities(pos, vel, rad, pref, vmax, perc, resp, 2.0, 0.1, segments=segs, active=act, rows=rows)
        assert np.array_equal(full[sel], part[sel]) and np.array_equal(part[~sel], vel[~sel])
        full = social_force_velocities(pos, vel, rad, pref, vmax, perc, 0.1, segments=segs, active=act)
        part = social_force_velocities(pos, vel, rad, pref, vmax, perc, 0.1, segments=segs, active=act, rows=rows)
        assert np.array_equal(full[sel], part[sel]) and np.array_equal(part[~sel], vel[~sel])


def reference_free_point(rng, rect, radius, keep_clear, static_map, taken):
    """The one-draw-at-a-time spawn loop the batched ``_free_point`` reproduces."""
    lo, hi = np.array(rect.min), np.array(rect.max)
    p = lo + rng.random(2) * (hi - lo)
    for _ in range(MAX_TRIES):
        ok = all(np.linalg.norm(p - c) >= r + radius for c, r in keep_clear)
        ok = ok and swept_static_clearance(p, p, radius, static_map) > 0.05
        ok = ok and all(np.linalg.norm(p - q) >= radius + rq + 0.1 for q, rq in taken)
        if ok:
            return p
        p = lo + rng.random(2) * (hi - lo)
    return p


@pytest.mark.parametrize("crowd", [0, 5, 40, 400])
def test_free_point_draws_what_the_loop_draws_and_leaves_the_stream_alike(crowd: int) -> None:
    rng_m = np.random.default_rng(7)
    m = random_map(rng_m)
    rect = config.Rect(min=(3.0, 3.0), max=(6.0, 6.0))
    taken = [(rng_m.random(2) * 3 + 3, 0.25) for _ in range(crowd)]
    keep = [(np.array([4.5, 4.5]), 0.8)]
    for seed in range(5):
        a, b = np.random.default_rng(seed), np.random.default_rng(seed)
        got = _free_point(a, rect, 0.25, keep, m, taken)
        want = reference_free_point(b, rect, 0.25, keep, m, taken)
        assert np.array_equal(got, want)
        assert a.bit_generator.state == b.bit_generator.state


def _orca_case(rng: np.random.Generator, trial: int) -> dict:
    """Random ORCA inputs in the regimes the world and the planner meet: free, crowded, overlapping
    or coincident agents, walls on grid coordinates (zeros, axis-aligned), degenerate segments."""
    n = int(rng.integers(1, 18))
    spread = rng.choice([1.0, 3.0, 8.0])
    pos = rng.random((n, 2)) * spread
    if trial % 5 == 0:
        pos = np.round(pos, 1)  # exact ties of distances, coincident agents
    if trial % 7 == 0 and n > 2:
        pos[2] = pos[0]
    vel = rng.normal(size=(n, 2)) * rng.choice([0.0, 0.3, 1.0])
    rad = rng.uniform(0.15, 0.45, n)
    pref = rng.normal(size=(n, 2)) * rng.choice([0.5, 1.0, 2.0])
    vmax = rng.uniform(0.0 if trial % 11 == 0 else 0.3, 1.8, n)
    perc = rng.random((n, n)) < 0.8
    resp = rng.choice([0.0, 0.5, 1.0], size=(n, n))
    segs = rng.random((int(rng.integers(0, 12)), 2, 2)) * spread
    if len(segs) > 2:
        segs[0, 1] = segs[0, 0]  # a zero-length segment
        segs[1, :, 0] = 0.0  # a wall on x = 0
        segs = np.round(segs, 1) if trial % 3 == 0 else segs
    vis = rng.random((n, len(segs))) < 0.9 if trial % 2 else None
    return dict(positions=pos, velocities=vel, radii=rad, pref_velocities=pref, max_speeds=vmax, perceives=perc,
                responsibility=resp, time_horizon=float(rng.choice([1.0, 2.0, 5.0])), dt=0.1, segments=segs,
                segment_visible=vis, static_time_horizon=1.0, max_neighbours=int(rng.integers(1, 11)))


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_orca_one_row_scalar_path_equals_the_array_path(seed: int, monkeypatch: pytest.MonkeyPatch) -> None:
    """A single row (the orca planner's call) goes through the scalar path; its velocity is bit for
    bit the array path's (bytes compared, so a zero's sign counts too), feasible or not."""
    import jppd_core.sim.orca as orca

    rng = np.random.default_rng(seed)
    counts = {"scalar": 0, "lp1": 0}
    real_one, real_lp1 = orca._one_row, orca._one_lp1

    def counting_one(*a, **k):
        out = real_one(*a, **k)
        counts["scalar"] += out is not None
        return out

    def counting_lp1(*a):
        counts["lp1"] += 1
        return real_lp1(*a)

    monkeypatch.setattr(orca, "_one_lp1", counting_lp1)
    trials = 400
    for trial in range(trials):
        case = _orca_case(rng, trial)
        n = case["positions"].shape[0]
        active = rng.random(n) < 0.9 if trial % 4 == 1 else None
        rows = np.zeros(n, bool)
        rows[int(rng.integers(0, n))] = True
        monkeypatch.setattr(orca, "_one_row", counting_one)
        got = orca_velocities(**case, active=active, rows=rows)
        monkeypatch.setattr(orca, "_one_row", lambda *a, **k: None)  # the array path
        want = orca_velocities(**case, active=active, rows=rows)
        assert got.tobytes() == want.tobytes(), trial
    assert counts["scalar"] > trials // 4  # many rows took the scalar path (infeasible ones: the array path) ...
    assert counts["lp1"] > 100  # ... and its incremental program, not only free rows


def reference_actuator(cur, heading, cmd, yaw, limits, dt):
    """``apply_actuator_limits`` as it was written on arrays (holonomic): the scalar path's definition."""
    from jppd_core.sim.robot import _clip_norm, _norm

    cur = np.asarray(cur, dtype=np.float64).reshape(2)
    cmd = np.asarray(cmd, dtype=np.float64).reshape(2)
    yaw_rate = float(np.clip(yaw, -limits.max_yaw_rate, limits.max_yaw_rate))
    step = limits.max_accel * dt
    cmd = _clip_norm(cmd, limits.max_speed)
    v = cur + _clip_norm(cmd - cur, step)
    return _clip_norm(v, max(limits.max_speed, _norm(cur) - step)), yaw_rate


@pytest.mark.parametrize("seed", [0, 1])
def test_actuator_scalar_path_equals_the_array_definition(seed: int) -> None:
    from jppd_core.sim.robot import apply_actuator_limits
    from jppd_core.types import RobotLimits

    rng = np.random.default_rng(seed)
    for trial in range(3000):
        limits = RobotLimits("holonomic", 0.2, float(rng.choice([0.0, 0.5, 1.0, 1.2])),
                             float(rng.choice([0.0, 1.5, 3.0])), float(rng.choice([0.0, 1.0, 2.5])))
        scale = rng.choice([0.0, 0.01, 1.0, 3.0])
        cur = rng.normal(size=2) * scale
        cmd = rng.normal(size=2) * rng.choice([0.0, 1.0, 5.0])
        if trial % 9 == 0:
            cmd = cur.copy()  # no change asked
        if trial % 13 == 0:
            cmd[0], cur[1] = -0.0, -0.0
        yaw = float(rng.choice([0.0, -0.0, limits.max_yaw_rate, -limits.max_yaw_rate, rng.normal() * 3]))
        out = apply_actuator_limits(cur, 0.3, cmd, yaw, limits, 0.1)
        v, w = reference_actuator(cur, 0.3, cmd, yaw, limits, 0.1)
        assert out.velocity.tobytes() == v.tobytes() and out.velocity.dtype == v.dtype, trial
        assert np.float64(out.yaw_rate).tobytes() == np.float64(w).tobytes() and not out.rejected_non_finite


def test_orca_planner_geometry_helpers_equal_their_array_definitions() -> None:
    """``disc_segments`` (cached ring, no np.roll) and ``segment_distances`` (x / y arrays) of the
    orca planner give the values of the definitions they replaced, bit for bit."""
    from jppd_builtin.orca_planner import disc_segments, segment_distances

    def old_disc_segments(discs, sides):
        angles = 2 * np.pi * np.arange(sides) / sides
        ring = np.stack([np.cos(angles), np.sin(angles)], axis=-1)
        reach = discs[:, 2] / np.cos(np.pi / sides)
        vertices = discs[:, None, :2] + reach[:, None, None] * ring[None]
        return np.stack([vertices, np.roll(vertices, -1, axis=1)], axis=2).reshape(-1, 2, 2)

    def old_segment_distances(point, segments):
        a, b = segments[:, 0], segments[:, 1]
        ab = b - a
        denom = np.maximum(np.sum(ab * ab, axis=1), 1e-12)
        t = np.clip(np.sum((point - a) * ab, axis=1) / denom, 0.0, 1.0)
        return np.linalg.norm(a + t[:, None] * ab - point, axis=1)

    rng = np.random.default_rng(3)
    for trial in range(300):
        d = int(rng.integers(1, 4))
        discs = np.column_stack([rng.normal(size=(d, 2)) * 5, rng.uniform(0.1, 1.0, d)])
        sides = int(rng.integers(3, 20))
        got, want = disc_segments(discs, sides), old_disc_segments(discs, sides)
        assert got.tobytes() == want.tobytes() and got.shape == want.shape
        segs = rng.normal(size=(int(rng.integers(0, 30)), 2, 2)) * 6
        if len(segs) > 1:
            segs[0, 1] = segs[0, 0]  # zero length
            segs[1, :, 1] = 0.0
        point = rng.normal(size=2) * 4
        assert segment_distances(point, segs).tobytes() == old_segment_distances(point, segs).tobytes()
    assert disc_segments(np.zeros((0, 3)), 12).shape == (0, 2, 2)


def test_ground_truth_history_equals_the_row_by_row_fill() -> None:
    """The tracker's (N, H, 2) history built in one array equals the row-by-row fill it replaced."""
    from collections import deque

    from jppd_builtin.ground_truth import history_array

    rng = np.random.default_rng(4)
    for trial in range(200):
        H = int(rng.integers(1, 10))
        pasts = [deque((rng.normal(size=2) for _ in range(int(rng.integers(1, H + 1)))), maxlen=H)
                 for _ in range(int(rng.integers(1, 12)))]
        want = np.zeros((len(pasts), H, 2))
        want_valid = np.zeros((len(pasts), H), bool)
        for row, dq in enumerate(pasts):
            past = np.array(dq)
            want[row, H - len(past):] = past
            want[row, : H - len(past)] = past[0]
            want_valid[row, H - len(past):] = True
        got, got_valid = history_array(pasts, H)
        assert got.tobytes() == want.tobytes() and got.shape == want.shape
        assert got_valid.dtype == bool and np.array_equal(got_valid, want_valid)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_orca_many_rows_scalar_lp_equals_the_array_path(seed: int, monkeypatch: pytest.MonkeyPatch) -> None:
    """Many rows (the participants' call): each row's linear program on Python floats, LP3 included,
    gives the array path's velocity bit for bit (bytes compared, a zero's sign too); crowded and
    coincident agents, zero velocities and speed limits, infeasible programs (LP3) among them."""
    import jppd_core.sim.orca as orca

    rng = np.random.default_rng(100 + seed)
    counts = {"rows": 0, "lp3": 0, "lp3_inner_fail": 0, "fallback": 0}
    real_lp, real_lp3, real_lp2 = orca._one_lp, orca._one_lp3, orca._one_lp2

    def counting_lp(*a):
        counts["rows"] += 1
        try:
            return real_lp(*a)
        except orca._Fallback:
            counts["fallback"] += 1
            raise

    def counting_lp3(*a):
        counts["lp3"] += 1
        return real_lp3(*a)

    def counting_lp2(lines, radius, optx, opty, direction_opt=False):
        out = real_lp2(lines, radius, optx, opty, direction_opt)
        counts["lp3_inner_fail"] += direction_opt and out[2] < len(lines)
        return out

    monkeypatch.setattr(orca, "_one_lp", counting_lp)
    monkeypatch.setattr(orca, "_one_lp3", counting_lp3)
    monkeypatch.setattr(orca, "_one_lp2", counting_lp2)
    real_rows = orca._scalar_rows
    trials = 500
    for trial in range(trials):
        case = _orca_case(rng, trial)
        n = case["positions"].shape[0]
        if trial % 3 == 0:  # a crowd inside each other's discs: infeasible programs
            case["positions"] = rng.random((n, 2)) * 0.6
            case["max_speeds"] = rng.uniform(0.0, 0.5, n)
        if trial % 8 == 0:
            case["velocities"] = np.zeros((n, 2))
            case["pref_velocities"] = np.zeros((n, 2))
        active = rng.random(n) < 0.9 if trial % 4 == 1 else None
        rows = rng.random(n) < 0.7 if trial % 2 else None
        monkeypatch.setattr(orca, "_scalar_rows", real_rows)
        monkeypatch.setattr(orca, "_one_row", lambda *a, **k: None)  # one row: the many-row path too
        got = orca_velocities(**case, active=active, rows=rows)
        monkeypatch.setattr(orca, "_scalar_rows", lambda *a: None)  # the array path
        want = orca_velocities(**case, active=active, rows=rows)
        assert got.tobytes() == want.tobytes(), trial
    assert counts["rows"] > 2000
    assert counts["lp3"] > 200 and counts["lp3_inner_fail"] > 0  # infeasible rows, LP3's noise case too
    assert counts["fallback"] > 0  # rows with a +0 / -0 bound tie went the array path beside scalar rows


def test_orca_scalar_lp3_equals_the_array_lp3_on_degenerate_lines() -> None:
    """``_one_lp`` against ``_solve_lp`` on hand-made line sets: parallel and anti-parallel lines,
    lines on exact grid values (ties, +0 / -0), a zero speed limit, all-infeasible agent lines."""
    import jppd_core.sim.orca as orca

    rng = np.random.default_rng(7)
    done = lp3 = 0
    for trial in range(3000):
        n_s = int(rng.integers(0, 3))
        n_a = int(rng.integers(1, 7))
        n = n_s + n_a
        ang = rng.choice([0.0, 0.5, 1.0, 1.5, 2.0, 3.0], n) * np.pi / 2 if trial % 2 else rng.random(n) * 2 * np.pi
        d = np.column_stack([np.cos(ang), np.sin(ang)])
        if trial % 3 == 0:
            d = np.round(d, 0) + 0.0  # exact unit axes
        p = rng.normal(size=(n, 2)) * rng.choice([0.1, 0.5, 2.0])
        if trial % 5 == 0:
            p = np.round(p, 0) * rng.choice([0.0, -0.0, 1.0])
        if trial % 7 == 0 and n > 1:
            p[1], d[1] = p[0], -d[0]  # an anti-parallel pair on one line
        radius = float(rng.choice([0.0, 0.3, 1.0, 1.5]))
        opt = rng.normal(size=2) * rng.choice([0.0, 1.0, 3.0])
        lines = [tuple(map(float, (p[i, 0], p[i, 1], d[i, 0], d[i, 1]))) for i in range(n)]
        try:
            got = orca._one_lp(lines, n_s, radius, float(opt[0]), float(opt[1]))
        except orca._Fallback:
            continue
        done += 1
        lp3 += orca._one_lp2(lines, radius, float(opt[0]), float(opt[1]))[2] < n
        arr = [np.array([[v[c] for v in lines]]) for c in range(4)]
        wx, wy = orca._solve_lp(*arr, np.ones((1, n), bool), n_s, np.array([radius]), opt[:1], opt[1:])
        assert np.array(got).tobytes() == np.array([wx[0], wy[0]]).tobytes(), trial
    assert done > 2500 and lp3 > 500


def reference_sight_clear(o, v, sg, dc):
    """lidar's ``_sight_clear`` as it was before its static columns were cached (605f482)."""
    ox, oy = np.ascontiguousarray(o[:, 0]), np.ascontiguousarray(o[:, 1])
    vx, vy = np.ascontiguousarray(v[:, 0]), np.ascontiguousarray(v[:, 1])
    clear = np.ones(o.shape[0], dtype=bool)
    if len(sg):
        px, py = sg[:, 0, 0, None], sg[:, 0, 1, None]
        ex, ey = sg[:, 1, 0, None] - px, sg[:, 1, 1, None] - py
        wx, wy = px - ox, py - oy
        denom = vx * ey - vy * ex
        ok = np.abs(denom) > lidar._PARALLEL_EPS
        safe = np.where(ok, denom, 1.0)
        t = (wx * ey - wy * ex) / safe
        cand = (ok & (t >= 0.0) & (t <= 1.0)).ravel().nonzero()[0]
        if len(cand):
            line = cand % o.shape[0]
            u = (wx.ravel()[cand] * vy[line] - wy.ravel()[cand] * vx[line]) / safe.ravel()[cand]
            clear[line[(u >= 0.0) & (u <= 1.0)]] = False
    if len(dc):
        cx, cy, cr = dc[:, 0, None], dc[:, 1, None], dc[:, 2, None]
        cmx, cmy = cx - ox, cy - oy
        vv = np.maximum(vx * vx + vy * vy, 1e-300)
        s = np.clip((vx * cmx + vy * cmy) / vv, 0.0, 1.0)
        dx, dy = ox + s * vx - cx, oy + s * vy - cy
        clear &= ~(dx * dx + dy * dy < cr ** 2).any(axis=0)
    return clear


def test_cached_static_terms_equal_fresh_ones() -> None:
    """``segment_terms`` (ORCA's static lines, the social-force wall push) and lidar's
    ``_sight_terms`` (line of sight) keep the last geometry's columns: each call returns exactly
    what the computation from scratch gives, for a new geometry as for the cached one, and line of
    sight equals its uncached definition; the wall push is the same cached or fresh."""
    import jppd_core.sim.geometry as geometry
    from jppd_core.sim.social_force import SocialForceParams, _wall_forces

    rng = np.random.default_rng(11)
    maps = [np.round(rng.random((int(rng.integers(0, 9)), 2, 2)) * 8, int(rng.integers(0, 3))) for _ in range(6)]
    maps.append(np.array([[[1.0, 1.0], [1.0, 1.0]], [[0.0, 0.0], [0.0, 5.0]]]))  # zero length, x = 0
    for trial in range(80):
        seg = maps[trial % len(maps)] if trial % 4 else maps[int(rng.integers(0, len(maps)))]
        ax, ay = seg[:, 0, 0], seg[:, 0, 1]
        abx, aby = seg[:, 1, 0] - ax, seg[:, 1, 1] - ay
        ab_sq = abx * abx + aby * aby
        has_len = ab_sq > 0.0
        want = (ax, ay, abx, aby, np.where(has_len, ab_sq, 1.0), has_len)
        got = geometry.segment_terms(seg)
        for g, w in zip(got[:6], want):
            assert g.tobytes() == w.tobytes() and g.shape == w.shape and not g.flags.writeable
        assert got[6] == bool(has_len.all())
        n_disc = int(rng.integers(0, 3))
        discs = np.column_stack([np.round(rng.random((n_disc, 2)) * 8, 1), rng.uniform(0.1, 0.5, n_disc)])
        sg, dc = lidar._as_segments(seg), lidar._as_discs(discs)
        o = np.round(rng.random((30, 2)) * 8, 1)
        v = np.round(rng.random((30, 2)) * 8, 1) - o
        v[:3] = 0.0  # zero-length sight lines
        for _ in range(2):  # fresh, then cached
            terms = lidar._sight_terms(sg, dc)
            assert np.array_equal(lidar._sight_clear(o, v, terms), reference_sight_clear(o, v, sg, dc))
        params = SocialForceParams()
        pos, rad = rng.random((5, 2)) * 8, rng.uniform(0.2, 0.4, 5)
        geometry._SEGMENT_TERMS = (None, None)
        fresh = _wall_forces(pos, rad, seg, None, params) if len(seg) else None
        if fresh is not None:
            cached = _wall_forces(pos, rad, seg, None, params)
            assert all(a.tobytes() == b.tobytes() for a, b in zip(fresh, cached))


def test_perception_observer_terms_cached_equal_fresh() -> None:
    """The world's perception keeps the observer set's terms between cycles: over an episode of
    entries and exits, every cycle's (N + 1, N + 1) perception equals the one computed with the
    cache emptied first."""
    from pathlib import Path

    from jppd_core.scenario_loading import load_scenario
    from jppd_core.sim.world import World

    root = Path(__file__).resolve().parents[2]
    sc = load_scenario(root / "scenarios" / "plaza_crossing.yaml", ["participants.populations.0.count=7"])
    world = World(sc, 3)
    world.reset()
    real = World._participant_perception
    checked = []

    def both(self, pos, vel, radii):
        got = real(self, pos, vel, radii)
        self._observer_cache = None
        want = real(self, pos, vel, radii)
        assert got.tobytes() == want.tobytes()
        checked.append(int(got.sum()))
        return got

    World._participant_perception = both
    try:
        for _ in range(120):
            world.step(np.array([0.6, 0.0]), 0.0)
    finally:
        World._participant_perception = real
    assert len(checked) >= 100 and sum(checked) > 0
