"""The ``kalman`` tracker: detection, filtering, track management, clock rules, closed loop."""

from __future__ import annotations

import dataclasses
import importlib.util
import json
import math
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("filterpy", reason="needs the [kalman] extra (filterpy)")

from jppd_core.config import ComponentSpec
from jppd_core.errors import ClockError
from jppd_core.loop import ClosedLoop, build_stack
from jppd_core.metrics import episode_metrics
from jppd_core.registry import Registry
from jppd_core.scenario_loading import load_scenario
from jppd_core.testing import make_context, observe_world, raycast
from jppd_core.tracking_metrics import TRACKING_KEYS
from jppd_core.types import LidarScan, Observation, StaticMap, Tracks
from jppd_kalman.detection import detect_discs, static_mask
from jppd_kalman.kalman_tracker import KalmanTracker

ROOT = Path(__file__).resolve().parents[1]
NO_MAP = StaticMap(np.zeros((0, 2, 2)), np.zeros((0, 3)), ())
DETECT = dict(static_tolerance=0.1, cluster_distance=0.3, min_points=1, default_radius=0.25, min_radius=0.15,
              max_radius=0.6)


def full_scan(circles: np.ndarray, segments: np.ndarray, rng: np.random.Generator, beams: int = 450,
              noise: float = 0.01) -> LidarScan:
    """A noisy 360-degree scan from the origin (planning frame = sensor frame)."""
    angles = -np.pi + 2 * np.pi * np.arange(beams) / beams
    ranges = raycast(angles, circles, segments, 12.0) + noise * rng.standard_normal(beams)
    return LidarScan(0.0, angles, ranges, 0.03, 12.0)


def observe(stamp: float, positions: np.ndarray, rng: np.random.Generator, *, robot=(0.0, 0.0), yaw=0.0,
            radii=None, world_map: StaticMap = NO_MAP, noise: float = 0.01) -> Observation:
    """A 450-beam observation of discs at world ``positions`` (N, 2) from a robot at ``robot``/``yaw``."""
    positions = np.asarray(positions, float).reshape(-1, 2)
    radii = np.full(len(positions), 0.25) if radii is None else np.asarray(radii, float)
    obs = observe_world(stamp, robot_position=np.asarray(robot, float), robot_yaw=yaw, robot_velocity=np.zeros(2),
                        goal=np.asarray(robot, float) + 10.0 * np.array([math.cos(yaw), math.sin(yaw)]),
                        ids=np.arange(len(positions)), positions=positions, velocities=np.zeros_like(positions),
                        radii=radii, world_map=world_map, kinematics="unicycle", beams=450, range_max=12.0)
    scan = obs.scan
    assert scan is not None
    noisy = LidarScan(scan.stamp, scan.angles, scan.ranges + noise * rng.standard_normal(scan.ranges.shape),
                      scan.range_min, scan.range_max)
    return dataclasses.replace(obs, scan=noisy)


def tracker(**params) -> KalmanTracker:
    t = KalmanTracker(make_context("unicycle", history_steps=8), params)
    t.reset(0)
    return t


def world_positions(obs: Observation, tracks: Tracks) -> np.ndarray:
    return obs.frame.points_to_world(tracks.positions)


# ----------------------------------------------------------------------------- detection
def test_disc_fit_recovers_centres_and_radii() -> None:
    rng = np.random.default_rng(0)
    circles = np.array([[2.0, 0.5, 0.25], [-3.0, 2.0, 0.3], [0.5, -5.0, 0.2], [6.0, 6.0, 0.4], [-8.0, -4.0, 0.22]])
    det = detect_discs(full_scan(circles, np.zeros((0, 2, 2)), rng), NO_MAP, **DETECT)
    assert len(det.centres) == len(circles)
    for cx, cy, r in circles:
        err = np.linalg.norm(det.centres - [cx, cy], axis=1)
        j = int(np.argmin(err))
        assert err[j] < 0.05, (cx, cy, err[j])
        assert abs(det.radii[j] - r) < 0.06, (r, det.radii[j])
    # the outward correction matters: the mean of the visible points lies ~(pi/4) r in front
    scan = full_scan(circles[:1], np.zeros((0, 2, 2)), rng)
    naive = scan.points().mean(axis=0)
    assert np.linalg.norm(naive - circles[0, :2]) > 0.15


