"""Behaviour of the reactive baselines ``dwa`` and ``vo`` (plugins/jppd_reactive)."""

from __future__ import annotations

import numpy as np
import pytest

from jppd_core.config import ComponentSpec, Scenario
from jppd_core.loop import ClosedLoop, build_stack
from jppd_core.registry import Registry
from jppd_core.sim.geometry import closest_approach, point_segment_distance
from jppd_core.testing import make_context, make_observations, make_tracks, observe_world
from jppd_core.types import Forecast, StaticMap
from jppd_reactive.dwa import DwaPlanner
from jppd_reactive.futures import participant_futures
from jppd_reactive.geometry import capsule_time_to_collision, disc_time_to_collision
from jppd_reactive.vo import VoPlanner

PLANNERS = ["dwa", "vo"]
KINEMATICS = ["holonomic", "unicycle"]
EMPTY = StaticMap(np.zeros((0, 2, 2)), np.zeros((0, 3)), ())
REGISTRY = Registry.load()


def hall(kinematics: str, standing: bool) -> Scenario:
    """An open 12 m x 8 m hall, start (1, 2), goal (10, 2); someone standing at (5.5, 2) or far off at (11, 7.5).

    The far-off person is there because the loop cannot record an episode without participants
    yet (``jppd_core.loop._trace`` fails to reshape zero participants).
    """
    spot = [5.5, 2.0] if standing else [11.0, 7.5]
    box = {"min": [spot[0], spot[1] - 0.01], "max": [spot[0] + 0.01, spot[1] + 0.01]}
    populations = [{
        "class": "pedestrian", "count": 1, "speed": [0.0, 0.0], "radius": [0.25, 0.25],
        "inattentive_share": 1.0, "at_goal": "stop", "start": box, "goal": box}]
    return Scenario.model_validate({
        "name": "hall", "family": "test", "world": {"size": [12, 8]},
        "robot": {"kinematics": kinematics, "start": {"fixed": [1.0, 2.0]}, "goal": {"fixed": [10.0, 2.0]},
                  "min_start_goal_distance": 1.0, "keep_clear_radius": 1.0},
        "participants": {"populations": populations},
        "episode": {"time_limit": 25.0},
    })


def run_episode(planner: str, kinematics: str, standing: bool, seed: int = 1000):  # type: ignore[no-untyped-def]
    sc = hall(kinematics, standing)
    stack = build_stack(sc, REGISTRY, overrides={"planner": ComponentSpec(type=planner)})
    return ClosedLoop(sc, stack, compute_twin=False).run(seed)


@pytest.mark.parametrize("kinematics", KINEMATICS)
@pytest.mark.parametrize("planner", PLANNERS)
def test_free_space_drives_to_goal_near_max_speed(planner: str, kinematics: str) -> None:
    h = run_episode(planner, kinematics, standing=False)
    assert h.outcome == "success"
    speed = np.linalg.norm(h.robot_velocities, axis=1)
    assert speed.max() >= 0.95  # max_speed 1.0
    # 9 m: accelerating at 1.5 m/s^2 to 1 m/s costs ~0.33 s, so ~9.4 s is the least possible.
    assert h.times[-1] <= 10.5
    heading_error = np.abs(h.robot_positions[:, 1] - 2.0)
    assert heading_error.max() < 0.05  # straight at the goal


@pytest.mark.parametrize("kinematics", KINEMATICS)
@pytest.mark.parametrize("planner", PLANNERS)
def test_person_standing_on_the_line_is_passed_with_positive_clearance(planner: str, kinematics: str) -> None:
    h = run_episode(planner, kinematics, standing=True)
    assert h.outcome == "success", h.outcome
    assert float(h.min_clearance_per_cycle.min()) > 0.0
    assert np.abs(h.robot_positions[:, 1] - 2.0).max() > 0.3  # it went around, not through


