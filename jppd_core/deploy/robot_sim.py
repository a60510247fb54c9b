"""The robot side of a deployment played by the pymunk world: sensors out, a Twist in.

Used in process by ``jppd deploy`` (the default transport) and over the wire by ``jppd sim-serve``:
one class, so both give the runtime the same messages. Each cycle ``sense()`` makes the scan,
odometry, localization pose and goal of the world's current state (the scenario's own sensor
models; localization is the true pose, as ``ClosedLoop`` without faults), ``actuate(twist)``
steps the world one control period with the body-frame command (actuator limits, physics) and
returns the episode's outcome once it ends (collision > success > time limit, as ``ClosedLoop``).
The first ``episode.history_steps`` cycles are the robot-free warm-up; their commands are ignored.
``sensor_messages`` (an observation as those messages) also gives ``jppd run --mcap`` its logged inputs.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from jppd_core import config
from jppd_core.deploy.messages import OdomMsg, PoseMsg, ScanMsg, SensorFrame, TwistMsg, scan_message, world_velocity
from jppd_core.layouts import episode_scenario
from jppd_core.sim.world import World
from jppd_core.types import Observation


@dataclass(frozen=True)
class Frames:
    map: str = "map"
    odom: str = "odom"
    base: str = "base_link"
    scan: str = "base_link"


class RobotSim:
    """One episode of ``scenario`` (seed ``seed``) as a robot: ``sense`` / ``actuate`` per cycle."""

    def __init__(self, scenario: config.Scenario, seed: int, frames: Frames = Frames()):
        self.scenario = scenario
        self.seed = int(seed)
        self.frames = frames
        self.world = World(episode_scenario(scenario, self.seed), self.seed, mode="robot")
        self.world.reset()
        self.seq = 0
        self.outcome: str | None = None
        self.min_clearance = np.inf  # [m] closest approach to any participant over the episode
        self.min_static_clearance = np.inf

    @property
    def goal(self) -> np.ndarray:
        return self.world.route.goal

    @property
    def warm_up(self) -> bool:
        return self.world.cycle < 0

    def sense(self) -> SensorFrame:
        """The messages of the world's current state (time ``world.time``)."""
        return sensor_messages(self.world.observe(), float(self.world.time), self.goal, self.frames, self.seq)

    def actuate(self, twist: TwistMsg) -> str | None:
        """One control period with ``twist`` (ignored in warm-up); the outcome once the episode ends."""
        w = self.world
        present = w.robot_present
        heading = w.robot_heading if present else 0.0
        v = world_velocity(twist, heading) if present else np.zeros(2)
        facts = w.step(v, twist.wz if present else 0.0)
        self.seq += 1
        if not present or self.outcome is not None:
            return self.outcome
        clear = facts["min_clearance"]
        if clear.size:
            self.min_clearance = min(self.min_clearance, float(np.min(clear)))
        self.min_static_clearance = min(self.min_static_clearance, float(facts["min_static_clearance"]))
        if (clear.size and float(np.min(clear)) < 0.0) or facts["min_static_clearance"] < 0.0:
            self.outcome = "collision"
        elif np.linalg.norm(w.robot_position - w.route.goal) <= self.scenario.episode.goal_tolerance:
            self.outcome = "success"
        elif w.time >= w.time_limit - 1e-9:
            self.outcome = "timeout"
        return self.outcome


def sensor_messages(obs: Observation, t: float, goal: np.ndarray, frames: Frames, seq: int) -> SensorFrame:
    """An observation as a robot sends it: the scan (base frame), odometry, localization and goal.

    Args:
        obs: the simulator's observation (planning frame; its origin and heading are the pose used).
        t: [s] the stamp of every message.
        goal: (2,) [m] the goal in the map frame.
        frames: the frame ids.
        seq: the sequence number of the frame.
    """
    heading = obs.robot.heading + obs.frame.yaw  # the pose observe() used (true pose, or the start in warm-up)
    # observe() adds (heading - frame.yaw) to the body-frame beams: take it off again
    scan = scan_message(obs.scan, heading - obs.frame.yaw, frames.scan) if obs.scan is not None else None
    odo = obs.odometry
    c, s = np.cos(odo.pose[2]), np.sin(odo.pose[2])
    v = np.asarray(odo.velocity, float)
    odom = OdomMsg.of(t, frames.odom, frames.base, float(odo.pose[0]), float(odo.pose[1]), float(odo.pose[2]),
                      float(c * v[0] + s * v[1]), float(-s * v[0] + c * v[1]), float(odo.yaw_rate))
    origin = obs.frame.origin
    pose = PoseMsg.of(t, frames.map, float(origin[0]), float(origin[1]), float(heading))
    goal_msg = PoseMsg.of(t, frames.map, float(goal[0]), float(goal[1]), 0.0)
    return SensorFrame(scan=scan, odom=odom, pose=pose, goal=goal_msg, seq=seq)