def test_static_returns_are_removed() -> None:
    rng = np.random.default_rng(1)
    wall = np.array([[[-5.0, -3.0], [8.0, -3.0]]])
    box = np.array([[3.0, 2.0], [3.6, 2.0], [3.6, 2.5], [3.0, 2.5]])
    static = StaticMap(wall, np.array([[-2.0, 2.5, 0.4]]), (box,))
    person = np.array([[1.5, -1.0, 0.25]])
    circles = np.concatenate([person, static.discs])
    segments = np.concatenate([wall, np.stack([box, np.roll(box, -1, axis=0)], axis=1)])
    scan = full_scan(circles, segments, rng)
    pts = scan.points()
    on_wall = np.abs(pts[:, 1] + 3.0) < 0.03
    assert on_wall.sum() > 20 and np.all(static_mask(pts[on_wall], static, 0.1))
    det = detect_discs(scan, static, **DETECT)
    assert len(det.centres) == 1
    assert np.linalg.norm(det.centres[0] - person[0, :2]) < 0.05
    # without the map the wall, the prop and the box each leave clusters
    assert len(detect_discs(scan, NO_MAP, **DETECT).centres) >= 4


def test_cut_short_clusters_are_flagged_occluded() -> None:
    rng = np.random.default_rng(7)
    circles = np.array([[2.0, 0.0, 0.3], [4.0, 0.5, 0.3], [-3.0, 3.0, 0.25], [-5.0, -0.7, 0.25]])
    wall = np.array([[[-8.0, -1.0], [1.0, -1.0]]])  # the last disc walks 0.05 m from it, seen along it
    scan = full_scan(circles, wall, rng)
    det = detect_discs(scan, StaticMap(wall, np.zeros((0, 3)), ()), **DETECT)
    assert len(det.centres) == 4
    flags = {(float(c[0]), float(c[1])): bool(det.occluded[np.argmin(np.linalg.norm(det.centres - c[:2], axis=1))])
             for c in circles}
    # in front / alone: whole arc seen; half hidden behind the first; next to a wall: static removal cut it
    assert flags == {(2.0, 0.0): False, (4.0, 0.5): True, (-3.0, 3.0): False, (-5.0, -0.7): True}


# ----------------------------------------------------------------------------- filtering
def test_constant_velocity_target_is_tracked_in_a_moving_frame() -> None:
    rng = np.random.default_rng(2)
    trk = tracker()
    p0, v = np.array([5.0, 3.0]), np.array([0.6, -0.4])
    pos_err, vel_err = [], []
    for k in range(80):
        t = 0.1 * k
        robot, yaw = np.array([0.3 * t, 0.1 * t]), 0.2 + 0.15 * t  # the planning frame moves and turns
        obs = observe(t, p0 + v * t, rng, robot=robot, yaw=yaw)
        tracks = trk.update(obs)
        if k >= 30:
            assert tracks.count == 1 and tracks.stamp == t
            truth = obs.frame.points_to_frame(p0 + v * t)
            pos_err.append(np.linalg.norm(tracks.positions[0] - truth))
            vel_err.append(np.linalg.norm(tracks.velocities[0] - obs.frame.vectors_to_frame(v)))
            assert np.all(tracks.history_valid[0])
            past = obs.frame.points_to_frame(p0 + v * (t - 0.1 * np.arange(7, -1, -1))[:, None])  # (H, 2)
            assert np.max(np.linalg.norm(tracks.history[0] - past, axis=1)) < 0.1
    assert max(pos_err) < 0.05, max(pos_err)
    assert max(vel_err) < 0.1, max(vel_err)


