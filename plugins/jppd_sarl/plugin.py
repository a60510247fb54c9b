"""Hook implementations of the jppd_sarl plugin (entry point ``sarl = "jppd_sarl.plugin"``).

torch is imported only when the planner is built (``jppd[sarl]``); parameters: ``jppd_sarl.params``
and docs/sarl.md.
"""

from __future__ import annotations

from typing import Any

from jppd_core.hookspecs import ComponentInfo, hookimpl
from jppd_core.interfaces import ComponentContext, Planner
from jppd_sarl.params import SarlParams


def _sarl(params: dict[str, Any], context: ComponentContext) -> Planner:
    from jppd_sarl.planner import SarlPlanner

    return SarlPlanner(context, params)


@hookimpl
def jppd_register_planners() -> list[ComponentInfo]:
    return [
        ComponentInfo(
            "sarl", "planner", _sarl,
            "SARL (Chen et al. 2019): attention value network, one-step lookahead over 81 velocities.",
            SarlParams,
        ),
    ]
