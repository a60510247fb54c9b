"""The deployment runtime: ``jppd_core.cycle.ControlCycle`` at its control rate against a transport.

One cycle per scan, with a deadline (the budget is ``episode.control_period``):

1. Wait for the next scan: in ``realtime`` mode until one control period plus half a period after
   the previous cycle (none by then: the cycle runs without a scan, and the cycle's own
   ``missed_update`` / ``sensor_blackout`` watchdogs brake); in ``lockstep`` mode until it
   comes (the robot side waits for each command: CI, replay-like runs).
2. The observation (``messages.ObservationBuilder``); odometry missing or older than
   ``episode.stale_timeout`` (``odometry_timeout``), or no goal yet: brake, counted.
3. ``ControlCycle.step`` in a worker thread; the runtime waits for it until the deadline and no
   longer. Late: the overrun is counted with its stage (the stage whose cumulative time
   crossed the budget) and the last filtered command is re-sent once (``deadline_hold``), then
   the runtime brakes (``deadline_brake``) until a step finishes in time; a late step's
   command is never sent. Two overruns in a row therefore brake (issue 23 / SAFETY.md rule 5).
   In ``lockstep`` mode the step is awaited (overruns still counted, nothing held).
4. Publish the body-frame Twist, the heartbeat counter (one per command), the plan and the
   predicted futures; log the cycle (``mcap_log``), flushed per cycle.

Runtime-level kinds counted besides the cycle's ``FALLBACKS`` (``RUNTIME_FALLBACKS``).
"""

from __future__ import annotations

import math
import signal
import threading
import time
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from jppd_core.cycle import STAGES, ControlCycle, StepResult
from jppd_core.deploy.messages import ObservationBuilder, PoseMsg, SensorFrame, TwistMsg, body_twist
from jppd_core.types import Command, Frame2D

RUNTIME_FALLBACKS: dict[str, str] = {
    "deadline_overrun": "counted with its stage; the step's command is not sent",
    "deadline_hold": "the last filtered command re-sent once",
    "deadline_brake": "brake (a second missed deadline in a row, or nothing to hold)",
    "odometry_timeout": "brake (odometry older than episode.stale_timeout)",
    "no_odometry": "brake (no odometry yet)",
    "no_goal": "brake (no goal yet)",
    "frame_mismatch": "the message is dropped (its frame id is not the configured one)",
}


class Transport(Protocol):
    """Where a deployment's messages come from and its commands go."""

    lockstep: bool

    def receive(self, timeout_s: float) -> SensorFrame | None:
        """The newest message of each topic that arrived, waiting at most ``timeout_s`` for a scan."""

    def send(self, twist: TwistMsg, heartbeat: int, result: StepResult | None) -> None:
        """Publish the command, its heartbeat, and the step's plan and futures (when given)."""

    def finished(self) -> str | None:
        """The robot side's end (the simulator's outcome, or "closed"), else None."""

    def close(self) -> None: ...


@dataclass
class Tick:
    """One command the runtime published."""

    heartbeat: int
    wall: float  # [s] time.time() when sent
    stamp: float  # [s] the cycle's stamp (robot clock)
    twist: TwistMsg
    source: str  # "cycle" | "warm_up" | "deadline_hold" | "deadline_brake" | an input kind
    step: StepResult | None = None
    overrun_stage: str | None = None
    cycle_s: float | None = None  # [s] the step's wall time when one ran
    started: bool = False  # a step was started on this tick's inputs (sent, or late and not sent)
    new_scan: bool = False  # this tick's inputs had a new scan


@dataclass
class Report:
    ticks: list[Tick] = field(default_factory=list)
    counts: dict[str, int] = field(default_factory=dict)
    overruns: dict[str, int] = field(default_factory=dict)  # stage -> count
    outcome: str | None = None
    steps: int = 0
    late: list[tuple[float, float]] = field(default_factory=list)  # (cycle_s, planner_s) of steps never sent

    def count(self, kind: str) -> None:
        self.counts[kind] = self.counts.get(kind, 0) + 1


def overrun_stage(result: StepResult, budget: float) -> str:
    """The stage whose cumulative time crossed ``budget`` ("cycle": none did, the overhead did)."""
    total = 0.0
    for stage in STAGES[:-1]:
        total += float(getattr(result.latencies, stage) or 0.0)
        if total > budget:
            return stage
    return "cycle"