def test_birth_after_n_hits_and_deletion_after_m_misses() -> None:
    rng = np.random.default_rng(3)
    trk = tracker(n_birth=3, m_delete=4)
    counts = []
    for k in range(5):
        counts.append(trk.update(observe(0.1 * k, [[3.0 + 0.05 * k, 1.0]], rng)).count)
    assert counts == [0, 0, 1, 1, 1]
    gone = [trk.update(observe(0.1 * (5 + k), np.zeros((0, 2)), rng)).count for k in range(5)]
    assert gone == [1, 1, 1, 0, 0]  # deleted at the 4th consecutive miss


@pytest.mark.parametrize(("a0", "va", "b0", "vb", "robot", "closest_max"), [
    # an X crossing: b reaches the crossing 1.2 s after a, centres 0.85 m apart (edges 0.35 m)
    ((4.0, -3.0), (0.0, 1.0), (-0.2, 0.0), (1.0, 0.0), (0.0, -1.5), 0.9),
    # head-on, 0.7 m apart laterally, the sensor in line: b hides a while they pass
    ((1.0, 0.35), (1.0, 0.0), (7.0, -0.35), (-1.0, 0.0), (4.0, -3.0), 0.75),
], ids=["x_crossing", "head_on_occluded"])
def test_crossing_targets_keep_their_ids(a0, va, b0, vb, robot, closest_max) -> None:
    rng = np.random.default_rng(4)
    trk = tracker()
    a0, va, b0, vb = (np.array(x, float) for x in (a0, va, b0, vb))
    owner: dict[str, int] = {}
    closest, fewest_clusters = math.inf, 2
    for k in range(60):
        t = 0.1 * k
        pa, pb = a0 + va * t, b0 + vb * t
        closest = min(closest, float(np.linalg.norm(pa - pb)))
        obs = observe(t, np.stack([pa, pb]), rng, robot=robot, yaw=0.5)
        fewest_clusters = min(fewest_clusters, len(detect_discs(obs.scan, obs.static_map, **DETECT).centres))
        tracks = trk.update(obs)
        if k >= 5:
            assert tracks.count == 2, f"t = {t:.1f} s: {tracks.count} tracks"
        if tracks.count < 2:
            continue
        wp = world_positions(obs, tracks)
        for name, p in (("a", pa), ("b", pb)):
            tid = int(tracks.ids[np.argmin(np.linalg.norm(wp - p, axis=1))])
            assert owner.setdefault(name, tid) == tid, f"track of {name} changed id at t = {t:.1f} s"
    assert closest < closest_max and owner["a"] != owner["b"]
    if robot == (4.0, -3.0):
        assert fewest_clusters == 1  # the occlusion (or merge) really happened; the tracks coasted through


@pytest.mark.parametrize(("recover", "same_id"), [(0.8, True), (0.0, False)])
def test_a_jump_outside_the_gate_is_recovered_by_the_second_stage(recover: float, same_id: bool) -> None:
    rng = np.random.default_rng(8)
    trk = tracker(recover_distance=recover)
    for k in range(20):  # converged on a standing target: a tight gate
        before = trk.update(observe(0.1 * k, [[3.0, 1.0]], rng))
    jumped = [[3.0, 1.6]]  # 0.6 m, far outside the Mahalanobis gate (e.g. a centre that jumped)
    for k in range(20, 26):
        obs = observe(0.1 * k, jumped, rng)
        after = trk.update(obs)
    on_target = after.ids[np.argmin(np.linalg.norm(world_positions(obs, after) - jumped[0], axis=1))]
    assert (on_target == before.ids[0]) == same_id


