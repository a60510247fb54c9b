"""The closed loop: sense -> track -> predict -> plan -> filter -> actuate -> physics.

``ClosedLoop.run(episode_seed)`` plays one episode and its counterfactual twin and returns the
recorded ``EpisodeHistory``. Every stage's output and latency is recorded; each runtime failure
has a declared fallback (brake) and a counter. No decision depends on wall-clock time.

Watchdogs (SAFETY.md rules 4 and 5), each counted in ``fallbacks`` under its name:

- ``stale_tracks``: tracks older than ``episode.stale_timeout`` -> brake.
- ``sensor_blackout``: no LiDAR scan for longer than ``episode.stale_timeout`` -> brake,
  whatever the tracker reports.
- ``missed_update``: before that timeout, a cycle without a fresh scan or fresh tracks (older
  than half a control period; the scan comes every period) already brakes
  (``episode.brake_on_missed_update``, default on): the timeout bounds when braking starts, and
  one blind cycle of motion is what decided SAFETY.md figures 5 and 6.
- ``localization_jump``: the localization pose disagrees with the pose propagated by integrated
  odometry (``Observation.odometry``, a channel separate from ground truth) by more than
  ``Watchdogs.jump_position_m`` or ``jump_heading_rad`` -> brake in that cycle and re-anchor on
  the odometry-propagated pose (``on_jump="reanchor"``) or take the new pose (``"accept"``).
- ``non_finite_output`` (planner command or trajectory, filter command) and
  ``non_finite_command`` (whatever reaches the actuator input) -> brake: no NaN or inf reaches
  the actuator, which then enforces its limits per sample.

A planner glitch (an exception or a non-finite output) is counted under its kind; its nominal
command is the last valid plan's command (same world velocity) while that plan is at most
``episode.planner_hold`` old (counted as ``planner_hold``; the safety filter checks it against
this cycle's tracks like any nominal), else braking. A single glitch then does not make the
robot dip in front of people walking behind it; two in a row brake. A declared failure
(``ComponentFailure``, e.g. an infeasible MPC) brakes at once.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from jppd_core import config, errors
from jppd_core.fault_injection import fault_hooks
from jppd_core.faults import FaultHooks
from jppd_core.history import EpisodeHistory, ParticipantTrace, PredictionRecord, TrackRecord
from jppd_core.interfaces import (
    Component,
    ComponentContext,
    FilterInput,
    Guidance,
    GuidanceContext,
    Planner,
    Predictor,
    SafetyFilter,
    Tracker,
)
from jppd_core.sim.geometry import closest_static_point
from jppd_core.sim.world import World
from jppd_core.watchdogs import LocalizationMonitor, Watchdogs
from jppd_core.streams import stream_int
from jppd_core.types import Command, FilterResult, Forecast, Observation, Plan, RobotLimits, Tracks

STAGES = ("tracker", "predictor", "planner", "guidance", "filter", "cycle")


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


def component_context(scenario: config.Scenario, extras: dict[str, Any] | None = None) -> ComponentContext:
    """The context every component of ``scenario`` is built with (control period, limits, ...)."""
    ep = scenario.episode
    return ComponentContext(
        control_period=ep.control_period, horizon_steps=ep.horizon_steps,
        history_steps=ep.history_steps, robot=robot_limits(scenario),
        rng=np.random.default_rng(0), extras=dict(extras or {}),
    )


def build_stack(
    scenario: config.Scenario,
    registry: Any,
    faults: FaultHooks | None = None,
    overrides: dict[str, config.ComponentSpec] | None = None,
    extras: dict[str, Any] | None = None,
) -> Stack:
    """Create the scenario's components through the registry (guidance first: planners get it).

    Every component receives ``extras["faults"]`` (the fault hooks: by default those of the
    scenario's ``faults`` section, ``jppd_core.fault_injection.fault_hooks``); planners and
    filters also get ``extras["guidance"]``, the scenario's guidance instance. ``extras`` adds
    run-wide settings for every component (``jppd run --trust-checkpoint``: ``trust_checkpoint``).
    """
    specs = {k: getattr(scenario.stack, k) for k in ("tracker", "predictor", "planner", "guidance", "safety_filter")}
    specs.update(overrides or {})
    hooks = faults if faults is not None else fault_hooks(scenario)
    common = {**(extras or {}), "faults": hooks}
    guidance = registry.create("guidance", specs["guidance"], component_context(scenario, common))
    shared = {**common, "guidance": guidance}
    return Stack(
        tracker=registry.create("tracker", specs["tracker"], component_context(scenario, shared)),
        predictor=registry.create("predictor", specs["predictor"], component_context(scenario, shared)),
        planner=registry.create("planner", specs["planner"], component_context(scenario, shared)),
        guidance=guidance,
        safety_filter=registry.create("safety_filter", specs["safety_filter"], component_context(scenario, shared)),
        planner_name=specs["planner"].type,
        tracker_name=specs["tracker"].type,
        faults=hooks,
    )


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
    world = World(scenario, episode_seed, mode=mode)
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


class ClosedLoop:
    """Runs episodes of one scenario with one stack.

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
        self.world: World | None = None

    def _reset_components(self, episode_seed: int) -> None:
        for kind, comp in self.stack.components().items():
            comp.reset(stream_int(episode_seed, f"component/{kind}"))
        self.faults.reset(episode_seed)

    def run(self, episode_seed: int, twin: ParticipantTrace | None = None) -> EpisodeHistory:
        """Play one episode (and its twin unless given or disabled) and return its history."""
        sc = self.scenario
        ep = sc.episode
        self._reset_components(episode_seed)
        world = World(sc, episode_seed, mode="robot")
        world.reset()
        self.world = world
        tracks: Tracks | None = None
        last_scan = -math.inf  # [s] stamp of the newest scan delivered
        # the newest plan that passed the checks: (stamp [s], world velocity (2,) [m/s], yaw rate)
        last_valid: tuple[float, np.ndarray, float] | None = None
        while world.cycle < 0:  # robot-free warm-up: the tracker builds histories
            obs = self._faulty_detections(world.observe())
            last_scan = float(obs.scan.stamp) if obs.scan is not None else last_scan
            tracks = self._track(obs, tracks)
            world.step(np.zeros(2), 0.0)
        monitor = LocalizationMonitor(self.watchdogs)

        fallbacks: dict[str, int] = {}
        events: list[dict[str, Any]] = []
        rec: dict[str, list] = {k: [] for k in (
            "times", "rpos", "rvel", "rhead", "ppos", "pvel", "pact", "clear", "sclear",
            "nominal", "filtered", "executed", "status", "slack", "plans", "tracks", "visible", "samples")}
        lat: dict[str, list[float]] = {s: [] for s in STAGES}
        predictions: list[PredictionRecord] = []
        outcome, collision_time, collision_with, toward_speed = "timeout", None, None, None
        dropped: dict[str, int] = {}
        dropped_max: dict[str, int] = {}
        planner_fallback_cycles = 0

        def count_dropped(stage: str, diagnostics: dict[str, Any] | None) -> None:
            """A stage's ``diagnostics["dropped_agents"]``: participants it left out this cycle."""
            value = (diagnostics or {}).get("dropped_agents")
            if value is None or isinstance(value, bool):
                return
            n = max(int(value), 0)
            dropped[stage] = dropped.get(stage, 0) + n
            dropped_max[stage] = max(dropped_max.get(stage, 0), n)
        previous_yaw: float | None = None

        def count(kind: str, t: float, detail: str = "") -> None:
            fallbacks[kind] = fallbacks.get(kind, 0) + 1
            events.append({"t": round(t, 6), "kind": kind, "detail": detail[:200]})

        def record_state() -> None:
            rec["times"].append(world.time)
            rec["rpos"].append(world.robot_position)
            rec["rvel"].append(world.robot_velocity)
            rec["rhead"].append(world.robot_heading)
            rec["ppos"].append(world.participant_positions())
            rec["pvel"].append(world.participant_velocities())
            rec["pact"].append(world.active.copy())

        while True:
            record_state()
            t = world.time
            if t >= world.time_limit - 1e-9:
                break
            cycle_start = time.perf_counter()
            position, heading = self.faults.on_localization(t, world.robot_position, world.robot_heading)
            # The same integrated odometry that Observation.odometry carries, read before observing
            # because the planning frame is built from the checked pose.
            position, heading, jump = monitor.update(position, heading, world.odometry_pose)
            obs = world.observe(localization=(position, heading), previous_yaw=previous_yaw)
            previous_yaw = obs.frame.yaw
            scan = self.faults.on_scan(t, obs.scan)
            if scan is not obs.scan:
                obs = Observation(obs.stamp, obs.frame, obs.robot, obs.goal, scan, obs.odometry, obs.detections, obs.static_map)
            obs = self._faulty_detections(obs)
            if obs.scan is not None:
                last_scan = max(last_scan, float(obs.scan.stamp))
            tracks = self._track(obs, tracks, count)
            lat["tracker"].append(self.stack.tracker.last_latency_s)
            forecast = self._predict(obs, tracks, count)
            lat["predictor"].append(self.stack.predictor.last_latency_s if forecast is not None else 0.0)
            self.stack.guidance.prepare(GuidanceContext(
                stamp=t, tracks=tracks, static_map=obs.static_map, robot_radius=sc.robot.radius,
                dt=ep.control_period, scan=obs.scan))
            lat["guidance"].append(self.stack.guidance.last_latency_s)
            plan, holdable = self._plan(obs, tracks, forecast, count)
            lat["planner"].append(self.stack.planner.last_latency_s)
            if plan is None or plan.diagnostics.get("fallback"):
                planner_fallback_cycles += 1
            count_dropped("planner", plan.diagnostics if plan is not None else None)
            if plan is not None:
                nominal = plan.command
                v_world = obs.frame.vectors_to_world(np.array([[nominal.vx, nominal.vy]]))[0]
                last_valid = (plan.stamp, v_world, nominal.yaw_rate)
            elif holdable and last_valid is not None and t - last_valid[0] <= ep.planner_hold + 1e-9:
                # bridge one failed cycle with the same world velocity; the filter still checks it
                v = obs.frame.vectors_to_frame(last_valid[1][None])[0]
                nominal = Command(float(v[0]), float(v[1]), last_valid[2])
                count("planner_hold", t, f"plan of {last_valid[0]:.2f} s")
            else:
                nominal = Command.stop()
            result = self._filter(obs, tracks, nominal, plan, count)
            lat["filter"].append(self.stack.safety_filter.last_latency_s)
            count_dropped("safety_filter", result.diagnostics)
            command = result.command
            # Watchdogs: stale or missing perception, or a pose that odometry contradicts, brakes
            # (SAFETY.md rule 5); each counted on its own, several may fire in one cycle.
            brake = False
            if tracks is not None and t - tracks.stamp > ep.stale_timeout + 1e-9:
                brake = True
                count("stale_tracks", t, f"tracks {t - tracks.stamp:.3f} s old")
            if t - last_scan > ep.stale_timeout + 1e-9:
                brake = True
                count("sensor_blackout", t, f"last scan {t - last_scan:.3f} s ago")
            if jump is not None:
                brake = True
                count("localization_jump", t, f"{jump[0]:.3f} m, {math.degrees(jump[1]):.1f} deg from odometry")
            if not brake and ep.brake_on_missed_update:
                # no new scan or no new tracks this cycle: start braking now, not one timeout later
                age = max(t - last_scan, t - tracks.stamp if tracks is not None else 0.0)
                if age > 0.5 * ep.control_period:
                    brake = True
                    count("missed_update", t, f"newest input {age:.3f} s old")
            if brake:
                command = Command.stop()
            command = self.faults.on_actuation(t, command)
            if not command.is_finite():  # last guard: nothing non-finite reaches the actuator
                count("non_finite_command", t, "actuator input")
                command = Command.stop()
            v_world = obs.frame.vectors_to_world(np.array([command.vx, command.vy]))
            facts = world.step(v_world, command.yaw_rate)
            lat["cycle"].append(time.perf_counter() - cycle_start)
            if facts["rejected_non_finite"]:
                count("actuator_non_finite", t)
            rec["clear"].append(facts["min_clearance"])
            rec["sclear"].append(facts["min_static_clearance"])
            rec["nominal"].append(self._world_command(obs, nominal))
            rec["filtered"].append(self._world_command(obs, command))
            rec["executed"].append(facts["executed"])
            rec["status"].append(result.status)
            rec["slack"].append(float(result.slack))
            rec["tracks"].append(TrackRecord(
                step=len(rec["status"]) - 1, stamp=float(tracks.stamp), ids=tracks.ids.copy(),
                positions=obs.frame.points_to_world(tracks.positions),
                velocities=obs.frame.vectors_to_world(tracks.velocities)))
            rec["visible"].append(obs.detections.ids.copy())
            rec["plans"].append(obs.frame.points_to_world(plan.trajectory) if plan is not None and len(plan.trajectory) else np.zeros((0, 2)))
            samples = plan.diagnostics.get("robot_samples") if plan is not None else None
            rec["samples"].append(obs.frame.points_to_world(np.asarray(samples)) if samples is not None
                                  else np.zeros((0, 0, 2)))
            futures = plan.participant_futures if plan is not None and plan.participant_futures is not None else forecast
            if self.keep_predictions and futures is not None and futures.trajectories.size:
                predictions.append(PredictionRecord(
                    step=len(rec["status"]) - 1, ids=futures.ids.copy(),
                    trajectories=obs.frame.points_to_world(futures.trajectories),
                    weights=futures.weights.copy()))
            # Termination, precedence collision > success > timeout.
            clear = facts["min_clearance"]
            if (clear.size and float(np.min(clear)) < 0.0) or facts["min_static_clearance"] < 0.0:
                outcome, collision_time = "collision", world.time
                # The velocity the robot was executing, not the one after pymunk's contact response.
                moving = np.asarray(facts["executed"][:2], dtype=float)
                if clear.size and float(np.min(clear)) < facts["min_static_clearance"]:
                    j = int(np.argmin(clear))
                    collision_with = f"participant:{j}"
                    toward = world.participant_positions()[j] - world.robot_position
                else:
                    collision_with = "static"
                    nearest = closest_static_point(world.robot_position, world.static_map)
                    toward = (nearest - world.robot_position) if nearest is not None else np.zeros(2)
                toward /= max(float(np.linalg.norm(toward)), 1e-9)
                # At fault when moving toward the participant, wall or prop it touches (EVALUATION.md).
                toward_speed = float(moving @ toward)
                record_state()
                break
            if np.linalg.norm(world.robot_position - world.route.goal) <= ep.goal_tolerance:
                outcome = "success"
                record_state()
                break

        # Recorded people cannot react, so a robot-free twin would replay them unchanged and the
        # participant-side metrics would read zero; without a twin they are reported n/a (None).
        recorded = sc.participants.recorded is not None
        twin_trace = None if recorded else twin
        if twin_trace is None and self.compute_twin and not recorded:
            # Only as far as the episode went: the metrics read the twin at the episode's states
            # alone, and the twin does not depend on the robot, so this is the full twin's prefix.
            twin_trace = simulate_participants(sc, episode_seed, mode="twin", until=world.time)
        n = world.specs.count
        steps = len(rec["status"])
        return EpisodeHistory(
            scenario=sc.name, family=sc.family, episode_seed=int(episode_seed),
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
            outcome=outcome, collision_time=collision_time, collision_with=collision_with,
            robot_at_fault=None if toward_speed is None else toward_speed > sc.metrics.at_fault_speed,
            collision_toward_speed=toward_speed, fallbacks=fallbacks, events=events + self.faults.occurrences,
            dropped_agents=dict(sorted(dropped.items())), dropped_agents_max=dict(sorted(dropped_max.items())),
            planner_fallback_cycles=planner_fallback_cycles,
            predictions=predictions,
            latencies={k: np.array(v) for k, v in lat.items()},
            filtered_commands=np.array(rec["filtered"], dtype=float).reshape(steps, 3),
            planned_trajectories=rec["plans"],
            tracker=self.stack.tracker_name, tracks=rec["tracks"], visible_ids=rec["visible"],
            plan_samples=rec["samples"] if any(x.size for x in rec["samples"]) else [],
        )

    @staticmethod
    def _world_command(obs: Observation, command: Command) -> np.ndarray:
        """(3,) a planning-frame command as world-frame (vx, vy, yaw rate); NaN stays NaN."""
        v = obs.frame.vectors_to_world(np.array([command.vx, command.vy]))
        return np.array([v[0], v[1], command.yaw_rate])

    # ------------------------------------------------------------------ stages with fallbacks
    def _faulty_detections(self, obs: Observation) -> Observation:
        """``obs`` with the detections the fault hooks let through (a blackout: the old ones)."""
        det = self.faults.on_detections(obs.stamp, obs.detections)
        if det is obs.detections:
            return obs
        return Observation(obs.stamp, obs.frame, obs.robot, obs.goal, obs.scan, obs.odometry, det, obs.static_map)

    def _track(self, obs: Observation, previous: Tracks | None, count=None) -> Tracks:
        try:
            tracks = self.stack.tracker.update(obs)
        except errors.ComponentFailure as exc:
            if count:
                count(exc.kind, obs.stamp, str(exc))
            return previous if previous is not None else Tracks.empty(obs.stamp, self.scenario.episode.history_steps, self.scenario.episode.control_period)
        return self.faults.on_tracks(obs.stamp, tracks)

    def _predict(self, obs: Observation, tracks: Tracks, count) -> Forecast | None:
        planner = self.stack.planner
        if planner.predicts_jointly or not planner.uses_predictions:
            return None
        try:
            forecast = self.stack.predictor.predict(tracks, obs)
        except errors.ComponentFailure as exc:
            count(exc.kind, obs.stamp, str(exc))
            return None
        if not np.all(np.isfinite(forecast.trajectories)):
            count("non_finite_forecast", obs.stamp)
            return None
        return forecast

    def _plan(self, obs: Observation, tracks: Tracks, forecast: Forecast | None,
              count) -> tuple[Plan | None, bool]:
        """(plan or None, whether a failure may be bridged by ``planner_hold``).

        A declared failure (``ComponentFailure``: the planner says it has no plan, e.g. an
        infeasible MPC) brakes at once; an exception or a non-finite output is a glitch that one
        held cycle may bridge.
        """
        try:
            plan = self.stack.planner.plan(obs, tracks, forecast)
        except errors.ComponentFailure as exc:
            count(exc.kind, obs.stamp, str(exc))
            return None, False
        except Exception as exc:  # a plugin bug must not take the robot down: brake and count
            count("planner_exception", obs.stamp, f"{type(exc).__name__}: {exc}")
            return None, True
        plan = self.faults.on_plan(obs.stamp, plan)
        if not plan.command.is_finite():
            count("non_finite_output", obs.stamp, "planner command")
            return None, True
        if not np.all(np.isfinite(plan.trajectory)):  # the filter reads the plan too
            count("non_finite_output", obs.stamp, "planner trajectory")
            return None, True
        if plan.diagnostics.get("fallback"):  # the planner's own declared fallback (types.Plan)
            count("planner_fallback", obs.stamp, str(plan.diagnostics["fallback"]))
        return plan, False

    def _filter(self, obs: Observation, tracks: Tracks, nominal: Command, plan: Plan | None, count) -> FilterResult:
        try:
            result = self.stack.safety_filter.filter(FilterInput(obs, tracks, nominal, plan))
        except Exception as exc:
            count("filter_failure", obs.stamp, f"{type(exc).__name__}: {exc}")
            return FilterResult(obs.stamp, Command.stop(), nominal, "brake")
        if not result.command.is_finite():
            count("non_finite_output", obs.stamp, "filter command")
            return FilterResult(obs.stamp, Command.stop(), nominal, "brake")
        return result