@pytest.mark.parametrize("kinematics", KINEMATICS)
def test_dwa_command_stays_in_the_dynamic_window(kinematics: str) -> None:
    ctx = make_context(kinematics)
    planner = DwaPlanner(ctx, {})
    planner.reset(0)
    lim, dt = ctx.robot, ctx.control_period
    rng = np.random.default_rng(1000)
    checked = 0
    for obs in make_observations(12, dt=dt, kinematics=kinematics, seed=3):
        for _ in range(4):
            if kinematics == "unicycle":
                v0 = np.array([rng.uniform(0.0, 1.0), 0.0])
            else:
                v0 = rng.uniform(-0.7, 0.7, 2)
            o = observe_world(obs.stamp, robot_position=obs.frame.origin, robot_yaw=obs.frame.yaw,
                              robot_velocity=obs.frame.vectors_to_world(v0), goal=obs.frame.points_to_world(obs.goal.position),
                              ids=obs.detections.ids, positions=obs.frame.points_to_world(obs.detections.positions),
                              velocities=obs.frame.vectors_to_world(obs.detections.velocities),
                              radii=obs.detections.radii, world_map=EMPTY, kinematics=kinematics)
            v_now = o.robot.velocity
            cmd = planner.plan(o, make_tracks(o, ctx.history_steps, dt), None).command
            if kinematics == "unicycle":
                assert cmd.vy == 0.0
                assert abs(cmd.vx - v_now[0]) <= lim.max_accel * dt + 1e-9
                assert abs(cmd.yaw_rate) <= lim.max_yaw_rate + 1e-12
            else:
                assert np.linalg.norm(np.array([cmd.vx, cmd.vy]) - v_now) <= lim.max_accel * dt + 1e-9
            assert np.hypot(cmd.vx, cmd.vy) <= lim.max_speed + 1e-9
            checked += 1
    assert checked == 48


def crowd_observation(seed: int, kinematics: str = "holonomic"):  # type: ignore[no-untyped-def]
    """Robot at (0, 0) moving +x toward (6, 0), people around and ahead of it, a wall and a disc."""
    rng = np.random.default_rng(seed)
    n = 4
    positions = np.column_stack([rng.uniform(0.8, 3.0, n), rng.uniform(-1.5, 1.5, n)])
    velocities = rng.uniform(-0.8, 0.8, (n, 2))
    world_map = StaticMap(np.array([[[-2.0, -1.6], [8.0, -1.6]]]), np.array([[2.0, 1.2, 0.3]]), ())
    return observe_world(0.0, robot_position=np.zeros(2), robot_yaw=0.0, robot_velocity=np.array([0.6, 0.0]),
                         goal=np.array([6.0, 0.0]), ids=np.arange(10, 10 + n), positions=positions,
                         velocities=velocities, radii=np.full(n, 0.25), world_map=world_map, kinematics=kinematics)


def test_vo_never_picks_a_velocity_inside_a_velocity_obstacle_when_one_is_free() -> None:
    ctx = make_context("holonomic")
    planner = VoPlanner(ctx, {})
    planner.reset(0)
    p, lim = planner.params, ctx.robot
    deviated = free_cases = 0
    for seed in range(1000, 1040):
        obs = crowd_observation(seed)
        tracks = make_tracks(obs, ctx.history_steps, ctx.control_period)
        plan = planner.plan(obs, tracks, None)
        v = plan.diagnostics["chosen_velocity"]
        if plan.diagnostics["admissible"] == 0:
            assert plan.diagnostics["fallback"]
            continue
        free_cases += 1
        assert not plan.diagnostics["fallback"]
        # Independent check: closest approach within the horizon keeps every combined radius.
        w = v[None] - tracks.velocities
        gap = closest_approach(tracks.positions, -w, p.time_horizon) - (tracks.radii + lim.radius + p.margin)
        assert gap.min() >= -1e-9
        t = np.linspace(0.0, p.static_time_horizon, 2001)[:, None] * v[None]  # (T, 2) robot path
        seg = obs.static_map.segments
        wall = point_segment_distance(t[:, None], seg[None, :, 0], seg[None, :, 1]).min()
        disc = (np.linalg.norm(t - obs.static_map.discs[0, :2], axis=1) - obs.static_map.discs[0, 2]).min()
        assert min(wall, disc) >= lim.radius + p.static_margin - 1e-6
        deviated += int(np.linalg.norm(v - plan.diagnostics["preferred_velocity"]) > 0.05)
    assert free_cases >= 20 and deviated >= 5  # the check bites: many cases had to avoid someone


