"""The one control cycle: an ``Observation`` in, the command for the actuator out.

    track -> predict -> guidance -> plan -> filter -> watchdogs -> actuator guard

``ControlCycle.step(observation)`` runs it once and returns a typed ``StepResult``; it knows
nothing of where the observation came from or where the command goes. The simulator's closed
loop (``jppd_core.loop.ClosedLoop``: ``jppd run``, ``jppd bench``, the examples, the data
generator) senses from the pymunk world, calls it and actuates the world; a deployment runtime
feeds it observations from a transport and sends ``StepResult.command`` to the robot. Every
check and fallback it applies lives in ``jppd_core.watchdogs``; each firing is one
``CycleEvent`` in ``StepResult.events``. No decision depends on wall-clock time.

One cycle, in order (the order is part of the contract: fault hooks draw from their own streams):

1. ``watchdogs.saw_scan``: the newest scan stamp (``sensor_blackout``, ``missed_update``).
2. Tracker -> ``Tracks``; fault hook ``on_tracks``. Failure: the previous tracks.
3. Predictor -> ``Forecast`` (skipped when the planner predicts jointly or uses no
   predictions). Failure or non-finite: none.
4. Guidance: ``begin_cycle`` only. The cycle does not prepare or evaluate it: the planner that
   uses it does, inside its ``plan`` call (``interfaces.Planner.uses_guidance``); the
   ``guidance`` latency is the time the planner spent in it (``Guidance.cycle_latency_s``, a
   part of the planner's latency; 0 for planners that use none).
5. Planner -> ``Plan``; fault hook ``on_plan``; checks: finite command and trajectory. A declared
   failure brakes; a glitch holds the last valid plan's command (``PlannerHold``), else brakes;
   the planner's own declared fallback (``Plan.declared_fallback()``) is counted.
6. Safety filter -> ``FilterResult`` (exception or non-finite command: brake).
7. Watchdogs (stale tracks, blackout, localization jump, missed update): brake.
8. Fault hook ``on_actuation``, then the actuator guard (``non_finite_command``: brake).

Before a cycle, the caller checks the localization pose (``check_pose``, the
localization-jump watchdog) and builds the observation's planning frame from the pose it
returns; before the robot moves, ``warm_up`` lets the tracker build histories.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from jppd_core import errors
from jppd_core.faults import FaultHooks
from jppd_core.interfaces import FilterInput
from jppd_core.streams import stream_int
from jppd_core.types import Command, FilterResult, FilterStatus, Forecast, Observation, Plan, Tracks
from jppd_core.watchdogs import Alarm, CycleWatchdogs, PlannerHold, PoseCheck, Watchdogs

if TYPE_CHECKING:
    from jppd_core import config
    from jppd_core.loop import Stack

__all__ = ["STAGES", "ControlCycle", "CycleEvent", "FilterStatus", "StageLatencies", "StepResult"]

STAGES = ("tracker", "predictor", "planner", "guidance", "filter", "cycle")


@dataclass(frozen=True)
class CycleEvent:
    """One counted watchdog or fallback firing (kinds: ``jppd_core.watchdogs.FALLBACKS``)."""

    t: float  # [s] the cycle's stamp, rounded to 1e-6
    kind: str
    detail: str = ""  # at most 200 characters

    @classmethod
    def at(cls, t: float, kind: str, detail: str = "") -> CycleEvent:
        return cls(round(t, 6), kind, detail[:200])

    def as_dict(self) -> dict[str, Any]:
        """As ``EpisodeHistory.events`` stores it."""
        return {"t": self.t, "kind": self.kind, "detail": self.detail}


@dataclass(frozen=True)
class StageLatencies:
    """[s] wall-clock time of each stage in one cycle (the components' own ``last_latency_s``).

    ``cycle`` is the whole step as the caller timed it (the simulator: sensing, the control
    cycle and physics); None where no one timed it.
    """

    tracker: float
    predictor: float  # 0 when no forecast was made
    guidance: float  # time the planner spent in the guidance (within ``planner``); 0 when it uses none
    planner: float
    filter: float
    cycle: float | None = None

    def as_dict(self) -> dict[str, float | None]:
        return {s: getattr(self, s) for s in STAGES}


@dataclass(frozen=True)
class StepResult:
    """What one control cycle decided, and why (planning frame unless said otherwise).

    ``executed``, ``outcome`` and ``done`` are the plant's: set by the simulator's
    ``ClosedLoop.step``, None / False from ``ControlCycle.step`` alone.
    """

    stamp: float  # [s]
    observation: Observation
    tracks: Tracks
    forecast: Forecast | None  # the predictor's (None: skipped, failed or non-finite)
    plan: Plan | None  # the plan that passed the checks (None: the planner failed this cycle)
    nominal: Command  # what the filter was given: the plan's command, the held one, or stop
    filter: FilterResult  # the filter's decision (its brake when it failed)
    command: Command  # what goes to the actuator: the filter's, or stop when a watchdog fired
    braked_by: tuple[str, ...]  # the watchdogs that replaced the filter's command by a stop
    events: tuple[CycleEvent, ...]  # every watchdog and fallback counted, in order
    latencies: StageLatencies
    planner_fell_back: bool  # no plan, or the planner's own declared fallback
    dropped: dict[str, int] = field(default_factory=dict)  # stage -> participants it left out
    executed: np.ndarray | None = None  # (3,) world-frame (vx, vy, yaw rate) the actuator executed
    outcome: str | None = None  # "collision" / "success" / "timeout" once the episode ended
    done: bool = False

    @property
    def status(self) -> FilterStatus:
        return self.filter.status

    @property
    def futures(self) -> Forecast | None:
        """The participants' futures this cycle planned against: the planner's joint ones, else
        the predictor's forecast."""
        if self.plan is not None and self.plan.participant_futures is not None:
            return self.plan.participant_futures
        return self.forecast

    @property
    def robot_samples(self) -> np.ndarray | None:
        """(M, K, 2) the robot futures the planner sampled (``Plan.sampled_robot_paths()``)."""
        return self.plan.sampled_robot_paths() if self.plan is not None else None


def _dropped(diagnostics: dict[str, Any] | None) -> int | None:
    """A stage's ``diagnostics["dropped_agents"]``: participants it left out this cycle."""
    value = (diagnostics or {}).get("dropped_agents")
    if value is None or isinstance(value, bool):
        return None
    return max(int(value), 0)


class ControlCycle:
    """The control cycle of one stack, with its watchdogs and fallbacks and their state.

    Args:
        scenario: the validated scenario (control period, timeouts, robot radius).
        stack: the components (``jppd_core.loop.build_stack``).
        faults: fault injection hooks (default: the stack's, which its components were given);
            this cycle calls ``on_tracks``, ``on_plan`` and ``on_actuation``, the sensing side
            the others.
        watchdogs: thresholds of the localization-jump watchdog (default ``Watchdogs()``).
    """

    def __init__(self, scenario: config.Scenario, stack: Stack, faults: FaultHooks | None = None,
                 watchdogs: Watchdogs | None = None):
        ep = scenario.episode
        self.scenario = scenario
        self.stack = stack
        self.faults = faults if faults is not None else stack.faults
        self.watchdogs = CycleWatchdogs(ep.stale_timeout, ep.control_period, ep.brake_on_missed_update, watchdogs)
        self.hold = PlannerHold(ep.planner_hold)
        self.tracks: Tracks | None = None

    def reset(self, seed: int) -> None:
        """Reset every component (stream ``component/<kind>`` of ``seed``), the fault hooks and
        the watchdog and fallback state, for a new episode."""
        for kind, comp in self.stack.components().items():
            comp.reset(stream_int(seed, f"component/{kind}"))
        self.faults.reset(seed)
        self.watchdogs.reset()
        self.hold.reset()
        self.tracks = None

    def warm_up(self, observation: Observation) -> Tracks:
        """Before the robot moves: only the tracker runs (its failures uncounted), to build histories."""
        self.watchdogs.saw_scan(observation.scan)
        self.tracks = self._track(observation, None)
        return self.tracks

    def check_pose(self, position: np.ndarray, heading: float, odometry_pose: np.ndarray) -> PoseCheck:
        """The localization-jump watchdog; build the cycle's planning frame from the pose it returns.

        Args:
            position, heading: this cycle's localization (world frame) [m], [rad].
            odometry_pose: (3,) [m, m, rad] integrated odometry pose now.
        """
        return self.watchdogs.check_pose(position, heading, odometry_pose)

    def step(self, observation: Observation, pose: PoseCheck | None = None) -> StepResult:
        """One control cycle on ``observation``; ``pose``: this cycle's ``check_pose`` (its jump brakes)."""
        obs, t, stack = observation, observation.stamp, self.stack
        events: list[CycleEvent] = []
        self.watchdogs.saw_scan(obs.scan)
        tracks = self.tracks = self._track(obs, events)
        t_tracker = stack.tracker.last_latency_s
        forecast = self._predict(obs, tracks, events)
        t_predictor = stack.predictor.last_latency_s if forecast is not None else 0.0
        stack.guidance.begin_cycle()  # the planner that uses it evaluates it (module docstring, step 4)
        plan, holdable = self._plan(obs, tracks, forecast, events)
        t_planner = stack.planner.last_latency_s
        t_guidance = stack.guidance.cycle_latency_s
        fell_back = plan is None or plan.declared_fallback() is not None
        dropped = {}
        n = _dropped(plan.diagnostics if plan is not None else None)
        if n is not None:
            dropped["planner"] = n
        held = self.hold.command(t, obs.frame) if plan is None and holdable else None
        if plan is not None:
            nominal = plan.command
            self.hold.remember(plan, obs.frame)
        elif held is not None:  # bridge one failed cycle with the same world velocity; the filter checks it
            nominal = held[0]
            events.append(CycleEvent.at(t, "planner_hold", f"plan of {held[1]:.2f} s"))
        else:
            nominal = Command.stop()
        result = self._filter(obs, tracks, nominal, plan, events)
        t_filter = stack.safety_filter.last_latency_s
        n = _dropped(result.diagnostics)
        if n is not None:
            dropped["safety_filter"] = n
        command = result.command
        # Watchdogs: stale or missing perception, or a pose that odometry contradicts, brakes
        # (SAFETY.md rule 5); each counted on its own, several may fire in one cycle.
        alarms = self.watchdogs.perception(t, tracks, pose.jump if pose is not None else None)
        events.extend(CycleEvent.at(t, a.kind, a.detail) for a in alarms)
        if alarms:
            command = Command.stop()
        command = self.faults.on_actuation(t, command)
        command, guard = self.watchdogs.actuator_guard(command)
        if guard is not None:
            events.append(CycleEvent.at(t, guard.kind, guard.detail))
        return StepResult(
            stamp=t, observation=obs, tracks=tracks, forecast=forecast, plan=plan, nominal=nominal,
            filter=result, command=command, braked_by=tuple(a.kind for a in alarms), events=tuple(events),
            latencies=StageLatencies(t_tracker, t_predictor, t_guidance, t_planner, t_filter),
            planner_fell_back=fell_back, dropped=dropped)

    # ------------------------------------------------------------------ stages with fallbacks
    def _track(self, obs: Observation, events: list[CycleEvent] | None) -> Tracks:
        try:
            tracks = self.stack.tracker.update(obs)
        except errors.ComponentFailure as exc:  # fallback: the previous tracks (they age)
            if events is not None:
                events.append(CycleEvent.at(obs.stamp, exc.kind, str(exc)))
            if self.tracks is not None:
                return self.tracks
            ep = self.scenario.episode
            return Tracks.empty(obs.stamp, ep.history_steps, ep.control_period)
        return self.faults.on_tracks(obs.stamp, tracks)

    def _predict(self, obs: Observation, tracks: Tracks, events: list[CycleEvent]) -> Forecast | None:
        planner = self.stack.planner
        if planner.predicts_jointly or not planner.uses_predictions:
            return None
        try:
            forecast = self.stack.predictor.predict(tracks, obs)
        except errors.ComponentFailure as exc:
            events.append(CycleEvent.at(obs.stamp, exc.kind, str(exc)))
            return None
        if not np.all(np.isfinite(forecast.trajectories)):
            events.append(CycleEvent.at(obs.stamp, "non_finite_forecast"))
            return None
        return forecast

    def _plan(self, obs: Observation, tracks: Tracks, forecast: Forecast | None,
              events: list[CycleEvent]) -> tuple[Plan | None, bool]:
        """(plan or None, whether the failure is a glitch that ``PlannerHold`` may bridge).

        A declared failure (``ComponentFailure``: the planner says it has no plan, e.g. an
        infeasible MPC) brakes at once; an exception or a non-finite output, returned or raised
        (``NonFiniteOutput``, e.g. by ``jppd_core.adapters``), is a glitch.
        """
        try:
            plan = self.stack.planner.plan(obs, tracks, forecast)
        except errors.NonFiniteOutput as exc:  # the same glitch as a non-finite plan returned
            events.append(CycleEvent.at(obs.stamp, exc.kind, str(exc)))
            return None, True
        except errors.ComponentFailure as exc:
            events.append(CycleEvent.at(obs.stamp, exc.kind, str(exc)))
            return None, False
        except Exception as exc:  # a plugin bug must not take the robot down: hold or brake, counted
            events.append(CycleEvent.at(obs.stamp, "planner_exception", f"{type(exc).__name__}: {exc}"))
            return None, True
        plan = self.faults.on_plan(obs.stamp, plan)
        if not plan.command.is_finite():
            events.append(CycleEvent.at(obs.stamp, "non_finite_output", "planner command"))
            return None, True
        if not np.all(np.isfinite(plan.trajectory)):  # the filter reads the plan too
            events.append(CycleEvent.at(obs.stamp, "non_finite_output", "planner trajectory"))
            return None, True
        why = plan.declared_fallback()
        if why is not None:  # the planner's own declared fallback (types.Plan)
            events.append(CycleEvent.at(obs.stamp, "planner_fallback", why))
        return plan, False

    def _filter(self, obs: Observation, tracks: Tracks, nominal: Command, plan: Plan | None,
                events: list[CycleEvent]) -> FilterResult:
        try:
            result = self.stack.safety_filter.filter(FilterInput(obs, tracks, nominal, plan))
        except Exception as exc:
            events.append(CycleEvent.at(obs.stamp, "filter_failure", f"{type(exc).__name__}: {exc}"))
            return FilterResult(obs.stamp, Command.stop(), nominal, "brake")
        if not result.command.is_finite():
            events.append(CycleEvent.at(obs.stamp, "non_finite_output", "filter command"))
            return FilterResult(obs.stamp, Command.stop(), nominal, "brake")
        return result
