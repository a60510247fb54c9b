"""The simulator: determinism, snapshot/restore, collisions at physics resolution, reactivity."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from jppd_core.config import Scenario
from jppd_core.loop import simulate_participants
from jppd_core.sim.world import World


def head_on_scenario(inattentive: float, model: str) -> Scenario:
    """A pedestrian walking straight at a robot that stands still in an open 14 m x 4 m hall."""
    return Scenario.model_validate({
        "name": "head_on", "family": "test",
        "world": {"size": [14, 4]},
        "robot": {"start": {"fixed": [7.0, 2.0]}, "goal": {"fixed": [12.5, 2.0]},
                  "min_start_goal_distance": 1.0, "keep_clear_radius": 1.0},
        "participants": {"populations": [{
            "class": "pedestrian", "count": 1, "speed": [1.2, 1.2], "radius": [0.25, 0.25],
            "behaviour": "crossing", "motion_model": model, "inattentive_share": inattentive,
            "start": {"min": [1.0, 1.98], "max": [1.01, 2.02]},
            "goal": {"min": [13.0, 1.98], "max": [13.01, 2.02]}, "at_goal": "stop"}]},
        "episode": {"time_limit": 14.0},
    })


def run_parked_robot(scenario: Scenario, seed: int = 0) -> float:
    """Minimum clearance [m] between the standing robot and anyone over the episode."""
    world = World(scenario, seed)
    world.reset()
    while world.cycle < 0:
        world.step(np.zeros(2), 0.0)
    best = np.inf
    while world.time < scenario.episode.time_limit:
        facts = world.step(np.zeros(2), 0.0)
        if facts["min_clearance"].size:
            best = min(best, float(facts["min_clearance"].min()))
    return best


@pytest.mark.parametrize("model", ["orca", "social_force"])
def test_reactive_participant_keeps_clear_of_standing_robot(model: str) -> None:
    assert run_parked_robot(head_on_scenario(0.0, model)) > 0.0


@pytest.mark.parametrize("model", ["orca", "social_force"])
def test_inattentive_participant_walks_into_standing_robot(model: str) -> None:
    assert run_parked_robot(head_on_scenario(1.0, model)) < 0.0


def scripted_scenario(count: int = 6) -> Scenario:
    return Scenario.model_validate({
        "name": "rd", "family": "random_dynamic", "world": {"size": [12, 12]},
        "robot": {"start": {"rect": {"min": [1, 1], "max": [2, 2]}},
                  "goal": {"rect": {"min": [10, 10], "max": [11, 11]}}},
        "participants": {"scripted": {"count": count}},
    })


def plaza() -> Scenario:
    from jppd_core.scenario_loading import load_scenario

    # from the file, not the current directory: the suite may run from anywhere
    return load_scenario(Path(__file__).resolve().parents[2] / "scenarios" / "plaza_crossing.yaml")


def drive(world: World, steps: int) -> list[np.ndarray]:
    """Drive toward the goal for ``steps`` cycles; return the participants' positions."""
    out = []
    for _ in range(steps):
        d = world.route.goal - world.robot_position
        world.step(0.8 * d / max(np.linalg.norm(d), 1e-9), 0.0)
        out.append(world.participant_positions())
    return out


def test_same_seed_same_episode_bit_for_bit() -> None:
    sc = plaza()
    runs = []
    for _ in range(2):
        w = World(sc, 11)
        w.reset()
        runs.append(np.array(drive(w, 60 + sc.episode.history_steps)))
        runs.append(w.robot_position)
    assert np.array_equal(runs[0], runs[2]) and np.array_equal(runs[1], runs[3])
    w = World(sc, 12)
    w.reset()
    assert not np.array_equal(np.array(drive(w, 60 + sc.episode.history_steps)), runs[0])


def test_snapshot_restore_replays_identically() -> None:
    w = World(plaza(), 5)
    w.reset()
    drive(w, 20)
    snap = w.snapshot()
    first = drive(w, 30)
    w.restore(snap)
    second = drive(w, 30)
    assert np.array_equal(np.array(first), np.array(second))
    w.restore(snap)  # a snapshot stays valid for another restore
    assert np.array_equal(np.array(drive(w, 30)), np.array(first))


def _contact_world() -> World:
    """An inattentive pedestrian walks into a standing robot; returned at the first contact."""
    w = World(head_on_scenario(1.0, "orca"), 0)
    w.reset()
    while w.cycle < 0:
        w.step(np.zeros(2), 0.0)
    for _ in range(200):
        if _arbiters(w):
            return w
        w.step(np.array([-0.3, 0.0]), 0.0)
    raise AssertionError("the pedestrian never reached the robot")


def _arbiters(w: World) -> int:
    found: list = []
    w.robot_body.each_arbiter(found.append)
    return len(found)


