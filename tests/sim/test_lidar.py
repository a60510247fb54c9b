"""Ray casting, the simulated LiDAR and line of sight (jppd_core.sim.lidar)."""

from __future__ import annotations

import numpy as np
import pytest

from jppd_core import config
from jppd_core.sim.lidar import beam_angles, cast_rays, simulate_scan, visible

NO_DISCS = np.zeros((0, 3))
NO_SEGS = np.zeros((0, 2, 2))


def test_single_disc_at_known_range():
    discs = np.array([[5.0, 0.0, 0.5]])
    r = cast_rays(np.zeros(2), np.array([0.0, np.pi, np.pi / 2]), 12.0, discs, NO_SEGS)
    assert r[0] == pytest.approx(4.5, abs=1e-12)
    assert np.isinf(r[1]) and np.isinf(r[2])
    # a grazing ray at the tangent angle still hits, just outside it misses
    tangent = np.arcsin(0.5 / 5.0)
    r = cast_rays(np.zeros(2), np.array([tangent - 1e-9, tangent + 1e-6]), 12.0, discs, NO_SEGS)
    assert np.isfinite(r[0]) and np.isinf(r[1])


def test_wall_segment_and_range_max():
    wall = np.array([[[3.0, -1.0], [3.0, 1.0]]])
    angles = np.array([0.0, np.arctan2(1.0, 3.0), np.arctan2(1.5, 3.0), np.pi])
    r = cast_rays(np.zeros(2), angles, 12.0, NO_DISCS, wall)
    assert r[0] == pytest.approx(3.0)
    assert r[1] == pytest.approx(np.hypot(3.0, 1.0))  # the end point counts
    assert np.isinf(r[2]) and np.isinf(r[3])
    assert np.isinf(cast_rays(np.zeros(2), np.array([0.0]), 2.9, NO_DISCS, wall)[0])


def test_near_disc_occludes_far_disc_and_wall():
    discs = np.array([[6.0, 0.0, 0.5], [2.0, 0.0, 0.3]])
    wall = np.array([[[9.0, -5.0], [9.0, 5.0]]])
    r = cast_rays(np.zeros(2), np.array([0.0]), 12.0, discs, wall)
    assert r[0] == pytest.approx(1.7)
    # without the near disc the far one shows, without both the wall does
    assert cast_rays(np.zeros(2), np.array([0.0]), 12.0, discs[:1], wall)[0] == pytest.approx(5.5)
    assert cast_rays(np.zeros(2), np.array([0.0]), 12.0, NO_DISCS, wall)[0] == pytest.approx(9.0)


def test_origin_inside_disc_reads_zero_and_scan_drops_it():
    discs = np.array([[0.0, 0.0, 0.2]])
    assert np.all(cast_rays(np.zeros(2), np.linspace(0, 6, 5), 12.0, discs, NO_SEGS) == 0.0)
    lidar = config.Lidar(beams=16, noise_std=0.0)
    _, ranges = simulate_scan(np.zeros(2), 0.0, lidar, discs, NO_SEGS, np.random.default_rng(0))
    assert np.all(np.isinf(ranges))  # below range_min: why the robot's own disc is never passed


def test_scan_frame_fov_and_noise():
    lidar = config.Lidar(beams=181, fov_deg=180.0, noise_std=0.0)
    angles = beam_angles(lidar)
    assert angles[0] == pytest.approx(-np.pi / 2) and angles[-1] == pytest.approx(np.pi / 2)
    full = beam_angles(config.Lidar(beams=450))
    assert full.shape == (450,) and full[0] == pytest.approx(-np.pi) and 0.0 in full
    assert full[-1] < np.pi  # no duplicate beam
    # robot at (0, 0) heading +y; the disc straight ahead is at sensor angle 0
    discs = np.array([[0.0, 4.0, 0.5]])
    a, r = simulate_scan(np.zeros(2), np.pi / 2, lidar, discs, NO_SEGS, np.random.default_rng(0))
    assert r[np.argmin(np.abs(a))] == pytest.approx(3.5)
    noisy = config.Lidar(beams=181, fov_deg=180.0, noise_std=0.05)
    wall = np.array([[[-20.0, 5.0], [20.0, 5.0]]])
    _, r = simulate_scan(np.zeros(2), np.pi / 2, noisy, NO_DISCS, wall, np.random.default_rng(1))
    a = beam_angles(noisy)
    ok = np.isfinite(r)
    true = 5.0 / np.cos(a[ok])
    err = r[ok] - true
    assert abs(err.mean()) < 0.02 and 0.03 < err.std() < 0.07


