"""The rollout teacher: rollouts leave the world untouched, the route measure, the deadlock breaker."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from jppd_core.loop import ClosedLoop
from jppd_core.registry import default_registry
from jppd_core.scenario_loading import load_scenario
from jppd_core.shortest_path import shortest_path_length
from jppd_core.types import StaticMap
from jppd_joint.datagen.evaluate import STACK
from jppd_joint.datagen.generate import privileged_loop
from jppd_joint.datagen.rollout_expert import STRATEGIES, RolloutExpert, RouteCostToGo

ROOT = Path(__file__).resolve().parents[1]


def _loop(name: str, overrides: list[str] | None = None) -> tuple[ClosedLoop, RolloutExpert]:
    sc = load_scenario(ROOT / "scenarios" / f"{name}.yaml", [STACK % "orca", *(overrides or [])])
    loop = privileged_loop(sc, default_registry(), "teacher")
    return loop, loop.stack.planner


def test_deliberation_restores_the_world_exactly():
    loop, teacher = _loop("corridor_bottleneck")
    from jppd_core.sim.world import World

    world = World(loop.scenario, 1002)
    world.reset()
    for _ in range(40):
        world.step(np.array([0.6, 0.0]), 0.0)
    teacher.attach(type("L", (), {"world": world})())
    teacher._plan_route(world)
    before = (world.time, world.robot_position.copy(), world.participant_positions().copy(),
              world.participant_velocities().copy())
    name = teacher.deliberate(world)
    assert name in STRATEGIES and teacher.deliberations == 1
    after = (world.time, world.robot_position, world.participant_positions(), world.participant_velocities())
    assert before[0] == after[0]
    for a, b in zip(before[1:], after[1:]):
        np.testing.assert_array_equal(a, b)
    # the next steps are those of a world that was never rolled out
    twin = World(loop.scenario, 1002)
    twin.reset()
    for _ in range(40):
        twin.step(np.array([0.6, 0.0]), 0.0)
    for _ in range(5):
        world.step(np.array([0.3, 0.1]), 0.0)
        twin.step(np.array([0.3, 0.1]), 0.0)
    np.testing.assert_array_equal(world.participant_positions(), twin.participant_positions())


def test_route_cost_to_go_goes_around_a_wall_and_backs_along_the_route():
    # a wall from (5, -3) to (5, 1) between start (0, 0) and goal (10, 0): the route passes (5, 1)
    sm = StaticMap(segments=np.array([[[5.0, -3.0], [5.0, 1.0]]]), discs=np.zeros((0, 3)), polygons=())
    start, goal = np.array([0.0, 0.0]), np.array([10.0, 0.0])
    route = RouteCostToGo(sm, start, goal, 0.2, (-1.0, -4.0, 11.0, 4.0))
    exact = shortest_path_length(sm, start, goal, 0.2, (-1.0, -4.0, 11.0, 4.0))
    assert exact > 10.2  # around the wall's end (the straight line is 10)
    assert route(start) == pytest.approx(exact, rel=2e-3)  # may cut a corner of the grown obstacle
    assert route(goal) == pytest.approx(0.0, abs=1e-9)
    assert route(np.array([4.0, -2.0])) > 7.0  # below the wall's end: back up and around it
    # 1 m back along the route from 1 m past the start is the start
    ahead = start + (route.vertices[1] - start) / np.linalg.norm(route.vertices[1] - start)
    np.testing.assert_allclose(route.behind(ahead, 1.0), start, atol=1e-9)
    np.testing.assert_allclose(route.behind(ahead, 5.0), start, atol=1e-9)  # never past the start


def test_a_stalled_robot_with_no_way_forward_backs_off():
    loop, teacher = _loop("corridor_bottleneck")
    from jppd_core.sim.world import World

    world = World(loop.scenario, 1000, mode="robot")
    world.reset()
    teacher.attach(type("L", (), {"world": world})())
    teacher._plan_route(world)
    # nothing can move the robot forward: every rollout ends where it starts
    teacher._score = lambda w, name, prefix=None: (5.0, teacher._route(w.robot_position), True)  # type: ignore[method-assign]
    teacher._stalled_s = teacher.rollout.stall_s
    here = teacher._route(world.robot_position)
    assert teacher.deliberate(world) == "back_off" and teacher._deadlocks == 1
    assert teacher._route(teacher._back_spot) > here  # farther from the goal: room made
    # held until a rollout gets past the point of the deadlock
    teacher._stalled_s = 0.0
    assert teacher.deliberate(world) == "back_off"
    teacher._score = lambda w, name, prefix=None: (1.0, here - 2.0, name == "route")  # type: ignore[method-assign]
    assert teacher.deliberate(world) == "route" and teacher._back_spot is None


def _stalled_teacher():
    loop, teacher = _loop("corridor_bottleneck")
    from jppd_core.sim.world import World

    world = World(loop.scenario, 1000, mode="robot")
    world.reset()
    while world.cycle < 0:  # the warm-up: the robot appears at its start at cycle 0
        world.step(np.zeros(2), 0.0)
    teacher.attach(type("L", (), {"world": world})())
    teacher._plan_route(world)
    teacher._stalled_s = teacher.rollout.stall_s
    return world, teacher


def test_progress_that_ends_in_a_collision_is_no_way_out():
    world, teacher = _stalled_teacher()
    here = teacher._route(world.robot_position)
    # only a colliding rollout gets on (into the cart); the safe ones stand
    teacher._score = lambda w, name, prefix=None: ((50.0, here - 2.0, False) if name == "route"  # type: ignore[method-assign]
                                      else (5.0, here, True))
    assert teacher.deliberate(world) == "back_off" and teacher._deadlocks == 1


def test_a_robot_getting_nowhere_for_deadlock_s_backs_off_whatever_the_rollouts_promise():
    world, teacher = _stalled_teacher()
    here = teacher._route(world.robot_position)
    teacher._score = lambda w, name, prefix=None: (1.0, here - 1.0, True)  # type: ignore[method-assign]
    teacher._no_progress_s = teacher.rollout.deadlock_s - 0.5
    assert teacher.deliberate(world) != "back_off"  # the rollouts' way forward is tried first
    teacher._no_progress_s = teacher.rollout.deadlock_s
    assert teacher.deliberate(world) == "back_off" and teacher._no_progress_s == 0.0


def test_the_no_progress_clock_runs_near_people_and_restarts_on_progress():
    world, teacher = _stalled_teacher()
    teacher._stalled_s = 0.0
    teacher._track_progress(world, True, 0.1)
    for _ in range(5):
        teacher._track_progress(world, True, 0.1)  # near people, not moving: the clock runs
    assert abs(teacher._no_progress_s - 0.5) < 1e-9
    teacher._track_progress(world, False, 0.1)  # nobody near: restarted
    assert teacher._no_progress_s == 0.0
    teacher._track_progress(world, True, 0.1)
    teacher._mark_left += teacher.rollout.progress_step  # as if the robot had been farther back
    teacher._track_progress(world, True, 0.1)
    assert teacher._no_progress_s == 0.0


def test_the_back_off_follows_the_route_around_the_trolley_not_through_it():
    from jppd_joint.datagen.expert import static_clearance

    world, teacher = _stalled_teacher()
    start = np.array([10.96, 0.33])  # beside the bin, low in the corridor (corridor seed 1015)
    teacher._back_arc = teacher._route.arc_to_goal(start) + 5.0  # 5 m back: beyond the trolley
    teacher._back_spot = teacher._aside(teacher._route.behind(start, 5.0), world)
    assert teacher._back_spot[0] < 7.0  # on the far side of the trolley (x 7.0-8.4)
    control = teacher._controller("back_off", world)
    fake = type("W", (), {"robot_position": start.copy(), "robot_heading": 0.0})()
    sm = world.static_map
    radius = teacher.context.robot.radius
    for _ in range(200):  # holonomic base: integrate the commanded world velocity
        v, _ = control(fake)
        fake.robot_position = fake.robot_position + 0.1 * v
        assert static_clearance(fake.robot_position[None], sm.edges, sm.discs)[0] > radius
    assert np.linalg.norm(fake.robot_position - teacher._back_spot) < 0.1


def test_a_back_off_whose_rollout_collides_stands_instead():
    world, teacher = _stalled_teacher()
    here = teacher._route(world.robot_position)
    teacher._score = lambda w, name, prefix=None: ((90.0, here + 1.0, False) if name == "back_off"  # type: ignore[method-assign]
                                      else (5.0, here, True))
    assert teacher.deliberate(world) == "stand" and teacher._back_spot is not None


def test_the_chosen_rollout_is_followed_exactly_and_offered_again_as_its_continuation():
    loop, teacher = _loop("corridor_bottleneck", ["episode.time_limit=14"])
    loop.run(1006)  # meets the oncoming walkers at the trolley gap from about 5 s
    assert teacher.deliberations > 3 and teacher.continued > 0
    assert teacher.replay_misses == 0  # every followed step was where its rollout said (to 1e-6 m)


def test_rollouts_are_spent_where_the_batched_expert_stalls_only():
    world, teacher = _stalled_teacher()
    teacher._stalled_s = 0.0
    route = teacher._route
    # the corridor's narrowings are beside the trolley (x 7.0-8.4) and the bin (x 13.0), nowhere else
    xs = np.array([route.point_at(a)[0] for a in teacher._narrow_arcs])
    assert len(xs) and np.all(((xs > 6.5) & (xs < 8.9)) | ((xs > 12.3) & (xs < 13.7)))
    assert not teacher._needs_look(world, near=False)
    assert teacher._needs_look(world, near=True)  # at rest at the start, someone near
    pos = world.participant_positions()
    same = np.tile([1.0, 0.0], (len(pos), 1))  # everyone walking the robot's way at its speed
    fast = type("W", (), {"robot_velocity": np.array([1.0, 0.0]), "robot_position": np.array([3.0, 1.0]),
                          "active": world.active, "left": world.left, "specs": world.specs,
                          "participant_positions": lambda self: pos, "participant_velocities": lambda self: same})()
    assert not teacher._needs_look(fast, near=True)  # moving freely, no narrowing within 3 m
    fast.robot_position = np.array([5.0, 1.0])
    assert teacher._needs_look(fast, near=True)  # the trolley gap 2 m ahead


def test_someone_about_to_meet_a_fast_robot_gets_a_look():
    world, teacher = _stalled_teacher()
    teacher._stalled_s = 0.0
    act = np.flatnonzero(world.active & ~world.left)
    assert len(act)
    i = int(act[0])
    gap = world.specs.radii[i] + teacher.context.robot.radius + 0.7  # 0.7 m edge to edge ahead
    here = np.array([3.0, 1.0])
    pos = world.participant_positions().copy()
    pos[i] = here + np.array([gap, 0.0])
    vel = np.zeros_like(pos)
    fake = type("W", (), {"active": world.active, "left": world.left, "specs": world.specs,
                          "robot_position": here, "robot_velocity": np.array([1.0, 0.0]),
                          "participant_positions": lambda self: pos,
                          "participant_velocities": lambda self: vel})()
    assert abs(teacher._time_to_contact(fake) - 0.7) < 1e-6  # closing at 1 m/s
    assert teacher._needs_look(fake, near=True)  # fast, no narrowing, but 0.7 s from contact
    vel[i] = [1.0, 0.0]  # walking away at the robot's speed: no contact ahead
    assert teacher._time_to_contact(fake) == np.inf and not teacher._needs_look(fake, near=True)