def _replay(w: World, steps: int) -> list:
    """Every step's facts, every body, the schedules and the sensors (LiDAR, detections)."""
    out = []
    for _ in range(steps):
        facts = w.step(np.array([-0.3, 0.0]), 0.0)
        obs = w.observe()
        out.append([facts["min_clearance"], facts["min_static_clearance"], facts["executed"],
                    w.participant_positions(), w.participant_velocities(), w.active.copy(),
                    w.robot_position, w.robot_velocity, w.robot_heading, w.odometry_pose.copy(),
                    w.decided_velocities.copy(), w.goal_index.copy(), w.headings.copy(),
                    obs.scan.ranges, obs.detections.positions])
    return out


def _same(a: list, b: list) -> bool:
    return len(a) == len(b) and all(
        np.asarray(x).tobytes() == np.asarray(y).tobytes() and np.asarray(x).shape == np.asarray(y).shape
        for ra, rb in zip(a, b) for x, y in zip(ra, rb))


def test_snapshot_restores_what_a_deep_copy_restores() -> None:
    """``snapshot`` (one pickle of the mutable state) restores bit for bit what a deep copy of
    the same state restored, also in contact (a cached pymunk arbiter), repeatedly."""
    import copy

    w = _contact_world()
    snap = w.snapshot()
    state = copy.deepcopy({k: v for k, v in w.__dict__.items() if k not in World._STATIC})
    runs = []
    for _ in range(2):
        w.restore(snap)
        runs.append(_replay(w, 40))
        w.__dict__.update(copy.deepcopy(state))  # restore as World.restore did before (deepcopy)
        w._index_bodies()
        runs.append(_replay(w, 40))
    assert all(_same(runs[0], r) for r in runs[1:])


@pytest.mark.xfail(strict=True, reason="pymunk 7 does not pickle a body's bias velocity (the contact "
                   "solver's position correction, integrated at the start of the next step), so a restore "
                   "while two bodies overlap replays without it; copy.deepcopy (World.restore before) alike")
def test_snapshot_restore_is_exact_in_contact() -> None:
    """Known limit: a snapshot taken while bodies touch does not replay exactly (strict xfail: it
    fails today, and passes, flagging this test, once pymunk keeps that state)."""
    w = _contact_world()
    snap = w.snapshot()
    first = _replay(w, 20)
    w.restore(snap)
    assert _same(first, _replay(w, 20))


@pytest.mark.parametrize("seed", [0, 7])
def test_twin_equals_run_with_robot_parked_far_away(seed: int) -> None:
    sc = plaza()
    twin = simulate_participants(sc, seed, mode="twin", until=15.0)
    parked = simulate_participants(sc, seed, mode="robot", robot_parked=True, until=15.0)
    assert twin.positions.shape == parked.positions.shape
    assert np.array_equal(twin.positions, parked.positions)
    assert np.array_equal(twin.active, parked.active)


def test_robot_changes_what_participants_do() -> None:
    """The twin must differ from the robot run somewhere: people react to the robot."""
    sc = plaza()
    w = World(sc, 3)
    w.reset()
    with_robot = np.array(drive(w, 150 + sc.episode.history_steps))[sc.episode.history_steps:]
    twin = simulate_participants(sc, 3, mode="twin", until=15.0).positions[1:]
    assert np.max(np.abs(with_robot - twin)) > 0.05


def test_warmup_gives_identical_start_in_robot_run_and_twin() -> None:
    sc = plaza()
    w = World(sc, 4)
    w.reset()
    while w.cycle < 0:
        w.step(np.zeros(2), 0.0)
    twin = simulate_participants(sc, 4, mode="twin", until=0.0)
    assert np.array_equal(w.participant_positions(), twin.positions[0])


def thin_prop_scenario(period: float, substeps: int) -> Scenario:
    return Scenario.model_validate({
        "name": "pass", "family": "test",
        "robot": {"start": {"fixed": [1.0, 2.0]}, "goal": {"fixed": [9.0, 2.0]},
                  "max_speed": 1.0, "max_accel": 100.0},
        "world": {"size": [10, 4], "props": [{"shape": "disc", "center": [5.0, 2.0], "radius": 0.02}]},
        "episode": {"control_period": period, "substeps": substeps, "time_limit": 12.0},
    })


def test_fast_pass_between_samples_is_a_collision() -> None:
    """At 1 m/s with 1 s periods and one substep, samples straddle a 4 cm post: still caught."""
    sc = thin_prop_scenario(1.0, 1)
    w = World(sc, 0)
    w.reset()
    while w.cycle < 0:
        w.step(np.zeros(2), 0.0)
    positions, hit = [], False
    for _ in range(8):
        facts = w.step(np.array([1.0, 0.0]), 0.0)
        positions.append(w.robot_position[0])
        hit = hit or facts["min_static_clearance"] < 0
    # No sample lies within the robot's radius of the post, yet the swept check catches it.
    sampled = min(abs(x - 5.0) for x in positions) - 0.2 - 0.02
    assert sampled > 0 or hit
    assert hit