# ----------------------------------------------------------------------------- time
def test_non_increasing_stamps_raise_clock_error() -> None:
    rng = np.random.default_rng(5)
    trk = tracker()
    obs = [observe(0.1 * k, [[3.0, 1.0]], rng) for k in range(3)]
    for o in obs:
        trk.update(o)
    for bad in (obs[2], obs[0], dataclasses.replace(obs[2], stamp=float("nan"))):
        with pytest.raises(ClockError):
            trk.update(bad)
    late = observe(0.5, [[3.0, 1.0]], rng)
    with pytest.raises(ClockError):  # the scan claims to come from the future
        trk.update(dataclasses.replace(late, scan=dataclasses.replace(late.scan, stamp=0.7)))


def test_missing_scan_predicts_only_and_keeps_the_old_stamp() -> None:
    rng = np.random.default_rng(6)
    trk = tracker(m_delete=2)
    p0, v = np.array([4.0, 1.0]), np.array([0.5, 0.3])
    for k in range(20):
        last = trk.update(observe(0.1 * k, p0 + v * 0.1 * k, rng))
    assert last.count == 1 and last.stamp == pytest.approx(1.9)
    trace = np.trace(last.covariances[0])
    for k in range(1, 6):  # more blank cycles than m_delete: a blackout is no evidence of absence
        blank = dataclasses.replace(observe(1.9 + 0.1 * k, p0, rng), scan=None)
        out = trk.update(blank)
        assert out.count == 1 and out.stamp == pytest.approx(1.9)  # the loop's watchdog sees the age
        expected = last.positions[0] + last.velocities[0] * 0.1 * k  # same frame: robot at rest
        assert np.allclose(out.positions[0], expected, atol=1e-9)
        assert np.trace(out.covariances[0]) > trace
        assert np.linalg.eigvalsh(out.covariances[0]).min() > 0
        trace = np.trace(out.covariances[0])
    back = trk.update(observe(2.5, p0 + v * 2.5, rng))
    assert back.stamp == pytest.approx(2.5) and back.ids.tolist() == last.ids.tolist()


def test_covariance_stays_positive_definite_with_random_dt() -> None:
    spec = importlib.util.spec_from_file_location("kalman_covariance", ROOT / "benchmarks" / "kalman_covariance.py")
    assert spec is not None and spec.loader is not None
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    res = bench.covariance_stress(10_000, seed=0)
    assert res["steps"] == 10_000 and res["updates"] > 5_000
    assert res["min_eigenvalue"] > 0 and math.isfinite(res["max_condition"])


def test_params_are_validated() -> None:
    registry = Registry.load()
    with pytest.raises(Exception, match="gat"):
        registry.validate_params("tracker", "kalman", {"gat": 4.0})
    with pytest.raises(ValueError, match="default_radius"):
        KalmanTracker(make_context(), {"min_radius": 0.3, "default_radius": 0.25})
    assert KalmanTracker(make_context(history_steps=5), {}).history_steps == 5
    assert KalmanTracker(make_context(history_steps=5), {"history_steps": 12}).history_steps == 12


# ----------------------------------------------------------------------------- closed loop
def test_closed_loop_plaza_writes_finite_tracker_metrics() -> None:
    scenario = load_scenario(ROOT / "scenarios" / "plaza_crossing.yaml")
    stack = build_stack(scenario, Registry.load(), overrides={"tracker": ComponentSpec(type="kalman")})
    history = ClosedLoop(scenario, stack, compute_twin=False).run(1000)
    assert history.tracker == "kalman"
    m = episode_metrics(history)
    json.dumps(m, allow_nan=False)
    values = {k: m[k] for k in TRACKING_KEYS}
    print("plaza_crossing seed 1000, kalman:", values)
    assert all(v is not None and math.isfinite(v) for v in values.values()), values
    assert values["tracker_pos_rmse_m"] < 0.15
    assert values["tracker_vel_rmse_m_s"] < 0.5
    assert values["tracker_missed_share"] < 0.05
    assert values["tracker_latency_s"] < 0.5  # simulated time to the first match, not wall time
    assert values["tracker_false_tracks_per_cycle"] < 1.0
