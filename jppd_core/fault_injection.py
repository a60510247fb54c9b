"""The scenario-driven fault injector: the ``faults`` section of a scenario as ``FaultHooks``.

Every fault draws only from its own streams: its timing (the start time inside the ``at`` band)
and its direction from ``fault/<name>`` at reset, and its per-cycle draws (which beams drop, the
range noise, whether a planner output is spoiled or a solver fails) from
``fault/<name>/cycle/<k>``, a pure function of the episode seed, the fault's name and the cycle
index ``k = round(t / control_period)``. So the schedule is fixed at reset: it does not depend on
what the robot does, on which hooks were called before, or on the other faults.

What each fault does to what the stack sees (the hooks are called by ``jppd_core.loop``):

| kind | hook | effect while active |
|---|---|---|
| ``lidar_dropout`` | ``on_scan`` | each beam independently ``inf`` with probability ``rate`` |
| ``range_noise`` | ``on_scan`` | ``+ N(0, std^2)`` on finite ranges, clipped at ``range_min``; beyond ``range_max`` is ``inf`` |
| ``sensor_blackout`` | ``on_scan``, ``on_detections`` | no scan (``None``) and no new detections: the last ones before the blackout, with their old stamp |
| ``localization_drift`` | ``on_localization`` | believed pose offset ``rate x (active time so far)`` along ``direction_deg``, heading ``yaw_rate_deg x (active time)``; the offset stays after the window |
| ``localization_jump`` | ``on_localization`` | believed pose offset by ``offset`` along ``direction_deg`` and ``yaw_deg`` (a step; back at the window's end) |
| ``actuation_delay`` | ``on_actuation`` | the command of ``cycles`` cycles earlier (a stop before the first one) |
| ``tracker_freeze`` | ``on_tracks`` | the last tracks before the window, the same object with its old stamp |
| ``planner_non_finite`` | ``on_plan`` | on a share ``probability`` of cycles: command and/or trajectory NaN or +-inf |
| ``solver_failure`` | ``force_failure`` | on a share ``probability`` of cycles ``component``'s solver is told to fail |

Directions are in the world frame, drawn uniformly when ``direction_deg`` is null. Only
detections are altered by the blackout: dropout and range noise act on the LiDAR scan, which
the ``ground_truth`` tracker does not read. Each cycle in which a fault acts is recorded once in
``occurrences`` as ``{"t", "kind": "fault/<kind>", "name", ...}`` (a jump: its onset and its end).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from jppd_core import config
from jppd_core.faults import FaultHooks
from jppd_core.streams import stream
from jppd_core.types import Command, Detections, LidarScan, Plan, Tracks

_EPS = 1e-9  # [s] cycle times are multiples of the control period, up to rounding


@dataclass(frozen=True)
class Schedule:
    """One fault's draws at reset: its active windows [s] and its world-frame direction [rad]."""

    windows: tuple[tuple[float, float], ...]
    direction: float

    def active(self, t: float) -> bool:
        return any(t0 - _EPS <= t < t1 - _EPS for t0, t1 in self.windows)

    def active_time(self, t: float) -> float:
        """[s] time spent inside the windows up to ``t``."""
        return float(sum(max(0.0, min(t, t1) - t0) for t0, t1 in self.windows if t + _EPS >= t0))


def fault_hooks(scenario: config.Scenario) -> FaultHooks:
    """The hooks for ``scenario``: a ``FaultInjector`` when it lists faults, else no-op ``FaultHooks``."""
    if not scenario.faults:
        return FaultHooks()
    return FaultInjector(scenario.faults, scenario.episode.control_period)