def test_fast_participant_pass_is_caught_by_closest_approach() -> None:
    from jppd_core.sim.geometry import closest_approach

    # Robot and participant swap sides within one substep: the endpoints are 1.2 m apart.
    d = closest_approach(np.array([[-0.6, 0.0]]), np.array([[12.0, 0.0]]), 0.1)
    assert d[0] == pytest.approx(0.0, abs=1e-12)


def test_scripted_obstacles_follow_their_script() -> None:
    sc = scripted_scenario(6)
    w = World(sc, 2)
    w.reset()
    drive(w, 30)
    pos, _ = w.specs.scripted.state(w.time)
    assert np.allclose(w.participant_positions(), pos, atol=0.02)


def test_lidar_excludes_the_robot_itself() -> None:
    sc = Scenario.model_validate({
        "name": "empty", "family": "test", "world": {"size": [30, 30]},
        "robot": {"start": {"fixed": [15.0, 15.0]}, "goal": {"fixed": [25.0, 15.0]}},
        "sensors": {"lidar": {"noise_std": 0.0, "range_max": 12.0}},
    })
    w = World(sc, 0)
    w.reset()
    while w.cycle < 0:
        w.step(np.zeros(2), 0.0)
    scan = w.observe().scan
    assert np.all(np.isinf(scan.ranges))  # walls are 15 m away, beyond range; nothing else
    assert w.robot_shape.filter.categories != 0  # the robot is a real body now


def test_step_before_reset_raises() -> None:
    with pytest.raises(RuntimeError):
        World(plaza(), 0).step(np.zeros(2), 0.0)


def test_closest_static_point_on_walls_and_discs() -> None:
    from jppd_core.sim.geometry import closest_static_point
    from jppd_core.types import StaticMap

    m = StaticMap(segments=np.array([[[0.0, 0.0], [10.0, 0.0]]]), discs=np.array([[5.0, 3.0, 0.5]]), polygons=())
    assert np.allclose(closest_static_point(np.array([2.0, 1.0]), m), [2.0, 0.0])
    assert np.allclose(closest_static_point(np.array([5.0, 2.2]), m), [5.0, 2.5])


def doorway_scenario() -> Scenario:
    """A pedestrian due at (4, 2) 6 s after the warm-up start, where the robot will be standing by then."""
    return Scenario.model_validate({
        "name": "doorway", "family": "test",
        "world": {"size": [14, 4]},
        "robot": {"start": {"fixed": [7.0, 2.0]}, "goal": {"fixed": [12.5, 2.0]},
                  "min_start_goal_distance": 1.0, "keep_clear_radius": 1.0},
        "participants": {"populations": [{
            "class": "pedestrian", "count": 1, "speed": [1.0, 1.0], "radius": [0.25, 0.25],
            "behaviour": "crossing", "motion_model": "orca", "spawn_time": [6.0, 6.0],
            "start": {"min": [4.0, 1.99], "max": [4.01, 2.01]},
            "goal": {"min": [1.0, 1.98], "max": [1.01, 2.02]}, "at_goal": "stop"}]},
        "episode": {"time_limit": 14.0},
    })


def test_participant_waits_to_enter_while_the_robot_stands_on_its_spawn_point() -> None:
    world = World(doorway_scenario(), 0)
    world.reset()
    while world.cycle < 0:
        world.step(np.zeros(2), 0.0)
    while world.time < 4.5:  # drive onto the spawn point (4, 2) and stop there
        d = np.array([4.0, 2.0]) - world.robot_position
        world.step(np.clip(2.0 * d, -0.8, 0.8), 0.0)
    assert np.linalg.norm(world.robot_position - [4.0, 2.0]) < 0.1
    assert not world.active[0]
    while world.time < 8.0:  # well past the spawn time
        world.step(np.zeros(2), 0.0)
        assert not world.active[0], "spawned on top of the robot"
    while world.time < 10.0:  # step away: now it may enter
        world.step(np.array([0.8, 0.0]), 0.0)
    assert world.active[0]


def test_participants_velocity_changes_respect_their_class_acceleration_limit() -> None:
    from jppd_core.sim.world import ACCEL_LIMIT_MPS2

    world = World(plaza(), 3)
    world.reset()
    worst = {}
    for _ in range(150):
        before = world.participant_velocities()
        d = world.route.goal - world.robot_position
        world.step(0.8 * d / max(np.linalg.norm(d), 1e-9), 0.0)
        change = np.linalg.norm(world.decided_velocities - before, axis=1) / world.dt
        for c, a in zip(world.specs.classes, change, strict=True):
            worst[c] = max(worst.get(c, 0.0), float(a))
    assert {"pedestrian", "cart", "wheelchair"} <= set(worst)
    for c, a in worst.items():
        assert a <= ACCEL_LIMIT_MPS2[c] + 1e-9, (c, a)
    assert worst["pedestrian"] > 0.5 * ACCEL_LIMIT_MPS2["pedestrian"]  # the bound is reached, not idle
