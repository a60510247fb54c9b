"""Hook implementations of the jppd_kalman plugin (entry point ``kalman = "jppd_kalman.plugin"``).

Parameters of the tracker: see ``jppd_kalman/kalman_tracker.py``. filterpy and scipy are imported
only when the tracker is built (the parameter model lives in ``jppd_kalman.params``).
"""

from __future__ import annotations

from jppd_core.hookspecs import ComponentInfo, hookimpl
from jppd_kalman.params import KalmanParams


def _kalman(params, context):
    from jppd_kalman.kalman_tracker import KalmanTracker

    return KalmanTracker.from_params(params, context)


@hookimpl
def jppd_register_trackers() -> list[ComponentInfo]:
    return [
        ComponentInfo(
            "kalman", "tracker", _kalman,
            "LiDAR clusters -> constant-velocity Kalman tracks (filterpy, Hungarian, gating).",
            KalmanParams,
        )
    ]
