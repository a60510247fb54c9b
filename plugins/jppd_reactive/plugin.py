"""Hook implementations of the jppd_reactive plugin (entry point ``reactive = "jppd_reactive.plugin"``).

Two reactive baselines: ``dwa`` (dynamic window approach, Fox, Burgard and Thrun 1997) and ``vo``
(velocity obstacles, Fiorini and Shiller 1998). Parameters: see each module's docstring and
``docs/plugins.md``.
"""

from __future__ import annotations

from jppd_core.hookspecs import ComponentInfo, hookimpl
from jppd_reactive.dwa import DwaParams, DwaPlanner
from jppd_reactive.vo import VoParams, VoPlanner


@hookimpl
def jppd_register_planners() -> list[ComponentInfo]:
    return [
        ComponentInfo(
            "dwa", "planner", DwaPlanner.from_params,
            "Dynamic window approach: sampled reachable velocities, rollouts against predicted motion.",
            DwaParams,
        ),
        ComponentInfo(
            "vo", "planner", VoPlanner.from_params,
            "Velocity obstacles: admissible velocity closest to the preferred one, time-horizon cones.",
            VoParams,
        ),
    ]