class Runtime:
    """Runs ``cycle`` against ``transport`` until the robot side ends, ``max_cycles``, or SIGINT.

    Args:
        cycle: the control cycle (reset here with ``seed``).
        builder: the observation builder (map, kinematics, tolerances).
        transport: the robot side.
        period: [s] the control period (the deadline budget).
        history_steps: cycles of tracker-only warm-up before the first command.
        goal: a fixed goal (map frame) instead of the goal topic.
        log: an ``mcap_log.McapLog`` (or None).
    """

    def __init__(self, cycle: ControlCycle, builder: ObservationBuilder, transport: Transport, period: float,
                 history_steps: int, seed: int, goal: tuple[float, float] | None = None, log: Any = None,
                 map_frame: str = "map", odom_frame: str = "odom", scan_frame: str = "base_link",
                 input_timeout_s: float = 30.0):
        self.cycle, self.builder, self.transport = cycle, builder, transport
        self.period, self.history_steps, self.seed = period, history_steps, seed
        self.fixed_goal = goal
        self.log = log
        self.frames = (map_frame, odom_frame, scan_frame)
        self.input_timeout_s = input_timeout_s
        self.report = Report()
        self._stop = threading.Event()
        self._executor = ThreadPoolExecutor(max_workers=1, thread_name_prefix="jppd-cycle")

    def stop(self) -> None:
        self._stop.set()

    def _checked(self, frame: SensorFrame) -> SensorFrame:
        """Drop messages whose frame id is not the configured one (counted)."""
        mp, od, sc = self.frames
        scan, odom, pose, goal = frame.scan, frame.odom, frame.pose, frame.goal
        if scan is not None and scan.frame_id != sc:
            scan = None
            self.report.count("frame_mismatch")
        if odom is not None and odom.frame_id != od:
            odom = None
            self.report.count("frame_mismatch")
        if pose is not None and pose.frame_id != mp:
            pose = None
            self.report.count("frame_mismatch")
        if goal is not None and goal.frame_id != mp:
            goal = None
            self.report.count("frame_mismatch")
        return SensorFrame(scan, odom, pose, goal, frame.seq)

    def run(self, max_cycles: int | None = None, install_sigint: bool = True) -> Report:
        rep, tr = self.report, self.transport
        self.cycle.reset(self.seed)
        self.builder.reset()
        if self.fixed_goal is not None:
            self.builder.goal = PoseMsg.of(0.0, self.frames[0], self.fixed_goal[0], self.fixed_goal[1], 0.0)
        previous = None
        if install_sigint and threading.current_thread() is threading.main_thread():
            previous = signal.signal(signal.SIGINT, lambda *_: self.stop())
            signal.signal(signal.SIGTERM, lambda *_: self.stop())
        heartbeat = 0
        warm = 0
        t_prev: float | None = None
        wall_prev: float | None = None
        last_sent: TwistMsg | None = None  # the last command a step sent in time
        missed = 0  # deadlines missed in a row
        pending: tuple[Future, float, float] | None = None  # (future, deadline start, stamp)
        last_input = time.monotonic()
        try:
            while not self._stop.is_set():
                if tr.finished() is not None or (max_cycles is not None and rep.steps >= max_cycles):
                    break
                now = time.monotonic()
                if wall_prev is None:  # the robot side may still be starting
                    wait = max(self.input_timeout_s, 60.0)
                elif tr.lockstep:
                    wait = self.input_timeout_s
                else:
                    wait = max(0.0, wall_prev + 1.5 * self.period - now)
                frame = tr.receive(wait)
                if self._stop.is_set():
                    break
                start = time.monotonic()
                if frame is not None:
                    last_input = start
                if (frame is None and (tr.lockstep or wall_prev is None)) or (
                        wall_prev is not None and start - last_input > self.input_timeout_s):
                    if tr.finished() is None:
                        rep.outcome = "input_timeout"
                    break
                new_scan = self.builder.update(self._checked(frame)) if frame is not None else None
                if new_scan is not None:
                    t = new_scan.stamp
                elif t_prev is not None:
                    t = t_prev + self.period * max(1, round((start - (wall_prev or start)) / self.period))
                else:
                    continue  # nothing to anchor the clock yet
                if frame is not None and frame.scan is None and t_prev is not None and frame.odom is not None \
                        and frame.odom.stamp > t_prev and tr.lockstep:
                    t = frame.odom.stamp  # lockstep, scan dropped: the robot side's cycle stamp
                t_prev, wall_prev = t, start
                # warm-up: tracker only, zero command (the robot side ignores it)
                if warm < self.history_steps and self.builder.odom is not None and self.builder.goal is not None:
                    warm += 1
                    if new_scan is not None:
                        pos, heading = self.builder.localization()
                        self.cycle.warm_up(self.builder.build(t, new_scan, pos, heading))
                    heartbeat += 1
                    self._send(Tick(heartbeat, time.time(), t, TwistMsg.stop(), "warm_up",
                                    new_scan=new_scan is not None))
                    continue
                why = self.builder.missing(t)
                if why is not None:
                    rep.count(why)
                    heartbeat += 1
                    self._send(Tick(heartbeat, time.time(), t, TwistMsg.stop(), why))
                    last_sent = None
                    continue
                # a step still running from an earlier cycle: this cycle has nothing new to send
                if pending is not None and not pending[0].done():
                    missed += 1
                    heartbeat += 1
                    twist, source = self._fallback(last_sent, missed)
                    rep.count(source)
                    self._send(Tick(heartbeat, time.time(), t, twist, source))
                    last_sent = twist if source == "deadline_hold" else None
                    continue
                if pending is not None:  # finished late: log it, never send it
                    self._late(pending)
                    pending = None
                pos, heading = self.builder.localization()
                pose = self.cycle.check_pose(pos, heading, self.builder.odometry_pose())
                obs = self.builder.build(t, new_scan, pose.position, pose.heading)
                future = self._executor.submit(self._timed_step, obs, pose)
                deadline = start + self.period
                heartbeat += 1
                if tr.lockstep:
                    result, cycle_s = future.result()
                    late = cycle_s > self.period
                else:
                    try:
                        result, cycle_s = future.result(timeout=max(0.0, deadline - time.monotonic()))
                        late = False
                    except TimeoutError:
                        late = True
                if late and not tr.lockstep:
                    missed += 1
                    pending = (future, start, t)
                    twist, source = self._fallback(last_sent, missed)
                    rep.count(source)
                    self._send(Tick(heartbeat, time.time(), t, twist, source, started=True,
                                    new_scan=new_scan is not None))
                    last_sent = twist if source == "deadline_hold" else None
                    continue
                rep.steps += 1
                stage = None
                if late:  # lockstep: counted, sent all the same
                    stage = overrun_stage(result, self.period)
                    rep.count("deadline_overrun")
                    rep.overruns[stage] = rep.overruns.get(stage, 0) + 1
                missed = 0
                twist = body_twist(result.command, result.observation.frame, pose.heading)
                self._send(Tick(heartbeat, time.time(), t, twist, "cycle", result, stage, cycle_s, started=True,
                                new_scan=new_scan is not None))
                last_sent = twist
                if not tr.lockstep:  # keep the rate: the next scan is awaited from here on anyway
                    pass
        finally:
            if pending is not None:  # a step still late at the end: counted and logged like the others
                try:
                    pending[0].result(timeout=5.0)
                    self._late(pending)
                except Exception:
                    pass
            self._executor.shutdown(wait=True, cancel_futures=True)
            if previous is not None:
                signal.signal(signal.SIGINT, previous)
            rep.outcome = tr.finished() or rep.outcome or ("interrupted" if self._stop.is_set() else "stopped")
            if self.log is not None:
                self.log.close(rep)
        return rep

    def _timed_step(self, obs, pose) -> tuple[StepResult, float]:
        t0 = time.perf_counter()
        result = self.cycle.step(obs, pose)
        return result, time.perf_counter() - t0

    def _fallback(self, last_sent: TwistMsg | None, missed: int) -> tuple[TwistMsg, str]:
        self.report.count("deadline_overrun")
        if missed == 1 and last_sent is not None:
            return last_sent, "deadline_hold"
        return TwistMsg.stop(), "deadline_brake"

    def _late(self, pending: tuple[Future, float, float]) -> None:
        result, cycle_s = pending[0].result()
        stage = overrun_stage(result, self.period)
        self.report.overruns[stage] = self.report.overruns.get(stage, 0) + 1
        self.report.steps += 1
        self.report.late.append((cycle_s, float(result.latencies.planner or 0.0)))
        if self.log is not None:
            self.log.late_step(pending[2], result, stage, cycle_s)

    def _send(self, tick: Tick) -> None:
        self.transport.send(tick.twist, tick.heartbeat, tick.step)
        self.report.ticks.append(tick)
        if self.log is not None:
            self.log.tick(tick, self.builder)


