"""Load a scenario, swap a component in code, run it, and read the metrics.

    python examples/run_scenario.py [scenarios/plaza_crossing.yaml]
"""

from __future__ import annotations

import sys

import numpy as np

from jppd_core.interfaces import Planner
from jppd_core.loop import build_stack, component_context
from jppd_core.registry import Registry
from jppd_core.runner import run_episodes
from jppd_core.scenario_loading import load_scenario
from jppd_core.types import Command, Forecast, Observation, Plan, Tracks


class SlowDownPlanner(Planner):
    """Heads for the goal, slowing down in proportion to the nearest tracked participant."""

    uses_predictions = False

    def _plan(self, observation: Observation, tracks: Tracks, forecast: Forecast | None) -> Plan:
        limits, dt, k = self.context.robot, self.context.control_period, self.context.horizon_steps
        goal = observation.goal.position  # planning frame: the robot is at the origin
        distance = float(np.linalg.norm(goal))
        nearest = float(np.min(np.linalg.norm(tracks.positions, axis=1) - tracks.radii)) if tracks.count else np.inf
        speed = min(limits.max_speed, distance, limits.max_speed * max(0.0, nearest - 0.5) / 1.5)
        velocity = speed * goal / max(distance, 1e-9)
        trajectory = np.outer(np.arange(1, k + 1) * dt, velocity)
        return Plan(observation.stamp, trajectory, dt, Command(float(velocity[0]), float(velocity[1]), 0.0))


def main(path: str = "scenarios/plaza_crossing.yaml") -> None:
    scenario = load_scenario(path)
    registry = Registry.load()
    stack = build_stack(scenario, registry)  # the components the scenario file names
    for name, planner in (("orca", stack.planner), ("slow_down", SlowDownPlanner(component_context(scenario)))):
        stack.planner, stack.planner_name = planner, name  # swap the planner in code
        result = run_episodes(scenario, stack, episodes=3, seed=0)
        s = result.summary
        print(f"{name:10s} success {s['success_rate']:5.1f} %  collisions {s['collision_rate']:5.1f} %  "
              f"time to goal {s.get('time_to_goal_s_mean') or float('nan'):5.1f} s  "
              f"near misses/100 {s['near_misses_per_100']:6.1f}")


if __name__ == "__main__":
    main(*sys.argv[1:])
