"""Hook implementations of the jppd_mpc plugin (entry point ``mpc = "jppd_mpc.plugin"``).

Parameters of each planner: see its module's docstring and ``docs/plugins.md``. casadi is imported
only when a planner is built (the parameter models live in ``jppd_mpc.params``).
"""

from __future__ import annotations

from jppd_core.hookspecs import ComponentInfo, hookimpl
from jppd_mpc.params import MpcCvParams, SicnavParams


def _mpc_cv(params, context):
    from jppd_mpc.mpc_cv import MpcCvPlanner

    return MpcCvPlanner.from_params(params, context)


def _sicnav(params, context):
    from jppd_mpc.sicnav import SicnavPlanner

    return SicnavPlanner.from_params(params, context)


@hookimpl
def jppd_register_planners() -> list[ComponentInfo]:
    return [
        ComponentInfo(
            "mpc_cv", "planner", _mpc_cv,
            "CasADi/ipopt nonlinear MPC with forecast participants as soft clearance constraints.",
            MpcCvParams,
        ),
        ComponentInfo(
            "sicnav", "planner", _sicnav,
            "SICNav-like bilevel MPC: participants' ORCA responses to the robot's plan as KKT conditions.",
            SicnavParams,
        ),
    ]