def test_range_clipping():
    lidar = config.Lidar(beams=8, noise_std=0.0, range_min=0.5, range_max=3.0)
    discs = np.array([[0.4, 0.0, 0.1], [0.0, 2.0, 0.2], [-4.0, 0.0, 0.2]])
    a, r = simulate_scan(np.zeros(2), 0.0, lidar, discs, NO_SEGS, np.random.default_rng(0))
    by_angle = dict(zip(np.round(a, 6), r))
    assert np.isinf(by_angle[0.0])  # 0.3 m < range_min
    assert by_angle[round(np.pi / 2, 6)] == pytest.approx(1.8)
    assert np.isinf(by_angle[round(-np.pi, 6)])  # 3.8 m > range_max


def test_dropout_share_is_statistically_right():
    lidar = config.Lidar(beams=450, dropout=0.2, noise_std=0.0)
    wall_box = np.array([
        [[-5, -5], [5, -5]], [[5, -5], [5, 5]], [[5, 5], [-5, 5]], [[-5, 5], [-5, -5]],
    ], dtype=float)
    rng = np.random.default_rng(42)
    dropped = [np.isinf(simulate_scan(np.zeros(2), 0.0, lidar, NO_DISCS, wall_box, rng)[1]).mean()
               for _ in range(40)]
    # 18000 Bernoulli(0.2) draws: std of the mean ~0.003
    assert np.mean(dropped) == pytest.approx(0.2, abs=0.015)


def test_rng_state_after_scan_does_not_depend_on_world():
    lidar = config.Lidar(dropout=0.1)
    worlds = [
        (NO_DISCS, NO_SEGS),
        (np.array([[2.0, 0.0, 0.3]]), NO_SEGS),
        (np.array([[2.0, 0.0, 0.3], [0.0, -3.0, 0.4]]), np.array([[[-6, 6], [6, 6]]], dtype=float)),
    ]
    states = []
    for discs, segs in worlds:
        rng = np.random.default_rng(7)
        for _ in range(3):
            simulate_scan(np.zeros(2), 0.3, lidar, discs, segs, rng)
        states.append(rng.bit_generator.state["state"]["state"])
    assert len(set(states)) == 1
    # and removing a participant leaves every other beam's noise unchanged
    a1 = simulate_scan(np.zeros(2), 0.0, lidar, worlds[2][0], worlds[2][1], np.random.default_rng(3))[1]
    a2 = simulate_scan(np.zeros(2), 0.0, lidar, worlds[2][0][1:], worlds[2][1], np.random.default_rng(3))[1]
    changed = ~np.isclose(a1, a2, equal_nan=True) & ~(np.isinf(a1) & np.isinf(a2))
    hit_removed = np.isfinite(cast_rays(np.zeros(2), beam_angles(lidar), 12.0, worlds[2][0][:1], NO_SEGS))
    assert not np.any(changed & ~hit_removed)


def test_visible_through_gap_and_behind_wall():
    # a wall along x = 2 with a gap for |y| < 0.5
    segs = np.array([[[2.0, -5.0], [2.0, -0.5]], [[2.0, 0.5], [2.0, 5.0]]])
    targets = np.array([[4.0, 0.0], [4.0, 3.0], [1.0, 3.0], [4.0, 1.2]])
    radii = np.array([0.25, 0.25, 0.25, 0.3])
    vis = visible(np.zeros(2), targets, radii, segs, NO_DISCS)
    # through the gap, behind the wall, on this side of it, and peeking: centre hidden, rim seen
    assert vis.tolist() == [True, False, True, True]
    assert not visible(np.zeros(2), targets[3:], np.zeros(1), segs, NO_DISCS)[0]
    # a static disc blocks, participants are not passed in and never block
    prop = np.array([[2.0, 0.0, 0.4]])
    assert not visible(np.zeros(2), targets[:1], radii[:1], segs, prop)[0]
    assert visible(np.zeros(2), np.zeros((0, 2)), np.zeros(0), segs).shape == (0,)


def test_scan_450_beams_30_discs_60_segments_is_well_formed():
    # its speed (budget 2 ms) is a figure of benchmarks/unit_timings.py (lidar_scan)
    rng = np.random.default_rng(0)
    discs = np.c_[rng.uniform(0, 12, (30, 2)), rng.uniform(0.15, 0.45, 30)]
    segs = rng.uniform(0, 12, (60, 2, 2))
    lidar = config.Lidar()
    angles, ranges = simulate_scan(np.array([6.0, 6.0]), 0.3, lidar, discs, segs, rng)
    assert angles.shape == ranges.shape == (lidar.beams,)
    hits = ranges[np.isfinite(ranges)]
    assert hits.size > 0 and np.all((hits >= lidar.range_min) & (hits <= lidar.range_max))