class SimTransport:
    """The in-process simulator as the robot side (``robot_sim.RobotSim``): each ``send`` steps it."""

    def __init__(self, sim: Any, lockstep: bool = True, realtime_period: float | None = None):
        self.sim = sim
        self.lockstep = lockstep
        self.realtime_period = realtime_period
        self._next: SensorFrame | None = sim.sense()
        self._due = time.monotonic()

    def receive(self, timeout_s: float) -> SensorFrame | None:
        if self.realtime_period is not None:  # play the robot's clock: a scan every period
            delay = self._due - time.monotonic()
            if delay > timeout_s:
                time.sleep(max(timeout_s, 0.0))
                return None
            if delay > 0:
                time.sleep(delay)
        frame, self._next = self._next, None
        return frame

    def send(self, twist: TwistMsg, heartbeat: int, result: StepResult | None) -> None:
        if self.sim.outcome is not None:
            return
        self.sim.actuate(twist)
        self._due += self.realtime_period or 0.0
        self._next = self.sim.sense() if self.sim.outcome is None else None

    def finished(self) -> str | None:
        return self.sim.outcome

    def close(self) -> None:
        pass


def world_command(result: StepResult) -> np.ndarray:
    """(3,) the step's command as world-frame (vx, vy, yaw rate)."""
    frame: Frame2D = result.observation.frame
    c: Command = result.command
    v = frame.vectors_to_world(np.array([c.vx, c.vy]))
    return np.array([v[0], v[1], c.yaw_rate])


def latency_summary(values: list[float]) -> dict[str, float]:
    a = np.asarray([v for v in values if v is not None and math.isfinite(v)], float)
    if not a.size:
        return {}
    return {"n": int(a.size), "median_ms": float(np.median(a) * 1e3), "p95_ms": float(np.percentile(a, 95) * 1e3),
            "max_ms": float(a.max() * 1e3)}
