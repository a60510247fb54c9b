"""The simulator's closed loop: sense -> the control cycle -> actuate -> physics, recorded.

``ClosedLoop.reset(seed)`` starts an episode (world, components, fault hooks, the robot-free
warm-up), ``ClosedLoop.step()`` plays one control period and returns its ``StepResult``, and
``ClosedLoop.run(seed)`` is ``reset`` plus ``step`` until the episode ends, returning the recorded
``EpisodeHistory`` (with its counterfactual twin). ``jppd run``, ``jppd bench``, the examples and
the data generator all play episodes through it.

What this file owns is the simulator's side of a cycle: the sensing (the world's localization,
scan and detections, with the fault hooks that stand in for sensor faults), the actuation (the
world's actuator limits and physics), the recording and the termination (collision > success >
timeout). The decision in between is ``jppd_core.cycle.ControlCycle.step``, the one control
cycle, and every watchdog and fallback it applies is in ``jppd_core.watchdogs``.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from jppd_core import config, errors
from jppd_core.cycle import STAGES, ControlCycle, CycleEvent, StageLatencies, StepResult
from jppd_core.fault_injection import fault_hooks
from jppd_core.faults import FaultHooks
from jppd_core.history import EpisodeHistory, ParticipantTrace, PredictionRecord, TrackRecord
from jppd_core.interfaces import (
    Component,
    ComponentContext,
    Guidance,
    Planner,
    Predictor,
    SafetyFilter,
    Tracker,
)
from jppd_core.layouts import episode_scenario
from jppd_core.sim.geometry import closest_static_point
from jppd_core.sim.world import World
from jppd_core.types import Command, Observation, RobotLimits
from jppd_core.watchdogs import PoseCheck, Watchdogs

__all__ = ["STAGES", "ClosedLoop", "Stack", "StepResult", "bind_guidance", "build_stack", "component_context",
           "robot_limits", "simulate_participants", "world_class"]

@dataclass
class Stack:
    """The five components of one run, built from ``scenario.stack`` or passed in code."""

    tracker: Tracker
    predictor: Predictor
    planner: Planner
    guidance: Guidance
    safety_filter: SafetyFilter
    planner_name: str = "planner"
    tracker_name: str = "tracker"
    faults: FaultHooks = field(default_factory=FaultHooks)  # the hooks the components were given

    def components(self) -> dict[str, Component]:
        return {"tracker": self.tracker, "predictor": self.predictor, "planner": self.planner,
                "guidance": self.guidance, "safety_filter": self.safety_filter}


def robot_limits(scenario: config.Scenario) -> RobotLimits:
    r = scenario.robot
    return RobotLimits(r.kinematics, r.radius, r.max_speed, r.max_accel, r.max_yaw_rate)


def component_context(scenario: config.Scenario, extras: dict[str, Any] | None = None, *,
                      faults: FaultHooks | None = None, guidance: Guidance | None = None,
                      trust_checkpoint: bool | None = None) -> ComponentContext:
    """The context every component of ``scenario`` is built with (control period, limits, ...).

    ``faults`` / ``guidance`` / ``trust_checkpoint`` fill the typed fields of the same names (by
    default from ``extras``, which keeps them too, for older plugins: ``interfaces.context_value``).
    """
    ep = scenario.episode
    extras = dict(extras or {})
    return ComponentContext(
        control_period=ep.control_period, horizon_steps=ep.horizon_steps,
        history_steps=ep.history_steps, robot=robot_limits(scenario),
        rng=np.random.default_rng(0), extras=extras,
        faults=faults if faults is not None else extras.get("faults"),
        guidance=guidance if guidance is not None else extras.get("guidance"),
        trust_checkpoint=bool(extras.get("trust_checkpoint", False) if trust_checkpoint is None else trust_checkpoint),
    )


def build_stack(
    scenario: config.Scenario,
    registry: Any,
    faults: FaultHooks | None = None,
    overrides: dict[str, config.ComponentSpec] | None = None,
    extras: dict[str, Any] | None = None,
) -> Stack:
    """Create the scenario's components through the registry, and give the planner its guidance.

    Every component's context carries the fault hooks (``context.faults``, also
    ``extras["faults"]``: by default those of the scenario's ``faults`` section,
    ``jppd_core.fault_injection.fault_hooks``); the scenario's guidance is built first and is in
    the context of the others (``context.guidance``, also ``extras["guidance"]``). ``extras``
    adds run-wide settings for every component (``jppd run --trust-checkpoint``:
    ``trust_checkpoint``, also ``context.trust_checkpoint``).

    Guidance (``bind_guidance``): a planner that declares ``uses_guidance`` gets, through
    ``Planner.use_guidance``, the scenario's guidance when ``stack.guidance`` names one other than
    ``none``, else its own ``default_guidance()`` built through the registry; ``Stack.guidance``
    is the one it uses. A planner that uses none refuses a guidance other than ``none``.
    """
    specs = {k: getattr(scenario.stack, k) for k in ("tracker", "predictor", "planner", "guidance", "safety_filter")}
    specs.update(overrides or {})
    hooks = faults if faults is not None else fault_hooks(scenario)
    common = {**(extras or {}), "faults": hooks}
    guidance = registry.create("guidance", specs["guidance"], component_context(scenario, common))
    shared = {**common, "guidance": guidance}
    tracker = registry.create("tracker", specs["tracker"], component_context(scenario, shared))
    predictor = registry.create("predictor", specs["predictor"], component_context(scenario, shared))
    planner = registry.create("planner", specs["planner"], component_context(scenario, shared))
    used = bind_guidance(planner, specs["planner"].type, specs["guidance"], guidance, registry,
                         component_context(scenario, common))
    return Stack(
        tracker=tracker,
        predictor=predictor,
        planner=planner,
        guidance=used,
        safety_filter=registry.create("safety_filter", specs["safety_filter"], component_context(scenario, shared)),
        planner_name=specs["planner"].type,
        tracker_name=specs["tracker"].type,
        faults=hooks,
    )


def bind_guidance(planner: Planner, planner_name: str, spec: config.ComponentSpec, guidance: Guidance,
                  registry: Any, context: ComponentContext) -> Guidance:
    """The guidance ``planner`` uses, handed to it (``Planner.use_guidance``); see ``build_stack``.

    Args:
        planner, planner_name: the built planner and its registered name (for messages).
        spec, guidance: the scenario's ``stack.guidance`` and the instance built from it.
        registry, context: to build the planner's declared default (``spec`` naming ``none``).
    Raises:
        errors.UserError: a guidance other than ``none`` for a planner that uses none.
    """
    named = spec.type != "none"
    if not planner.uses_guidance:
        if named:
            raise errors.UserError([
                f"stack.guidance.type: {spec.type!r}, but planner {planner_name!r} uses no guidance "
                f"(it does not declare Planner.uses_guidance), so the guidance would be ignored; set "
                f"stack.guidance.type: none, or use a planner that samples with guidance (e.g. jppd)"])
        return guidance
    if not named:
        name, params = planner.default_guidance()
        if name != "none":
            guidance = registry.create("guidance", config.ComponentSpec(type=name, params=dict(params)),
                                       context,
                                       key_path=f"stack.guidance (planner {planner_name!r}'s default, {name!r})")
    planner.use_guidance(guidance)
    return guidance


def world_class(scenario: config.Scenario) -> type[World]:
    """The world engine ``scenario.world.engine`` names: ``World`` (pymunk, 2D) or ``MujocoWorld``.

    Raises:
        errors.UserError: ``mujoco`` without the mujoco package (one line naming the install command).
    """
    if scenario.world.engine == "mujoco":
        from jppd_core.sim3d import require_mujoco

        require_mujoco()
        from jppd_core.sim3d.world import MujocoWorld

        return MujocoWorld
    return World


def _trace(positions: list, velocities: list, active: list) -> ParticipantTrace:
    t, n = len(positions), (positions[0].shape[0] if positions else 0)
    return ParticipantTrace(  # explicit shapes: a scenario may have no participants (n = 0)
        positions=np.array(positions, dtype=float).reshape(t, n, 2),
        velocities=np.array(velocities, dtype=float).reshape(t, n, 2),
        active=np.array(active, dtype=bool).reshape(t, n),
    )


def simulate_participants(scenario: config.Scenario, episode_seed: int, mode: str = "twin",
                          robot_parked: bool = False, until: float | None = None) -> ParticipantTrace:
    """Participants' trace from t = 0 with the robot absent (``twin``) or parked far away.

    Runs the warm-up, then zero robot commands up to ``until`` [s] (default: the time limit).
    """
    world = world_class(scenario)(episode_scenario(scenario, episode_seed), episode_seed, mode=mode)
    world.reset(robot_parked=robot_parked)
    while world.cycle < 0:
        world.step(np.zeros(2), 0.0)
    end = world.time_limit if until is None else until
    pos, vel, act = [], [], []
    while True:
        pos.append(world.participant_positions())
        vel.append(world.participant_velocities())
        act.append(world.active.copy())
        if world.time >= end - 1e-9:
            break
        world.step(np.zeros(2), 0.0)
    return _trace(pos, vel, act)



class _Recorder:
    """One episode's record as ``EpisodeHistory`` stores it (world frame), filled cycle by cycle."""

    def __init__(self, keep_predictions: bool):
        self.keep_predictions = keep_predictions
        self.rec: dict[str, list] = {k: [] for k in (
            "times", "rpos", "rvel", "rhead", "ppos", "pvel", "pact", "clear", "sclear",
            "nominal", "filtered", "executed", "status", "slack", "plans", "tracks", "visible", "samples")}
        self.lat: dict[str, list[float]] = {s: [] for s in STAGES}
        self.predictions: list[PredictionRecord] = []
        self.fallbacks: dict[str, int] = {}
        self.events: list[dict[str, Any]] = []
        self.dropped: dict[str, int] = {}
        self.dropped_max: dict[str, int] = {}
        self.planner_fallback_cycles = 0

    def state(self, world: World) -> None:
        rec = self.rec
        rec["times"].append(world.time)
        rec["rpos"].append(world.robot_position)
        rec["rvel"].append(world.robot_velocity)
        rec["rhead"].append(world.robot_heading)
        rec["ppos"].append(world.participant_positions())
        rec["pvel"].append(world.participant_velocities())
        rec["pact"].append(world.active.copy())

    def cycle(self, r: StepResult, facts: dict[str, Any]) -> None:
        rec, obs = self.rec, r.observation
        for e in r.events:
            self.fallbacks[e.kind] = self.fallbacks.get(e.kind, 0) + 1
            self.events.append(e.as_dict())
        for stage, latency in r.latencies.as_dict().items():
            self.lat[stage].append(latency)
        for stage, n in r.dropped.items():
            self.dropped[stage] = self.dropped.get(stage, 0) + n
            self.dropped_max[stage] = max(self.dropped_max.get(stage, 0), n)
        self.planner_fallback_cycles += r.planner_fell_back
        rec["clear"].append(facts["min_clearance"])
        rec["sclear"].append(facts["min_static_clearance"])
        rec["nominal"].append(_world_command(obs, r.nominal))
        rec["filtered"].append(_world_command(obs, r.command))
        rec["executed"].append(facts["executed"])
        rec["status"].append(r.filter.status)
        rec["slack"].append(float(r.filter.slack))
        step = len(rec["status"]) - 1
        tracks, plan = r.tracks, r.plan
        rec["tracks"].append(TrackRecord(
            step=step, stamp=float(tracks.stamp), ids=tracks.ids.copy(),
            positions=obs.frame.points_to_world(tracks.positions),
            velocities=obs.frame.vectors_to_world(tracks.velocities)))
        rec["visible"].append(obs.detections.ids.copy())
        rec["plans"].append(obs.frame.points_to_world(plan.trajectory) if plan is not None and len(plan.trajectory)
                            else np.zeros((0, 2)))
        samples = r.robot_samples
        rec["samples"].append(obs.frame.points_to_world(samples) if samples is not None else np.zeros((0, 0, 2)))
        futures = r.futures
        if self.keep_predictions and futures is not None and futures.trajectories.size:
            self.predictions.append(PredictionRecord(
                step=step, ids=futures.ids.copy(), trajectories=obs.frame.points_to_world(futures.trajectories),
                weights=futures.weights.copy()))


