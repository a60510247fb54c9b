"""Scripted obstacles of random_dynamic (jppd_core.sim.scripted)."""

from __future__ import annotations

import numpy as np
import pytest

from jppd_core import config
from jppd_core.sim.scripted import draw_scripted

REGION = (0.0, 0.0, 12.0, 12.0)
KEEP = [((1.5, 1.5), 1.0), ((10.5, 10.5), 1.0)]
TIMES = np.arange(-1.0, 60.0 + 1e-9, 0.02)  # includes the warm-up before t = 0
TOL = 1e-9


def _draw(pattern: str, seed: int, count: int = 6, **kw) -> object:
    sc = config.Scripted(count=count, patterns=[pattern], **kw)
    return draw_scripted(seed, sc, REGION, count, KEEP)


@pytest.mark.parametrize("pattern", config.ALL_PATTERNS)
def test_pattern_speed_band_region_and_keep_clear(pattern):
    for seed in range(4):
        obs = _draw(pattern, seed)
        assert obs.count == 6 and set(obs.patterns) == {pattern}
        assert np.all((obs.radii >= 0.15) & (obs.radii <= 0.45))
        pos, vel = obs.trajectory(TIMES)
        speed = np.linalg.norm(vel, axis=-1)
        assert speed.max() <= 0.6 + TOL
        assert np.all(obs.peak_speeds <= 0.6 + TOL)
        if pattern == "stop_and_go":
            moving = speed > TOL
            assert moving.any() and (~moving).any()
            assert speed[moving].min() >= 0.1 - TOL
        else:
            assert speed.min() >= 0.1 - TOL
        r = obs.radii[None, :, None]
        assert np.all(pos - r >= np.array(REGION[:2]) - TOL)
        assert np.all(pos + r <= np.array(REGION[2:]) + TOL)
        start = pos[np.searchsorted(TIMES, 0.0)]
        for c, kr in KEEP:
            assert np.all(np.linalg.norm(start - np.array(c), axis=1) >= kr + obs.radii - TOL)


@pytest.mark.parametrize("pattern", config.ALL_PATTERNS)
def test_velocity_is_the_derivative_of_position(pattern):
    obs = _draw(pattern, 11)
    h = 1e-5
    t = np.linspace(0.05, 59.0, 997)
    p_plus, _ = obs.trajectory(t + h)
    p_minus, _ = obs.trajectory(t - h)
    _, v = obs.trajectory(t)
    fd = (p_plus - p_minus) / (2 * h)
    ok = np.linalg.norm(fd - v, axis=-1) < 1e-4
    assert ok.mean() > 0.97  # all but the samples that straddle a wall bounce or a knot


def test_shape_of_each_pattern():
    t = np.arange(0.0, 30.0, 0.05)
    # linear and acceleration keep one direction until the first wall
    lin = _draw("linear", 3, count=1)
    _, v = lin.trajectory(t[:5])
    assert np.allclose(v, v[0])
    acc = _draw("acceleration", 3, count=1)
    _, v = acc.trajectory(np.array([0.0, 2.0]))
    assert np.linalg.norm(v[1]) > np.linalg.norm(v[0])
    dec = _draw("deceleration", 3, count=1)
    _, v = dec.trajectory(np.array([0.0, 2.0]))
    assert np.linalg.norm(v[1]) < np.linalg.norm(v[0])
    # circular comes back to its start after one period, inside the region without bouncing
    circ = _draw("circular", 3, count=1)
    m = circ.motions[0]
    period = 2 * np.pi / abs(m.turn_rate)
    p, _ = circ.trajectory(np.array([0.0, period]))
    assert np.allclose(p[0], p[1], atol=1e-9)
    p = circ.trajectory(np.linspace(0.0, period, 400, endpoint=False))[0][:, 0]
    centre = p.mean(axis=0)
    assert np.allclose(np.linalg.norm(p - centre, axis=1), m.speed / abs(m.turn_rate), atol=1e-2)
    # group members keep their fixed offsets
    grp = _draw("group_motion", 3, count=3)
    assert grp.groups.tolist() == [0, 0, 0]
    p, _ = grp.trajectory(t)
    d01 = np.linalg.norm(p[:, 0] - p[:, 1], axis=-1)
    assert np.allclose(d01, d01[0]) and d01[0] > grp.radii[0] + grp.radii[1]


