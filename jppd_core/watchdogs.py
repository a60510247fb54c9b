"""Every watchdog and fallback of the control cycle, in one module (SAFETY.md rules 4 and 5).

The control cycle (``jppd_core.cycle.ControlCycle``) asks this module what to do; nothing here
reads ground truth or the fault injector's own state. Each firing is counted (``fallbacks`` of
the episode, ``StepResult.events``) under the kind in ``FALLBACKS``, which names its one fallback.

Watchdogs (``CycleWatchdogs``), each brakes in the cycle it fires:

- ``stale_tracks``: tracks older than ``episode.stale_timeout``.
- ``sensor_blackout``: no LiDAR scan for longer than ``episode.stale_timeout``, whatever the
  tracker reports.
- ``missed_update``: before that timeout, a cycle without a fresh scan or fresh tracks (older
  than half a control period; the scan comes every period) already brakes
  (``episode.brake_on_missed_update``, default on): the timeout bounds when braking starts, and
  one blind cycle of motion is what decided SAFETY.md figures 5 and 6. Not counted in a cycle
  that another watchdog already brakes.
- ``localization_jump``: the localization pose disagrees with the pose propagated by integrated
  odometry (``Observation.odometry``, a channel separate from ground truth) by more than
  ``Watchdogs.jump_position_m`` or ``jump_heading_rad`` (``LocalizationMonitor``); the cycle
  plans from the re-anchored pose (``on_jump="reanchor"``) or the new one (``"accept"``).
- ``non_finite_command``: whatever reaches the actuator input (after the fault hooks) is not
  finite (``actuator_guard``).

Stage fallbacks (``STAGE_FALLBACKS``), one per stage and failure kind:

- tracker: a ``ComponentFailure`` keeps the previous tracks (they age, so ``stale_tracks``
  brakes once they are too old).
- predictor: a ``ComponentFailure`` or a non-finite forecast (``non_finite_forecast``): no
  forecast this cycle.
- planner, declared failure (a ``ComponentFailure`` other than ``NonFiniteOutput``, e.g. an
  infeasible MPC: the planner says it has no plan): brake at once.
- planner, glitch (an exception, ``planner_exception``, or a non-finite command or trajectory,
  ``non_finite_output``, whether returned or raised by ``jppd_core.adapters`` as
  ``NonFiniteOutput``): ``PlannerHold``, the last valid plan's command (same world velocity)
  while that plan is at most ``episode.planner_hold`` old (counted ``planner_hold``), else
  brake. The held command goes through the safety filter like any nominal. A single glitch then
  does not make the robot dip in front of people walking behind it (SAFETY.md figure 4: fallback
  within one cycle, collision rate not above the fault-free one); two in a row brake.
- planner, its own declared fallback (``Plan.diagnostics["fallback"]``, ``planner_fallback``):
  the plan it returned is used, counted.
- safety filter: an exception (``filter_failure``) or a non-finite command
  (``non_finite_output``): brake.

The actuator itself also rejects a non-finite input (``actuator_non_finite``, counted by the
simulator loop); with ``actuator_guard`` in front of it that count stays zero.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from jppd_core.types import Command, Frame2D, LidarScan, Plan, Tracks

BRAKE = "brake"
HOLD = "hold the last valid plan's command (episode.planner_hold), else brake"

# kind counted -> its one fallback (per stage where a kind is shared by stages)
FALLBACKS: dict[str, str] = {
    "stale_tracks": BRAKE,
    "sensor_blackout": BRAKE,
    "missed_update": BRAKE,
    "localization_jump": BRAKE + " (and re-anchor or accept the pose, Watchdogs.on_jump)",
    "non_finite_command": BRAKE,
    "actuator_non_finite": "the actuator's own stop (never reached behind non_finite_command)",
    "planner_exception": HOLD,
    "planner_hold": "counted when the hold is used",
    "planner_fallback": "the planner's own declared fallback plan, counted",
    "non_finite_forecast": "no forecast this cycle",
    "filter_failure": BRAKE,
}
STAGE_FALLBACKS: dict[str, dict[str, str]] = {
    "tracker": {"ComponentFailure": "the previous tracks"},
    "predictor": {"ComponentFailure": "no forecast this cycle", "non_finite_forecast": "no forecast this cycle"},
    "planner": {"ComponentFailure": BRAKE, "NonFiniteOutput": HOLD, "non_finite_output": HOLD,
                "planner_exception": HOLD},
    "safety_filter": {"filter_failure": BRAKE, "non_finite_output": BRAKE},
}


@dataclass(frozen=True)
class Watchdogs:
    """Watchdog settings besides ``episode.stale_timeout`` (which times stale tracks and blackouts).

    The jump thresholds are per cycle: odometry noise adds about 1e-3 m and 5e-4 rad per cycle
    at the default sensor settings, a walking-speed localization update far less than 0.2 m.
    """

    jump_position_m: float = 0.2  # [m] localization vs odometry-propagated position, one cycle
    jump_heading_rad: float = 0.15  # [rad] the same for the heading
    on_jump: str = "reanchor"  # "reanchor": keep the odometry-propagated pose; "accept": the new one

    def __post_init__(self) -> None:
        if self.on_jump not in ("reanchor", "accept"):
            raise ValueError(f"on_jump must be 'reanchor' or 'accept', got {self.on_jump!r}")


def _wrap(angle: float) -> float:
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


class LocalizationMonitor:
    """Checks each cycle's localization against the pose propagated with integrated odometry.

    The reference is the pose used in the previous cycle (at t = 0: the odometry pose, which
    starts at the robot's start); the prediction adds the odometry increment since then (both
    world frame, as ``Odometry.pose`` is). A discrepancy above the thresholds is a jump. With
    ``reanchor`` the monitor keeps an additive correction so later poses stay consistent with
    odometry; with ``accept`` the new pose becomes the reference. It never reads ground truth or
    the fault injector.
    """

    def __init__(self, watchdogs: Watchdogs):
        self.watchdogs = watchdogs
        self.reset()

    def reset(self) -> None:
        self.reference: tuple[np.ndarray, float] | None = None
        self.odometry: np.ndarray | None = None
        self.correction: tuple[np.ndarray, float] | None = None

    def update(self, position: np.ndarray, heading: float, odometry_pose: np.ndarray
               ) -> tuple[np.ndarray, float, tuple[float, float] | None]:
        """(position (2,) [m], heading [rad], (position error [m], heading error [rad]) or None).

        Args:
            position, heading: this cycle's localization (world frame).
            odometry_pose: (3,) [m, m, rad] integrated odometry pose now.
        """
        odo = np.array(odometry_pose, dtype=float)
        if self.correction is not None:
            position = np.asarray(position, float) + self.correction[0]
            heading = float(heading) + self.correction[1]
        if self.reference is None or self.odometry is None:
            predicted_p, predicted_h = odo[:2], float(odo[2])
        else:
            predicted_p = self.reference[0] + (odo[:2] - self.odometry[:2])
            predicted_h = self.reference[1] + float(odo[2] - self.odometry[2])
        err_p = float(np.linalg.norm(np.asarray(position, float) - predicted_p))
        err_h = abs(_wrap(float(heading) - predicted_h))
        jump = None
        if err_p > self.watchdogs.jump_position_m or err_h > self.watchdogs.jump_heading_rad:
            jump = (err_p, err_h)
            if self.watchdogs.on_jump == "reanchor":
                old_p, old_h = self.correction if self.correction is not None else (np.zeros(2), 0.0)
                self.correction = (old_p + predicted_p - position, old_h + _wrap(predicted_h - float(heading)))
                position, heading = predicted_p.copy(), predicted_h
        self.reference = (np.array(position, dtype=float), float(heading))
        self.odometry = odo
        return position, heading, jump


@dataclass(frozen=True)
class PoseCheck:
    """The pose a cycle plans from, after the localization-jump watchdog."""

    position: np.ndarray  # (2,) [m] world frame
    heading: float  # [rad]
    jump: tuple[float, float] | None  # (position error [m], heading error [rad]) when a jump fired


@dataclass(frozen=True)
class Alarm:
    """A watchdog that fired in this cycle: its kind (``FALLBACKS``) and a short detail."""

    kind: str
    detail: str = ""


class CycleWatchdogs:
    """The watchdogs of one control loop and their state (newest scan, localization reference).

    Args:
        stale_timeout: [s] ``episode.stale_timeout``.
        control_period: [s] ``episode.control_period`` (``missed_update``: inputs older than half).
        brake_on_missed_update: ``episode.brake_on_missed_update``.
        settings: the localization-jump thresholds.
    """

    def __init__(self, stale_timeout: float, control_period: float, brake_on_missed_update: bool,
                 settings: Watchdogs | None = None):
        self.stale_timeout = stale_timeout
        self.control_period = control_period
        self.brake_on_missed_update = brake_on_missed_update
        self.settings = settings or Watchdogs()
        self.localization = LocalizationMonitor(self.settings)
        self.reset()

    def reset(self) -> None:
        self.last_scan = -math.inf  # [s] stamp of the newest scan delivered
        self.localization.reset()

    def saw_scan(self, scan: LidarScan | None) -> None:
        """Note a delivered scan (``None``: none this cycle)."""
        if scan is not None:
            self.last_scan = max(self.last_scan, float(scan.stamp))

    def check_pose(self, position: np.ndarray, heading: float, odometry_pose: np.ndarray) -> PoseCheck:
        """The localization-jump watchdog: the pose to plan from, and the jump if one fired."""
        position, heading, jump = self.localization.update(position, heading, odometry_pose)
        return PoseCheck(position, heading, jump)

    def perception(self, t: float, tracks: Tracks | None, jump: tuple[float, float] | None) -> list[Alarm]:
        """The watchdogs that brake this cycle, in their counting order; several may fire."""
        alarms = []
        if tracks is not None and t - tracks.stamp > self.stale_timeout + 1e-9:
            alarms.append(Alarm("stale_tracks", f"tracks {t - tracks.stamp:.3f} s old"))
        if t - self.last_scan > self.stale_timeout + 1e-9:
            alarms.append(Alarm("sensor_blackout", f"last scan {t - self.last_scan:.3f} s ago"))
        if jump is not None:
            alarms.append(Alarm("localization_jump", f"{jump[0]:.3f} m, {math.degrees(jump[1]):.1f} deg from odometry"))
        if not alarms and self.brake_on_missed_update:
            # no new scan or no new tracks this cycle: start braking now, not one timeout later
            age = max(t - self.last_scan, t - tracks.stamp if tracks is not None else 0.0)
            if age > 0.5 * self.control_period:
                alarms.append(Alarm("missed_update", f"newest input {age:.3f} s old"))
        return alarms

    @staticmethod
    def actuator_guard(command: Command) -> tuple[Command, Alarm | None]:
        """The last guard: nothing non-finite reaches the actuator."""
        if command.is_finite():
            return command, None
        return Command.stop(), Alarm("non_finite_command", "actuator input")


class PlannerHold:
    """The fallback of a planner glitch: the last valid plan's command, for a bounded time.

    The command is kept as a world-frame velocity, so the robot keeps its course whatever the
    planning frame of the failed cycle.

    Args:
        hold: [s] ``episode.planner_hold``: the oldest plan whose command may be re-issued.
    """

    def __init__(self, hold: float):
        self.hold = hold
        self.reset()

    def reset(self) -> None:
        # the newest plan that passed the checks: (stamp [s], world velocity (2,) [m/s], yaw rate)
        self.last_valid: tuple[float, np.ndarray, float] | None = None

    def remember(self, plan: Plan, frame: Frame2D) -> None:
        """Keep a plan that passed the checks."""
        nominal = plan.command
        v_world = frame.vectors_to_world(np.array([[nominal.vx, nominal.vy]]))[0]
        self.last_valid = (plan.stamp, v_world, nominal.yaw_rate)

    def command(self, t: float, frame: Frame2D) -> tuple[Command, float] | None:
        """(the held command in ``frame``, the stamp of its plan), or None: brake."""
        if self.last_valid is None or t - self.last_valid[0] > self.hold + 1e-9:
            return None
        v = frame.vectors_to_frame(self.last_valid[1][None])[0]
        return Command(float(v[0]), float(v[1]), self.last_valid[2]), self.last_valid[0]