class FaultInjector(FaultHooks):
    """Applies a scenario's faults (``config.Fault`` specs) at the loop's injection points.

    Args:
        faults: the validated fault specs (``scenario.faults``).
        control_period: [s] the loop's cycle, to turn stamps into cycle indices.
    """

    def __init__(self, faults: Sequence[Any], control_period: float):
        super().__init__()
        self.faults = tuple(faults)
        names = [f.stream_name for f in self.faults]
        if len(set(names)) != len(names):
            raise ValueError(f"fault names must be distinct, got {names}")
        self.dt = float(control_period)
        self.seed: int | None = None
        self.schedule: dict[str, Schedule] = {}
        self.reset(0)

    # ------------------------------------------------------------------------------ schedule
    def reset(self, episode_seed: int) -> None:
        """Draw every fault's windows and direction from ``fault/<name>``; forget the last episode."""
        super().reset(episode_seed)
        self.seed = int(episode_seed)
        self.schedule = {}
        for f in self.faults:
            rng = stream(self.seed, f"fault/{f.stream_name}")
            u, angle = rng.random(), rng.uniform(-math.pi, math.pi)  # both always drawn
            if f.windows:
                windows = tuple((float(a), float(b)) for a, b in f.windows)
            else:
                start = f.at[0] + u * (f.at[1] - f.at[0])
                end = math.inf if f.duration is None else start + f.duration
                windows = ((float(start), float(end)),)
            direction = getattr(f, "direction_deg", None)
            self.schedule[f.stream_name] = Schedule(windows, angle if direction is None else math.radians(direction))
        self._last_detections: Detections | None = None
        self._last_tracks: Tracks | None = None
        self._frozen: Tracks | None = None
        self._jumped: dict[str, bool] = {}
        self._sent: dict[int, Command] = {}
        self._failures: dict[tuple[str, int], bool] = {}

    def _cycle(self, t: float) -> int:
        return int(round(t / self.dt))

    def _rng(self, fault: Any, t: float) -> np.random.Generator:
        return stream(self._seed(), f"fault/{fault.stream_name}/cycle/{self._cycle(t)}")

    def _seed(self) -> int:
        if self.seed is None:
            raise RuntimeError("FaultInjector used before reset()")
        return self.seed

    def _active(self, kind: str, t: float) -> list[Any]:
        return [f for f in self.faults if f.kind == kind and self.schedule[f.stream_name].active(t)]

    def _note(self, t: float, fault: Any, **detail: Any) -> None:
        self.record(t, f"fault/{fault.kind}", name=fault.stream_name, **detail)

    # --------------------------------------------------------------------------------- hooks
    def on_localization(self, t: float, position: np.ndarray, heading: float) -> tuple[np.ndarray, float]:
        offset, yaw = np.zeros(2), 0.0
        acted = False
        for f in self.faults:
            if f.kind not in ("localization_drift", "localization_jump"):
                continue
            sch = self.schedule[f.stream_name]
            direction = np.array([math.cos(sch.direction), math.sin(sch.direction)])
            if f.kind == "localization_drift":
                elapsed = sch.active_time(t)
                if elapsed > 0.0:
                    offset = offset + f.rate * elapsed * direction
                    yaw += math.radians(f.yaw_rate_deg) * elapsed
                    acted = True
                if sch.active(t):
                    self._note(t, f, offset_m=round(f.rate * elapsed, 6))
            else:
                on = sch.active(t)
                if on != self._jumped.get(f.stream_name, False):
                    self._note(t, f, event="jump" if on else "jump_back", offset_m=f.offset, yaw_deg=f.yaw_deg)
                    self._jumped[f.stream_name] = on
                if on:
                    offset = offset + f.offset * direction
                    yaw += math.radians(f.yaw_deg)
                    acted = True
        if not acted:
            return position, heading  # the very same objects: a nominal episode is unchanged
        return np.asarray(position, dtype=float) + offset, float(heading) + yaw

    def on_scan(self, t: float, scan: LidarScan | None) -> LidarScan | None:
        blackout = self._active("sensor_blackout", t)
        for f in blackout:
            self._note(t, f)
        if blackout or scan is None:
            return None
        ranges = scan.ranges
        for f in self._active("lidar_dropout", t):
            drop = self._rng(f, t).random(ranges.shape[0]) < f.rate
            ranges = np.where(drop, np.inf, ranges)
            self._note(t, f, dropped=int(drop.sum()))
        for f in self._active("range_noise", t):
            noisy = np.maximum(ranges + f.std * self._rng(f, t).standard_normal(ranges.shape[0]), scan.range_min)
            noisy[noisy > scan.range_max] = np.inf
            ranges = np.where(np.isfinite(ranges), noisy, ranges)
            self._note(t, f)
        if ranges is scan.ranges:
            return scan
        return LidarScan(scan.stamp, scan.angles, ranges, scan.range_min, scan.range_max)

    def on_detections(self, t: float, detections: Detections) -> Detections:
        if self._active("sensor_blackout", t) and self._last_detections is not None:
            return self._last_detections  # nothing new arrives: the old message, old stamp
        self._last_detections = detections
        return detections

    def on_tracks(self, t: float, tracks: Tracks) -> Tracks:
        freeze = self._active("tracker_freeze", t)
        if not freeze:
            self._frozen = None
            self._last_tracks = tracks
            return tracks
        if self._frozen is None:
            self._frozen = self._last_tracks if self._last_tracks is not None else tracks
        for f in freeze:
            self._note(t, f, stamp=float(self._frozen.stamp))
        return self._frozen

    def on_plan(self, t: float, plan: Plan) -> Plan:
        for f in self._active("planner_non_finite", t):
            rng = self._rng(f, t)
            if rng.random() >= f.probability:
                continue
            value = f.value if f.value != "mixed" else ("nan", "inf", "-inf")[int(rng.integers(3))]
            bad = float(value)
            command = Command(bad, bad, bad) if f.target in ("command", "both") else plan.command
            trajectory = np.full_like(plan.trajectory, bad) if f.target in ("trajectory", "both") else plan.trajectory
            plan = replace(plan, trajectory=trajectory, command=command, diagnostics=dict(plan.diagnostics))
            self._note(t, f, value=value, target=f.target)
        return plan

    def on_actuation(self, t: float, command: Command) -> Command:
        k = self._cycle(t)
        self._sent[k] = command
        self._sent.pop(k - 64, None)  # delays are at most 50 cycles
        delays = self._active("actuation_delay", t)
        if not delays:
            return command
        d = max(f.cycles for f in delays)
        for f in delays:
            self._note(t, f, cycles=d)
        return self._sent.get(k - d, Command.stop())

    def force_failure(self, component: str, stamp: float) -> bool:
        fail = False
        for f in self._active("solver_failure", stamp):
            if f.component != component:
                continue
            key = (f.stream_name, self._cycle(stamp))
            if key not in self._failures:
                self._failures[key] = bool(self._rng(f, stamp).random() < f.probability)
                if self._failures[key]:
                    self._note(stamp, f, component=component)
            fail = fail or self._failures[key]
        return fail
