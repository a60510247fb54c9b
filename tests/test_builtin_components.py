"""Behaviour of the built-in components and of the shared command adapter."""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np
import pytest

from jppd_builtin.constant_velocity import ConstantVelocityPredictor
from jppd_builtin.ground_truth import GroundTruthTracker
from jppd_builtin.no_guidance import NoGuidance
from jppd_builtin.orca_planner import OrcaPlanner, disc_segments, segment_distances
from jppd_builtin.passthrough import PassthroughFilter
from jppd_builtin.straight import StraightPlanner
from jppd_core.adapters import brake_command, trajectory_to_command, velocity_to_command
from jppd_core.errors import ClockError, NonFiniteOutput
from jppd_core.interfaces import FilterInput
from jppd_core.testing import (
    empty_tracks_supported,
    make_context,
    make_episode,
    make_limits,
    make_observation,
    make_tracks,
    observe_world,
)
from jppd_core.types import Command, Detections, StaticMap

EMPTY_MAP = StaticMap(np.zeros((0, 2, 2)), np.zeros((0, 3)), ())
needs_empty_tracks = pytest.mark.xfail(
    not empty_tracks_supported(), reason="types.Tracks cannot hold zero participants yet (types.py)", strict=True
)


# --------------------------------------------------------------------------------- adapters
HOLO = make_limits("holonomic", max_speed=1.0)
UNI = make_limits("unicycle", max_speed=1.0, max_yaw_rate=1.5)


def test_holonomic_command_is_first_segment_over_dt_clipped() -> None:
    cmd = trajectory_to_command(np.array([[0.05, 0.02], [0.1, 0.04]]), 0.1, HOLO)
    assert (cmd.vx, cmd.vy, cmd.yaw_rate) == pytest.approx((0.5, 0.2, 0.0))
    fast = trajectory_to_command(np.array([[0.3, 0.4]]), 0.1, HOLO)  # 5 m/s asked
    assert math.hypot(fast.vx, fast.vy) == pytest.approx(1.0) and fast.vx / fast.vy == pytest.approx(0.75)


def test_unicycle_pure_pursuit_geometry() -> None:
    ahead = trajectory_to_command(np.column_stack([0.08 * np.arange(1, 11), np.zeros(10)]), 0.1, UNI)
    assert ahead.vx == pytest.approx(0.8) and ahead.vy == 0.0 and ahead.yaw_rate == pytest.approx(0.0)
    left = trajectory_to_command(np.column_stack([0.05 * np.arange(1, 11), 0.02 * np.arange(1, 11)]), 0.1, UNI)
    right = trajectory_to_command(np.column_stack([0.05 * np.arange(1, 11), -0.02 * np.arange(1, 11)]), 0.1, UNI)
    assert left.yaw_rate > 0 > right.yaw_rate and left.vy == right.vy == 0.0
    assert left.vx < math.hypot(0.05, 0.02) / 0.1  # slower with a heading error
    behind = trajectory_to_command(np.column_stack([-0.05 * np.arange(1, 11), 0.01 * np.arange(1, 11)]), 0.1, UNI)
    assert behind.vx == 0.0 and behind.yaw_rate == pytest.approx(UNI.max_yaw_rate)  # turn in place


def test_unicycle_commands_respect_limits_on_random_trajectories() -> None:
    rng = np.random.default_rng(0)
    for _ in range(2000):
        traj = np.cumsum(rng.normal(0, 0.2, (rng.integers(1, 12), 2)), axis=0)
        cmd = trajectory_to_command(traj, 0.1, UNI)
        assert cmd.vy == 0.0 and cmd.is_finite()
        assert 0.0 <= cmd.vx <= UNI.max_speed + 1e-12 and abs(cmd.yaw_rate) <= UNI.max_yaw_rate + 1e-12
        h = trajectory_to_command(traj, 0.1, HOLO)
        assert math.hypot(h.vx, h.vy) <= HOLO.max_speed + 1e-12


