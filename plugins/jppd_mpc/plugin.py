"""Hook implementations of the jppd_mpc plugin (entry point ``mpc = "jppd_mpc.plugin"``).

Parameters of each planner: see its module's docstring and ``docs/plugins.md``.
"""

from __future__ import annotations

from jppd_core.hookspecs import ComponentInfo, hookimpl
from jppd_mpc.mpc_cv import MpcCvParams, MpcCvPlanner
from jppd_mpc.sicnav import SicnavParams, SicnavPlanner


@hookimpl
def jppd_register_planners() -> list[ComponentInfo]:
    return [
        ComponentInfo(
            "mpc_cv", "planner", MpcCvPlanner.from_params,
            "CasADi/ipopt nonlinear MPC with forecast participants as soft clearance constraints.",
            MpcCvParams,
        ),
        ComponentInfo(
            "sicnav", "planner", SicnavPlanner.from_params,
            "SICNav-like bilevel MPC: participants' ORCA responses to the robot's plan as KKT conditions.",
            SicnavParams,
        ),
    ]
