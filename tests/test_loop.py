"""Closed-loop edge cases: an empty world, planner fallbacks counted."""

from __future__ import annotations

import numpy as np

from jppd_core.config import Scenario
from jppd_core.interfaces import Planner
from jppd_core.loop import ClosedLoop, build_stack, component_context
from jppd_core.registry import Registry
from jppd_core.runner import episode_record
from jppd_core.types import Command, Plan


def empty_world() -> Scenario:
    return Scenario.model_validate({"name": "empty", "family": "test", "world": {"size": [10, 6]},
                                    "robot": {"start": {"fixed": [1, 3]}, "goal": {"fixed": [9, 3]}}})


def test_world_without_participants_runs_and_scores() -> None:
    sc = empty_world()
    h = ClosedLoop(sc, build_stack(sc, Registry.load(entry_points=False))).run(0)
    assert h.outcome == "success"
    assert h.participants.positions.shape == (h.steps + 1, 0, 2)
    record = episode_record(h, sc, 0, 0)
    assert record["min_clearance_m"] is None and record["collision"] is False


class CreepPlanner(Planner):
    """Creeps toward the goal and declares a fallback on every other cycle."""

    uses_predictions = False

    def reset(self, seed: int) -> None:
        self.cycles = 0

    def _plan(self, observation, tracks, forecast) -> Plan:
        self.cycles += 1
        dt = self.context.control_period
        v = 0.3 * observation.goal.position / np.linalg.norm(observation.goal.position)
        return Plan(observation.stamp, np.outer(np.arange(1, 4) * dt, v), dt, Command(v[0], v[1], 0.0),
                    diagnostics={"fallback": "brake" if self.cycles % 2 == 0 else None})


def test_declared_planner_fallbacks_are_counted() -> None:
    sc = empty_world().model_copy(update={"episode": empty_world().episode.model_copy(update={"time_limit": 2.0})})
    stack = build_stack(sc, Registry.load(entry_points=False))
    stack.planner = CreepPlanner(component_context(sc))
    h = ClosedLoop(sc, stack, compute_twin=False).run(0)
    assert h.fallbacks["planner_fallback"] == h.steps // 2


def test_driving_into_a_prop_is_a_robot_at_fault_static_collision() -> None:
    from jppd_core import config

    sc = Scenario.model_validate({
        "name": "post", "family": "test",
        "world": {"size": [10, 6], "props": [{"shape": "disc", "center": [5.0, 3.0], "radius": 0.3}]},
        "robot": {"start": {"fixed": [1, 3]}, "goal": {"fixed": [9, 3]}},
    })
    stack = build_stack(sc, Registry.load(entry_points=False), overrides={"planner": config.ComponentSpec(type="straight")})
    h = ClosedLoop(sc, stack, compute_twin=False).run(0)
    assert h.outcome == "collision" and h.collision_with == "static"
    assert h.robot_at_fault is True
    assert np.linalg.norm(h.robot_positions[-1] - [5.0, 3.0]) < 0.3 + 0.2 + 0.05