def test_adapter_rejects_bad_input() -> None:
    with pytest.raises(NonFiniteOutput):
        trajectory_to_command(np.array([[np.nan, 0.0]]), 0.1, UNI)
    with pytest.raises(NonFiniteOutput):
        velocity_to_command(np.array([np.inf, 0.0]), HOLO)
    with pytest.raises(ValueError, match="dt must be > 0"):
        trajectory_to_command(np.zeros((3, 2)), 0.0, UNI)
    assert trajectory_to_command(np.zeros((0, 2)), 0.1, UNI) == Command.stop()
    assert trajectory_to_command(np.zeros((4, 2)), 0.1, UNI) == Command.stop()


def test_velocity_to_command() -> None:
    assert velocity_to_command(np.array([3.0, 4.0]), HOLO).as_array() == pytest.approx([0.6, 0.8, 0.0])
    turn = velocity_to_command(np.array([0.5, 0.5]), UNI)
    assert turn.vy == 0.0 and turn.yaw_rate > 0 and 0 < turn.vx < 0.5 * math.sqrt(2)
    straight = velocity_to_command(np.array([0.7, 0.0]), UNI)
    assert straight.as_array() == pytest.approx([0.7, 0.0, 0.0])


def test_brake_command_decelerates_at_the_limit_and_never_reverses() -> None:
    limits = make_limits("holonomic", max_accel=2.0)
    cmd = brake_command(np.array([0.6, 0.8]), limits, 0.1)
    assert math.hypot(cmd.vx, cmd.vy) == pytest.approx(0.8) and cmd.vx / cmd.vy == pytest.approx(0.75)
    assert brake_command(np.array([0.1, 0.0]), limits, 0.1) == Command.stop()
    assert brake_command(np.array([np.nan, 0.0]), limits, 0.1) == Command.stop()
    assert brake_command(np.array([0.5, 0.3]), make_limits("unicycle", max_accel=2.0), 0.1).vy == 0.0


# -------------------------------------------------------------------------- ground_truth
def test_ground_truth_tracks_equal_detections_sorted_by_id() -> None:
    ctx = make_context("unicycle", history_steps=4)
    obs = make_observation(n_participants=4, seed=3)
    tracks = GroundTruthTracker(ctx).update(obs)
    order = np.argsort(obs.detections.ids)
    assert tracks.ids.tolist() == sorted(obs.detections.ids.tolist())
    assert np.allclose(tracks.positions, obs.detections.positions[order], atol=1e-12)
    assert np.allclose(tracks.velocities, obs.detections.velocities[order], atol=1e-12)
    assert tracks.history_dt == ctx.control_period and tracks.history.shape == (4, 4, 2)
    assert tracks.covariances[0] == pytest.approx(np.diag([1e-4, 1e-4, 2.5e-3, 2.5e-3]))
    assert tracks.history_valid.tolist() == [[False, False, False, True]] * 4
    assert np.allclose(tracks.history, tracks.positions[:, None])  # padded with the oldest sample


def test_ground_truth_histories_are_world_fixed_and_re_expressed_in_the_current_frame() -> None:
    ctx = make_context("unicycle", history_steps=4)
    episode = make_episode(7, n_participants=3, churn=True, kinematics="unicycle")
    tracker = GroundTruthTracker(ctx)
    for obs in episode.observations:
        tracks = tracker.update(obs)
    step = len(episode.observations) - 1
    # step 6: participant 11 left after step 4 (dropped), participant 13 arrived at step 2
    assert tracks.ids.tolist() == [12, 13]
    assert tracks.history_valid.tolist() == [[True] * 4, [True] * 4]
    for row, pid in enumerate(tracks.ids):
        j = int(np.flatnonzero(episode.ids == pid)[0])
        for h in range(4):
            t = obs.stamp - (3 - h) * ctx.control_period
            assert np.allclose(tracks.history[row, h], episode.truth(step, t)[j], atol=1e-9)


