"""Watchdog settings and the localization-jump monitor of the closed loop (SAFETY.md rule 5).

A jump is found from integrated odometry (``Observation.odometry``), a channel separate from
ground truth, never from the fault injector's own state.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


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