def test_vo_counts_a_fallback_when_boxed_in() -> None:
    ctx = make_context("holonomic")
    planner = VoPlanner(ctx, {})
    planner.reset(0)
    angles = np.linspace(0, 2 * np.pi, 8, endpoint=False)
    ring = 0.65 * np.column_stack([np.cos(angles), np.sin(angles)])
    obs = observe_world(0.0, robot_position=np.zeros(2), robot_yaw=0.0, robot_velocity=np.zeros(2),
                        goal=np.array([5.0, 0.0]), ids=np.arange(8), positions=ring, velocities=-0.5 * ring,
                        radii=np.full(8, 0.25), world_map=EMPTY)
    plan = planner.plan(obs, make_tracks(obs, ctx.history_steps, ctx.control_period), None)
    assert plan.diagnostics["fallback"] and plan.diagnostics["fallbacks"] == 1 and plan.command.is_finite()
    planner.reset(1)
    assert planner.plan(obs, make_tracks(obs, ctx.history_steps, ctx.control_period), None).diagnostics["fallbacks"] == 1


def test_dwa_scores_against_the_forecast_not_only_the_tracks() -> None:
    """Someone standing beside the route but predicted to step onto it: DWA must react to the forecast."""
    ctx = make_context("holonomic", horizon_steps=16)
    obs = observe_world(0.0, robot_position=np.zeros(2), robot_yaw=0.0, robot_velocity=np.array([1.0, 0.0]),
                        goal=np.array([8.0, 0.0]), ids=np.array([7]), positions=np.array([[1.2, 0.9]]),
                        velocities=np.zeros((1, 2)), radii=np.array([0.25]), world_map=EMPTY)
    tracks = make_tracks(obs, ctx.history_steps, ctx.control_period)
    t = 0.05 * np.arange(1, 33)  # a forecast at another step (0.05 s) than the control period
    path = np.column_stack([np.full_like(t, 1.2), 0.9 - np.minimum(1.2 * t, 0.9)])
    forecast = Forecast(0.0, np.array([7]), path[None, None], np.ones(1), 0.05)
    planner = DwaPlanner(ctx, {})
    planner.reset(0)
    blind = planner.plan(obs, tracks, None)
    told = planner.plan(obs, tracks, forecast)
    assert told.diagnostics["forecast_participants"] == 1 and blind.diagnostics["forecast_participants"] == 0
    assert np.hypot(blind.command.vx, blind.command.vy) >= 0.99  # nobody moves: full speed
    assert told.command.vx < blind.command.vx - 0.1  # brakes for the predicted step onto the route


def test_forecast_resampling_matches_the_forecast_and_extrapolates() -> None:
    obs = crowd_observation(1000)
    tracks = make_tracks(obs, 4, 0.1)
    v = np.array([[0.3, -0.2], [0.0, 0.5], [-0.4, 0.1], [0.2, 0.2]])
    t = 0.25 * np.arange(1, 5)  # 1 s at 0.25 s steps
    traj = tracks.positions[:, None] + v[:, None] * t[None, :, None]
    ids = tracks.ids[[2, 0, 1]]  # covers three of four participants, in another order
    forecast = Forecast(0.0, ids, traj[[2, 0, 1]][None], np.ones(1), 0.25)
    query = 0.1 * np.arange(0, 21)  # up to 2 s: the second half is extrapolated
    out, w, used = participant_futures(tracks, forecast, query, 0.0)
    assert used == 3 and out.shape == (1, 4, 21, 2) and w.tolist() == [1.0]
    expected = tracks.positions[:, None] + v[:, None] * query[None, :, None]
    np.testing.assert_allclose(out[0, :3], expected[:3], atol=1e-12)
    cv = tracks.positions[3] + tracks.velocities[3] * query[:, None]  # not in the forecast
    np.testing.assert_allclose(out[0, 3], cv, atol=1e-12)