def test_ground_truth_new_ids_get_short_histories() -> None:
    ctx = make_context(history_steps=5)
    episode = make_episode(6, n_participants=3, churn=True)  # id 13 appears at step 2
    tracker = GroundTruthTracker(ctx)
    for obs in episode.observations[:4]:
        tracks = tracker.update(obs)
    row = tracks.ids.tolist().index(13)
    assert tracks.history_valid[row].tolist() == [False, False, False, True, True]
    assert np.array_equal(tracks.history[row, 0], tracks.history[row, 3])  # padding = oldest known


def test_ground_truth_rejects_clock_problems() -> None:
    observations = make_episode(3).observations
    tracker = GroundTruthTracker(make_context())
    tracker.update(observations[1])
    with pytest.raises(ClockError, match="does not increase"):
        tracker.update(observations[1])
    with pytest.raises(ClockError, match="does not increase"):
        tracker.update(observations[0])
    future = dataclasses.replace(observations[2], detections=dataclasses.replace(observations[2].detections, stamp=9.0))
    with pytest.raises(ClockError, match="after the observation"):
        tracker.update(future)
    with pytest.raises(ClockError, match="non-finite"):
        tracker.update(dataclasses.replace(observations[2], stamp=float("nan")))
    tracker.reset(0)
    tracker.update(observations[0])  # a new episode starts the clock again


def test_ground_truth_stale_detections_add_no_sample_and_keep_their_stamp() -> None:
    ctx = make_context(history_steps=4)
    obs = make_episode(3, churn=False).observations
    tracker = GroundTruthTracker(ctx)
    tracker.update(obs[0])
    fresh = tracker.update(obs[1])
    stale_obs = dataclasses.replace(obs[2], detections=obs[1].detections)  # sensor frozen
    stale = tracker.update(stale_obs)
    assert stale.stamp == obs[1].stamp
    assert stale.history_valid.sum() == fresh.history_valid.sum()
    # same world positions, expressed in the new frame
    world_fresh = obs[1].frame.points_to_world(fresh.positions)
    assert np.allclose(obs[2].frame.points_to_world(stale.positions), world_fresh)


def test_ground_truth_drops_non_finite_detections() -> None:
    obs = make_observation(n_participants=3)
    det = obs.detections
    bad = np.array(det.positions)
    bad[1] = np.nan
    obs = dataclasses.replace(obs, detections=dataclasses.replace(det, positions=bad))
    tracks = GroundTruthTracker(make_context()).update(obs)
    assert tracks.count == 2 and np.all(np.isfinite(tracks.positions))


@needs_empty_tracks
def test_ground_truth_empty_scene() -> None:
    tracks = GroundTruthTracker(make_context()).update(make_observation(n_participants=0))
    assert tracks.count == 0 and tracks.history.shape == (0, 4, 2)


# ---------------------------------------------------------------------- constant_velocity
def test_constant_velocity_extrapolates() -> None:
    ctx = make_context(horizon_steps=5, control_period=0.2)
    obs = make_observation(n_participants=2)
    tracks = make_tracks(obs)
    f = ConstantVelocityPredictor(ctx).predict(tracks, obs)
    assert f.trajectories.shape == (1, 2, 5, 2) and f.weights.tolist() == [1.0] and f.dt == 0.2
    expected = tracks.positions[:, None] + tracks.velocities[:, None] * (0.2 * np.arange(1, 6))[None, :, None]
    assert np.allclose(f.trajectories[0], expected)
    assert np.array_equal(f.ids, tracks.ids)


# ---------------------------------------------------------------------------- closed loops
FAR_AWAY = dict(ids=[99], positions=[[60.0, 60.0]], velocities=[[0.0, 0.0]], radii=[0.2])


