"""Hook implementations of the jppd_kalman plugin (entry point ``kalman = "jppd_kalman.plugin"``).

Parameters of the tracker: see ``jppd_kalman/kalman_tracker.py``.
"""

from __future__ import annotations

from jppd_core.hookspecs import ComponentInfo, hookimpl
from jppd_kalman.kalman_tracker import KalmanParams, KalmanTracker


@hookimpl
def jppd_register_trackers() -> list[ComponentInfo]:
    return [
        ComponentInfo(
            "kalman", "tracker", KalmanTracker.from_params,
            "LiDAR clusters -> constant-velocity Kalman tracks (filterpy, Hungarian, gating).",
            KalmanParams,
        )
    ]
