"""Fault injection points of the closed loop.

The loop calls each hook at its point in the control cycle (order: ``on_localization``,
``on_scan``, ``on_detections``, ``on_tracks``, ``on_plan``, ``on_actuation``); the default
``FaultHooks`` changes nothing. ``on_detections`` and ``on_tracks`` are also called in the
robot-free warm-up (t < 0), where no fault acts, so an injector knows the last messages before
its first window. The injector built from a scenario's ``faults`` section
(``jppd_core.fault_injection.FaultInjector``) subclasses it, draws only from its own streams
(``fault/<name>``), and records each occurrence in ``occurrences``. Components that can be
forced to fail (solvers) ask ``force_failure(component, stamp)``; the hooks object reaches them
through ``ComponentContext.faults`` (also ``extras["faults"]``, for older plugins).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from jppd_core.types import Command, Detections, LidarScan, Plan, Tracks


class FaultHooks:
    """No faults: every hook returns its input unchanged."""

    def __init__(self) -> None:
        self.occurrences: list[dict[str, Any]] = []

    def reset(self, episode_seed: int) -> None:
        """Start a new episode; draw fault schedules from ``fault/<name>`` streams here."""
        self.occurrences = []

    def record(self, t: float, kind: str, **detail: Any) -> None:
        """Record one occurrence at ``t`` [s]; ``kind`` is ``"fault/<fault kind>"``."""
        self.occurrences.append({"t": float(t), "kind": kind, **detail})

    def counts(self) -> dict[str, int]:
        """Occurrences so far in this episode, by kind."""
        out: dict[str, int] = {}
        for o in self.occurrences:
            out[o["kind"]] = out.get(o["kind"], 0) + 1
        return out

    def on_scan(self, t: float, scan: LidarScan | None) -> LidarScan | None:
        """Sensor faults: dropout, noise, blackout (None = no scan this cycle)."""
        return scan

    def on_detections(self, t: float, detections: Detections) -> Detections:
        """Detector faults: a blackout delivers no new detections (the last ones, old stamp)."""
        return detections

    def on_localization(self, t: float, position: np.ndarray, heading: float) -> tuple[np.ndarray, float]:
        """Localization faults: drift and jumps of the pose the robot believes (world frame)."""
        return position, heading

    def on_tracks(self, t: float, tracks: Tracks) -> Tracks:
        """Tracker faults: e.g. freeze (return the previous tracks with their old stamp)."""
        return tracks

    def on_plan(self, t: float, plan: Plan) -> Plan:
        """Planner output faults: e.g. non-finite commands on a share of cycles."""
        return plan

    def on_actuation(self, t: float, command: Command) -> Command:
        """Actuation faults: e.g. delay (return a command from an earlier cycle)."""
        return command

    def force_failure(self, component: str, stamp: float) -> bool:
        """Whether ``component``'s solver must fail in the cycle at ``stamp`` [s] (forced failures).

        ``component`` is the component kind (``"planner"``, ``"safety_filter"``); a component
        asks at most once per cycle, and must apply its declared fallback when told to fail.
        """
        return False