def drive(planner: Any, kinematics: str, goal: tuple[float, float], steps: int, people: dict | None = None,
          world_map: StaticMap = EMPTY_MAP, yaw0: float = 0.0, dt: float = 0.1) -> dict[str, np.ndarray]:
    """Close the loop with perfect kinematics: the robot does exactly what it is told."""
    people = people or FAR_AWAY
    ctx = planner.context
    tracker = GroundTruthTracker(ctx)
    p, yaw, v_world = np.zeros(2), yaw0, np.zeros(2)
    p0, vel = np.asarray(people["positions"], float), np.asarray(people["velocities"], float)
    robot, others, speeds = [], [], []
    for t in range(steps):
        stamp = t * dt
        obs = observe_world(stamp, robot_position=p, robot_yaw=yaw, robot_velocity=v_world, goal=np.array(goal),
                            ids=people["ids"], positions=p0 + vel * stamp, velocities=vel, radii=people["radii"],
                            world_map=world_map, kinematics=kinematics, beams=0)
        tracks = tracker.update(obs)
        cmd = planner.plan(obs, tracks, None).command
        assert cmd.is_finite()
        if kinematics == "holonomic":
            v_world = obs.frame.vectors_to_world(np.array([cmd.vx, cmd.vy]))
        else:
            assert cmd.vy == 0.0
            v_world = cmd.vx * np.array([math.cos(yaw), math.sin(yaw)])
            yaw += cmd.yaw_rate * dt
        p = p + v_world * dt
        robot.append(p.copy())
        others.append(p0 + vel * (stamp + dt))
        speeds.append(float(np.linalg.norm(v_world)))
    return {"robot": np.array(robot), "others": np.array(others), "speed": np.array(speeds)}


@pytest.mark.parametrize("kinematics", ["holonomic", "unicycle"])
def test_straight_reaches_the_goal_and_stops(kinematics: str) -> None:
    planner = StraightPlanner(make_context(kinematics))
    run = drive(planner, kinematics, (4.0, 1.0), 120, yaw0=1.2)
    assert np.linalg.norm(run["robot"][-1] - [4.0, 1.0]) < 0.05
    assert run["speed"][-1] < 0.05 and run["speed"].max() <= 1.0 + 1e-9


def test_straight_trajectory_decelerates_onto_the_goal() -> None:
    ctx = make_context(horizon_steps=20)
    obs = make_observation()
    plan = StraightPlanner(ctx, {"speed": 0.5}).plan(obs, make_tracks(obs), None)
    step = np.linalg.norm(np.diff(np.vstack([np.zeros(2), plan.trajectory]), axis=0), axis=1)
    assert step.max() <= 0.05 + 1e-12  # 0.5 m/s cruise
    near = dataclasses.replace(obs, goal=dataclasses.replace(obs.goal, position=np.array([0.4, 0.0])))
    traj = StraightPlanner(ctx).plan(near, make_tracks(near), None).trajectory
    assert np.allclose(traj[-1], [0.4, 0.0], atol=1e-3)
    assert np.all(np.diff(np.linalg.norm(np.diff(traj, axis=0), axis=1)) <= 1e-12)  # slowing down


@pytest.mark.parametrize("kinematics", ["holonomic", "unicycle"])
def test_orca_reaches_the_goal_in_free_space(kinematics: str) -> None:
    run = drive(OrcaPlanner(make_context(kinematics)), kinematics, (5.0, -2.0), 150)
    assert np.linalg.norm(run["robot"][-1] - [5.0, -2.0]) < 0.1


def test_orca_avoids_a_participant_that_does_not_yield() -> None:
    planner = OrcaPlanner(make_context("holonomic"), {"responsibility": 1.0})
    people = dict(ids=[1], positions=[[8.0, 0.05]], velocities=[[-1.0, 0.0]], radii=[0.25])
    run = drive(planner, "holonomic", (8.0, 0.0), 120, people=people)
    gap = np.linalg.norm(run["robot"] - run["others"][:, 0], axis=1).min()
    assert gap >= 0.3 + 0.25 - 1e-3  # robot radius 0.3 + participant radius 0.25
    assert run["robot"][-1, 0] > 6.0


