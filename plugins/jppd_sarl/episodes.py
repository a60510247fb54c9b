"""SARL's training episodes in the repository's simulator.

One episode: ``jppd_core.sim.world.World`` of the scenario at that episode seed (its reactive
participants, line-of-sight detections), the ``ground_truth`` tracker warmed up over the robot-free
warm-up as ``ClosedLoop.reset`` does, then one decision per control period by a *driver* (the
``orca`` planner for imitation, SARL's epsilon-greedy lookahead for RL) until collision, success
or the time limit, with ``ClosedLoop``'s precedence (collision > success > timeout). Run here
rather than through ``ClosedLoop`` because the reward needs the physics facts of each step (the
smallest clearance to each participant within the step's substeps), which ``ClosedLoop.step``
records but does not return; no recording, twin or fault injection is needed to train.

Recorded per decision: the joint state before it (self (7,), entities (E_t, 7)) and its reward
(``features.step_reward``); after a timeout also the state it ended in (to bootstrap from).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from jppd_builtin.ground_truth import GroundTruthTracker
from jppd_builtin.orca_planner import OrcaPlanner
from jppd_core import config
from jppd_core.adapters import velocity_to_command
from jppd_core.layouts import episode_scenario
from jppd_core.loop import component_context
from jppd_core.scenario_loading import load_scenario
from jppd_core.sim.world import World
from jppd_core.streams import stream_int
from jppd_core.types import Command, Observation, Tracks
from jppd_sarl.features import Scene, joint_state, scene_from, step_reward
from jppd_sarl.policy import SarlPolicy
from jppd_sarl.sarl_config import SarlConfig

Driver = Callable[[Observation, Tracks, Scene], Command]  # one decision, planning frame


@dataclass
class Episode:
    """One played episode's transitions (T decisions)."""

    seed: int
    family: str
    owns: np.ndarray  # (T, 7) float32 self states before each decision
    entities: list[np.ndarray]  # T arrays (E_t, 7) float32
    rewards: np.ndarray  # (T,)
    outcome: str  # collision | success | timeout
    final_own: np.ndarray | None = None  # (7,) the state a timeout ended in
    final_entities: np.ndarray | None = None  # (E, 7)
    explored: int = 0  # decisions drawn at random (epsilon)
    extras: dict[str, float] = field(default_factory=dict)

    @property
    def steps(self) -> int:
        return int(len(self.rewards))

    def discounted_return(self, gamma_bar: float) -> float:
        """sum_t gamma_bar^t r_t from the first decision."""
        return float(np.sum(self.rewards * gamma_bar ** np.arange(self.steps)))


def training_scenario(path: str | Path, time_limit: float) -> config.Scenario:
    """A family's scenario file as training plays it: time limit ``time_limit`` [s], an 8-beam
    LiDAR (SARL reads tracks, not scans; the scan costs time), the file's robot and people."""
    return load_scenario(path, [f"episode.time_limit={time_limit}", "sensors.lidar.beams=8", "faults=[]"])


def _outcome(world: World, facts: dict, goal_tolerance: float) -> str | None:
    """``ClosedLoop._end``'s decision: collision (any clearance < 0) before success."""
    clear = facts["min_clearance"]
    if (clear.size and float(np.min(clear)) < 0.0) or facts["min_static_clearance"] < 0.0:
        return "collision"
    if np.linalg.norm(world.robot_position - world.route.goal) <= goal_tolerance:
        return "success"
    return None


def play_episode(scenario: config.Scenario, episode_seed: int, drive: Driver, cfg: SarlConfig,
                 family: str = "") -> Episode:
    """Play one episode with ``drive`` deciding every control period; see the module docstring."""
    sc = episode_scenario(scenario, episode_seed)
    world = World(sc, episode_seed, mode="robot")
    world.reset()
    ctx = component_context(sc)
    tracker = GroundTruthTracker(ctx)
    tracker.reset(stream_int(episode_seed, "component/tracker"))
    while world.cycle < 0:  # robot-free warm-up: the tracker's histories
        tracker.update(world.observe())
        world.step(np.zeros(2), 0.0)
    dt, tol = sc.episode.control_period, sc.episode.goal_tolerance
    owns, ents, rewards = [], [], []
    previous_yaw: float | None = None
    outcome = None
    while outcome is None:
        obs = world.observe(previous_yaw=previous_yaw)
        previous_yaw = obs.frame.yaw
        tracks = tracker.update(obs)
        scene = scene_from(obs, tracks, ctx.robot, cfg.state)
        own, ent = joint_state(scene)
        command = drive(obs, tracks, scene)
        facts = world.step(obs.frame.vectors_to_world(np.array([command.vx, command.vy])), command.yaw_rate)
        outcome = _outcome(world, facts, tol)
        clear = facts["min_clearance"]
        closest = float(np.min(clear)) if clear.size else float("inf")
        rewards.append(step_reward(outcome, closest, dt, cfg.reward))
        owns.append(own)
        ents.append(ent)
        if outcome is None and world.time >= world.time_limit - 1e-9:
            outcome = "timeout"
    episode = Episode(int(episode_seed), family, np.array(owns, np.float32).reshape(-1, 7), ents,
                      np.array(rewards), outcome)
    if outcome == "timeout":  # the state it stopped in: the bootstrap of the last decision
        obs = world.observe(previous_yaw=previous_yaw)
        episode.final_own, episode.final_entities = joint_state(scene_from(obs, tracker.update(obs), ctx.robot, cfg.state))
    return episode


def orca_driver(scenario: config.Scenario) -> Driver:
    """The demonstrator: the registered ``orca`` planner (default parameters) on the same tracks."""
    planner = OrcaPlanner(component_context(scenario))

    def drive(obs: Observation, tracks: Tracks, scene: Scene) -> Command:
        return planner.plan(obs, tracks, None).command

    return drive


class SarlDriver:
    """SARL's epsilon-greedy decision (``epsilon`` 0: exactly the ``sarl`` planner's command)."""

    def __init__(self, policy: SarlPolicy, scenario: config.Scenario, epsilon: float, rng: np.random.Generator):
        self.policy, self.epsilon, self.rng = policy, epsilon, rng
        self.limits = component_context(scenario).robot
        self.dt = scenario.episode.control_period
        self.explored = 0

    def __call__(self, obs: Observation, tracks: Tracks, scene: Scene) -> Command:
        index, q = self.policy.choose(scene, self.dt, self.epsilon, self.rng)
        self.explored += int(np.isnan(q))
        return velocity_to_command(scene.rotation.T @ self.policy.actions(scene.v_pref)[index], self.limits)