def test_time_to_collision_against_discs_and_capsules() -> None:
    t = disc_time_to_collision(np.array([[2.0, 0.0]]), np.array([[1.0, 0.0]]), np.array([0.5]))
    assert t[0] == pytest.approx(1.5)
    assert np.isinf(disc_time_to_collision(np.array([[2.0, 0.0]]), np.array([[-1.0, 0.0]]), np.array([0.5]))[0])
    assert disc_time_to_collision(np.array([[0.2, 0.0]]), np.array([[1.0, 0.0]]), np.array([0.5]))[0] == 0.0
    wall_a, wall_b = np.array([[1.0, -1.0]]), np.array([[1.0, 1.0]])
    ttc = capsule_time_to_collision(wall_a, wall_b, np.array([[0.5, 0.0], [0.5, 0.5], [0.0, 1.0], [-0.5, 0.0]]), 0.25)
    assert ttc[0, 0] == pytest.approx(1.5) and ttc[1, 0] == pytest.approx(1.5)
    assert np.isinf(ttc[2, 0]) and np.isinf(ttc[3, 0])
    # Beside the segment's end the round cap decides: end point (1, 0.5), path y = 0, reach 0.6.
    end = capsule_time_to_collision(np.array([[1.0, 0.5]]), np.array([[1.0, 2.0]]), np.array([[1.0, 0.0]]), 0.6)
    assert end[0, 0] == pytest.approx(1.0 - np.sqrt(0.6**2 - 0.5**2))


@pytest.mark.parametrize("planner_cls", [DwaPlanner, VoPlanner])
def test_unicycle_commands_have_no_lateral_velocity(planner_cls: type) -> None:
    ctx = make_context("unicycle")
    planner = planner_cls(ctx, {})
    planner.reset(0)
    yaw_rates = []
    for seed in range(1000, 1010):
        obs = crowd_observation(seed, "unicycle")
        cmd = planner.plan(obs, make_tracks(obs, ctx.history_steps, ctx.control_period), None).command
        assert cmd.vy == 0.0 and cmd.is_finite()
        yaw_rates.append(cmd.yaw_rate)
    assert max(abs(w) for w in yaw_rates) > 0.05  # they do steer


def test_params_reject_unknown_keys() -> None:
    from pydantic import ValidationError

    for cls in (DwaPlanner, VoPlanner):
        with pytest.raises(ValidationError):
            cls(make_context("holonomic"), {"no_such_param": 1.0})


def test_vo_unicycle_arc_model_matches_the_adapter() -> None:
    from jppd_core.adapters import velocity_to_command
    from jppd_reactive.vo import pursuit_commands

    lim = make_context("unicycle").robot
    cand = np.vstack([np.random.default_rng(1000).uniform(-1.2, 1.2, (300, 2)), [[0.0, 0.0], [-0.4, 0.0]]])
    expected = np.array([[c.vx, c.yaw_rate] for c in (velocity_to_command(v, lim) for v in cand)])
    np.testing.assert_allclose(pursuit_commands(cand, lim), expected, atol=1e-12)


@pytest.mark.parametrize("kinematics", KINEMATICS)
@pytest.mark.parametrize("planner_cls", [DwaPlanner, VoPlanner])
def test_robot_inside_the_static_margin_is_not_pinned(planner_cls: type, kinematics: str) -> None:
    """1 cm from a wall (inside the 3 cm margin), goal along it: drive on without closing in."""
    ctx = make_context(kinematics)
    wall = StaticMap(np.array([[[-5.0, -0.31], [10.0, -0.31]]]), np.zeros((0, 3)), ())  # radius 0.3
    obs = observe_world(0.0, robot_position=np.zeros(2), robot_yaw=0.0, robot_velocity=np.array([0.3, 0.0]),
                        goal=np.array([6.0, 0.0]), ids=np.array([5]), positions=np.array([[0.0, 4.0]]),
                        velocities=np.zeros((1, 2)), radii=np.array([0.25]), world_map=wall, kinematics=kinematics)
    planner = planner_cls(ctx, {})
    planner.reset(0)
    plan = planner.plan(obs, make_tracks(obs, ctx.history_steps, ctx.control_period), None)
    assert not plan.diagnostics["fallback"]
    assert plan.command.vx > 0.3  # speeds up along the wall
    assert plan.trajectory[:, 1].min() >= -1e-9  # never toward the wall