def test_random_walk_turns_come_from_the_schedule():
    obs = _draw("random_walk", 5, count=1)
    m = obs.motions[0]
    assert m.knot_times[-1] + 4.0 >= 600.0  # the schedule covers the horizon, drawn up front
    _, v = obs.trajectory(np.array([m.knot_times[1] - 0.01, m.knot_times[1] + 0.01]))
    assert not np.allclose(v[0], v[1])


def test_same_seed_gives_identical_arrays():
    sc = config.Scripted(count=12)
    a = draw_scripted(123, sc, REGION, 12, KEEP)
    b = draw_scripted(123, sc, REGION, 12, KEEP)
    pa, va = a.trajectory(TIMES)
    pb, vb = b.trajectory(TIMES)
    assert np.array_equal(pa, pb) and np.array_equal(va, vb)
    assert a.patterns == b.patterns and np.array_equal(a.radii, b.radii)
    c = draw_scripted(124, sc, REGION, 12, KEEP)
    assert not np.array_equal(pa, c.trajectory(TIMES)[0])
    # state(t) agrees with trajectory
    p, v = a.state(7.3)
    assert np.array_equal(p, a.trajectory(np.array([7.3]))[0][0])


def test_more_obstacles_leave_the_first_ones_unchanged():
    """Documented choice: slot i draws from its own stream, so a longer list only appends."""
    sc = config.Scripted(count=16)
    for seed in range(5):
        big = draw_scripted(seed, sc, REGION, 16, KEEP)
        for n in (2, 4, 8, 12):
            small = draw_scripted(seed, sc, REGION, n, KEEP)
            assert small.count == n
            assert small.patterns == big.patterns[:n]
            assert np.array_equal(small.radii, big.radii[:n])
            for a, b in zip(small.motions, big.motions):  # parameters bit for bit
                assert type(a) is type(b)
                assert all(np.array_equal(vars(a)[k], vars(b)[k]) for k in vars(a))
            # positions to rounding: motions are evaluated in batches whose size follows the count
            np.testing.assert_allclose(small.trajectory(TIMES)[0], big.trajectory(TIMES)[0][:, :n], rtol=0, atol=1e-12)


def test_keep_clear_resamples_deterministically():
    sc = config.Scripted(count=8, patterns=["linear"])
    huge = [((6.0, 6.0), 4.0)]
    a = draw_scripted(9, sc, REGION, 8, huge)
    b = draw_scripted(9, sc, REGION, 8, huge)
    pa = a.state(0.0)[0]
    assert np.array_equal(pa, b.state(0.0)[0])
    assert np.all(np.linalg.norm(pa - 6.0, axis=1) >= 4.0 + a.radii)
    # the rest of an obstacle's parameters do not move when its start is resampled
    free = draw_scripted(9, sc, REGION, 8, [])
    assert np.array_equal(free.radii, a.radii)
    assert np.array_equal(free.state(0.0)[1], a.state(0.0)[1])
    assert not np.array_equal(free.state(0.0)[0], pa)
    with pytest.raises(ValueError, match="keep-clear"):
        draw_scripted(9, sc, REGION, 1, [((6.0, 6.0), 20.0)])


def test_rejects_a_generator():
    with pytest.raises(TypeError, match="seed"):
        draw_scripted(np.random.default_rng(0), config.Scripted(count=1), REGION, 1, [])


def test_zero_obstacles_and_zero_speed_band():
    empty = draw_scripted(0, config.Scripted(), REGION, 0, KEEP)
    p, v = empty.trajectory(TIMES)
    assert empty.count == 0 and p.shape == (TIMES.size, 0, 2) and v.shape == p.shape
    still = draw_scripted(0, config.Scripted(count=11, speed=(0.0, 0.0)), REGION, 11, KEEP)
    p, v = still.trajectory(TIMES)
    assert np.all(np.isfinite(p)) and np.abs(v).max() <= 1e-3 + TOL
