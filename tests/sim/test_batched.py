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