def _world_command(obs: Observation, command: Command) -> np.ndarray:
    """(3,) a planning-frame command as world-frame (vx, vy, yaw rate); NaN stays NaN."""
    v = obs.frame.vectors_to_world(np.array([command.vx, command.vy]))
    return np.array([v[0], v[1], command.yaw_rate])


@dataclass
class _Ending:
    outcome: str = "timeout"
    collision_time: float | None = None
    collision_with: str | None = None
    toward_speed: float | None = None


class ClosedLoop:
    """Runs episodes of one scenario with one stack in the simulator.

    ``run(seed)`` plays a whole episode; ``reset(seed)`` then ``step()`` until ``done`` plays the
    same episode cycle by cycle (``history()`` then records it as ``run`` does), for a caller
    that looks at each ``StepResult`` as it comes.

    Args:
        scenario: the validated scenario.
        stack: the components (``build_stack``).
        faults: fault injection hooks (default: the stack's, which its components were given).
        compute_twin: also simulate the counterfactual twin (needed by the participant metrics).
        keep_predictions: record forecasts for closed-loop ADE/FDE.
        watchdogs: thresholds of the localization-jump watchdog (default ``Watchdogs()``).
    """

    def __init__(self, scenario: config.Scenario, stack: Stack, faults: FaultHooks | None = None,
                 compute_twin: bool = True, keep_predictions: bool = True,
                 watchdogs: Watchdogs | None = None):
        self.scenario = scenario
        self.stack = stack
        self.faults = faults if faults is not None else stack.faults
        self.watchdogs = watchdogs or Watchdogs()
        self.compute_twin = compute_twin
        self.keep_predictions = keep_predictions
        self.cycle = ControlCycle(scenario, stack, self.faults, self.watchdogs)
        self.world_class = world_class(scenario)  # the engine, checked before any episode
        self.world: World | None = None  # the episode's world (read by privileged experts while it runs)
        self.episode_seed: int | None = None
        self.done = True
        self._previous_yaw: float | None = None
        self._recorder: _Recorder | None = None
        self._ending = _Ending()

    # ------------------------------------------------------------------ the step API
    def reset(self, episode_seed: int) -> None:
        """Start episode ``episode_seed``: components and fault hooks reset, a fresh world, the
        robot-free warm-up (the tracker builds histories), the initial state recorded."""
        sc = self.scenario
        self.cycle = ControlCycle(sc, self.stack, self.faults, self.watchdogs)
        self.cycle.reset(episode_seed)
        world = self.world_class(episode_scenario(sc, episode_seed), episode_seed, mode="robot")  # world.layout drawn
        world.reset()
        self.world, self.episode_seed = world, int(episode_seed)
        while world.cycle < 0:  # robot-free warm-up
            self.cycle.warm_up(self._faulty_detections(world.observe()))
            world.step(np.zeros(2), 0.0)
        self._previous_yaw = None
        self._recorder = _Recorder(self.keep_predictions)
        self._ending = _Ending()
        self._recorder.state(world)
        self.done = world.time >= world.time_limit - 1e-9

    def step(self) -> StepResult:
        """One control period: sense, the control cycle, actuate, physics, record, check the end.

        Raises:
            RuntimeError: no episode is running (``reset`` first, or it has ended).
        """
        if self.done or self.world is None or self._recorder is None:
            raise RuntimeError("ClosedLoop.step: no episode running; call reset(seed) first")
        world, t = self.world, self.world.time
        cycle_start = time.perf_counter()
        obs, pose = self._sense(t)
        result = self.cycle.step(obs, pose)
        command = result.command
        v_world = obs.frame.vectors_to_world(np.array([command.vx, command.vy]))
        facts = world.step(v_world, command.yaw_rate)
        cycle_s = time.perf_counter() - cycle_start
        events = result.events
        if facts["rejected_non_finite"]:
            events = (*events, CycleEvent.at(t, "actuator_non_finite"))
        result = replace(result, events=events, latencies=replace(result.latencies, cycle=cycle_s),
                         executed=facts["executed"])
        self._recorder.cycle(result, facts)
        outcome = self._end(facts)
        self._recorder.state(world)
        if outcome is None and world.time >= world.time_limit - 1e-9:
            outcome = "timeout"
        if outcome is not None:
            self.done = True
            self._ending.outcome = outcome
            result = replace(result, outcome=outcome, done=True)
        return result

    def run(self, episode_seed: int, twin: ParticipantTrace | None = None) -> EpisodeHistory:
        """Play one episode (and its twin unless given or disabled) and return its history."""
        self.reset(episode_seed)
        while not self.done:
            self.step()
        return self.history(twin)

    # ------------------------------------------------------------------ the simulator's side
    def _sense(self, t: float) -> tuple[Observation, PoseCheck]:
        """This cycle's observation from the world, with the sensor fault hooks, and its pose check."""
        world = self.world
        assert world is not None
        position, heading = self.faults.on_localization(t, world.robot_position, world.robot_heading)
        # The same integrated odometry that Observation.odometry carries, read before observing
        # because the planning frame is built from the checked pose.
        pose = self.cycle.check_pose(position, heading, world.odometry_pose)
        obs = world.observe(localization=(pose.position, pose.heading), previous_yaw=self._previous_yaw)
        self._previous_yaw = obs.frame.yaw
        scan = self.faults.on_scan(t, obs.scan)
        if scan is not obs.scan:
            obs = Observation(obs.stamp, obs.frame, obs.robot, obs.goal, scan, obs.odometry, obs.detections, obs.static_map)
        return self._faulty_detections(obs), pose

    def _faulty_detections(self, obs: Observation) -> Observation:
        """``obs`` with the detections the fault hooks let through (a blackout: the old ones)."""
        det = self.faults.on_detections(obs.stamp, obs.detections)
        if det is obs.detections:
            return obs
        return Observation(obs.stamp, obs.frame, obs.robot, obs.goal, obs.scan, obs.odometry, det, obs.static_map)

    def _end(self, facts: dict[str, Any]) -> str | None:
        """"collision" or "success" after this step (precedence collision > success), else None."""
        world, end = self.world, self._ending
        assert world is not None
        clear = facts["min_clearance"]
        if (clear.size and float(np.min(clear)) < 0.0) or facts["min_static_clearance"] < 0.0:
            end.collision_time = world.time
            # The velocity the robot was executing, not the one after pymunk's contact response.
            moving = np.asarray(facts["executed"][:2], dtype=float)
            if clear.size and float(np.min(clear)) < facts["min_static_clearance"]:
                j = int(np.argmin(clear))
                end.collision_with = f"participant:{j}"
                toward = world.participant_positions()[j] - world.robot_position
            else:
                end.collision_with = "static"
                nearest = closest_static_point(world.robot_position, world.static_map)
                toward = (nearest - world.robot_position) if nearest is not None else np.zeros(2)
            toward /= max(float(np.linalg.norm(toward)), 1e-9)
            # At fault when moving toward the participant, wall or prop it touches (EVALUATION.md).
            end.toward_speed = float(moving @ toward)
            return "collision"
        if np.linalg.norm(world.robot_position - world.route.goal) <= self.scenario.episode.goal_tolerance:
            return "success"
        return None

    def history(self, twin: ParticipantTrace | None = None) -> EpisodeHistory:
        """The recorded episode so far (after ``run``, or ``reset`` and ``step`` until ``done``).

        ``twin``: the counterfactual twin's trace if already simulated; else it is simulated
        here (``compute_twin``), as far as the episode went.
        """
        sc, ep, world, r, end = self.scenario, self.scenario.episode, self.world, self._recorder, self._ending
        if world is None or r is None or self.episode_seed is None:
            raise RuntimeError("ClosedLoop.history: no episode played; call run(seed) or reset(seed) first")
        rec = r.rec
        # Recorded people cannot react, so a robot-free twin would replay them unchanged and the
        # participant-side metrics would read zero; without a twin they are reported n/a (None).
        recorded = sc.participants.recorded is not None
        twin_trace = None if recorded else twin
        if twin_trace is None and self.compute_twin and not recorded:
            # Only as far as the episode went: the metrics read the twin at the episode's states
            # alone, and the twin does not depend on the robot, so this is the full twin's prefix.
            twin_trace = simulate_participants(sc, self.episode_seed, mode="twin", until=world.time)
        n = world.specs.count
        steps = len(rec["status"])
        toward_speed = end.toward_speed
        return EpisodeHistory(
            scenario=sc.name, family=sc.family, episode_seed=int(self.episode_seed),
            planner=self.stack.planner_name, control_period=ep.control_period,
            substeps=ep.substeps, time_limit=world.time_limit,
            robot_radius=sc.robot.radius, max_speed=sc.robot.max_speed, max_accel=sc.robot.max_accel,
            start=world.route.start, goal=world.route.goal, goal_tolerance=ep.goal_tolerance,
            shortest_path_m=world.shortest_path_m,
            times=np.array(rec["times"]), robot_positions=np.array(rec["rpos"]).reshape(-1, 2),
            robot_velocities=np.array(rec["rvel"]).reshape(-1, 2), robot_headings=np.array(rec["rhead"]),
            participant_radii=world.specs.radii.copy(), participant_pref_speeds=world.specs.pref_speeds.copy(),
            participant_classes=world.specs.classes, participant_reactive=world.specs.reactive.copy(),
            participants=_trace(rec["ppos"], rec["pvel"], rec["pact"]), twin=twin_trace,
            min_clearance_per_cycle=np.array(rec["clear"], dtype=float).reshape(steps, n),
            min_static_clearance_per_cycle=np.array(rec["sclear"], dtype=float).reshape(steps),
            nominal_commands=np.array(rec["nominal"], dtype=float).reshape(steps, 3),
            executed_commands=np.array(rec["executed"], dtype=float).reshape(steps, 3),
            filter_status=list(rec["status"]), filter_slack=np.array(rec["slack"], dtype=float),
            outcome=end.outcome, collision_time=end.collision_time, collision_with=end.collision_with,
            robot_at_fault=None if toward_speed is None else toward_speed > sc.metrics.at_fault_speed,
            collision_toward_speed=toward_speed, fallbacks=dict(r.fallbacks),
            events=r.events + self.faults.occurrences,
            dropped_agents=dict(sorted(r.dropped.items())), dropped_agents_max=dict(sorted(r.dropped_max.items())),
            planner_fallback_cycles=r.planner_fallback_cycles,
            predictions=r.predictions,
            latencies={k: np.array(v) for k, v in r.lat.items()},
            filtered_commands=np.array(rec["filtered"], dtype=float).reshape(steps, 3),
            planned_trajectories=rec["plans"],
            tracker=self.stack.tracker_name, tracks=rec["tracks"], visible_ids=rec["visible"],
            plan_samples=rec["samples"] if any(x.size for x in rec["samples"]) else [],
        )