def test_orca_respects_a_disc_prop_and_gets_past_it() -> None:
    world = StaticMap(np.zeros((0, 2, 2)), np.array([[3.0, 0.3, 0.5]]), ())
    run = drive(OrcaPlanner(make_context("holonomic")), "holonomic", (6.0, 0.0), 150, world_map=world)
    clearance = np.linalg.norm(run["robot"] - [3.0, 0.3], axis=1).min() - 0.5
    assert clearance >= 0.3 - 1e-3
    assert np.linalg.norm(run["robot"][-1] - [6.0, 0.0]) < 0.2


def test_orca_ignores_participants_beyond_neighbour_distance() -> None:
    ctx = make_context()
    obs = make_observation(n_participants=3, seed=1)
    tracks = make_tracks(obs)
    near = OrcaPlanner(ctx, {"neighbour_distance": 0.1}).plan(obs, tracks, None)
    one = make_observation(n_participants=1, seed=1)
    lone = OrcaPlanner(ctx, {"neighbour_distance": 0.1}).plan(one, make_tracks(one), None)
    pref = OrcaPlanner(ctx).preferred_velocity(obs)
    assert np.allclose(near.trajectory[0] / ctx.control_period, pref, atol=1e-6)
    assert near.diagnostics["neighbours"] == 0 and lone.command.is_finite()


def test_disc_polygon_circumscribes_the_disc() -> None:
    segs = disc_segments(np.array([[1.0, 2.0, 0.5]]), 12)
    assert segs.shape == (12, 2, 2)
    d = segment_distances(np.array([1.0, 2.0]), segs)
    assert np.all(d >= 0.5 - 1e-12) and np.all(d <= 0.5 + 1e-9)


# ---------------------------------------------------------------- passthrough and none
def test_passthrough_passes_finite_and_brakes_on_non_finite() -> None:
    ctx = make_context(limits=make_limits(max_accel=2.0))
    obs = make_observation()
    req = FilterInput(obs, make_tracks(obs), Command(0.4, 0.1, 0.0), None)
    ok = PassthroughFilter(ctx).filter(req)
    assert ok.status == "pass" and ok.command == req.nominal
    bad = PassthroughFilter(ctx).filter(dataclasses.replace(req, nominal=Command(float("nan"), 0.0, 0.0)))
    assert bad.status == "brake" and bad.command.is_finite() and bad.diagnostics["reason"] == "non_finite_nominal"
    speed = float(np.linalg.norm(obs.robot.velocity))
    assert math.hypot(bad.command.vx, bad.command.vy) == pytest.approx(max(speed - 0.2, 0.0))


def test_no_guidance_is_zero_with_the_right_shapes() -> None:
    g = NoGuidance(make_context())
    y = np.ones((4, 3, 8, 2))
    cost, grad = g.value_and_grad(y)
    assert cost.shape == (4,) and grad.shape == y.shape and not cost.any() and not grad.any()
    with pytest.raises(ValueError, match=r"\(M, N \+ 1, K, 2\)"):
        g.value_and_grad(np.ones((3, 8, 2)))


def test_params_objects_or_dicts_are_accepted_directly() -> None:
    from jppd_builtin.orca_planner import OrcaParams

    ctx = make_context()
    assert OrcaPlanner(ctx, OrcaParams(time_horizon=4.0)).params.time_horizon == 4.0
    assert OrcaPlanner(ctx, {"time_horizon": 4}).params.time_horizon == 4.0
    with pytest.raises(Exception, match="time_horizn"):
        OrcaPlanner(ctx, {"time_horizn": 4})


def test_detections_fixture_is_consistent() -> None:
    obs = make_observation(n_participants=2)
    assert isinstance(obs.detections, Detections)
    assert np.allclose(obs.frame.points_to_world(obs.robot.position), obs.frame.origin)
