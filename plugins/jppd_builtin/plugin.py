"""Hook implementations of the built-in plugin (entry point ``builtin = "jppd_builtin.plugin"``).

Registered exactly like a third-party plugin: the registry loads this module through its entry
point and calls the hooks below. Parameters of each component: see its module's docstring and
``docs/plugins.md``.
"""

from __future__ import annotations

from jppd_builtin.constant_velocity import ConstantVelocityParams, ConstantVelocityPredictor
from jppd_builtin.ground_truth import GroundTruthParams, GroundTruthTracker
from jppd_builtin.no_guidance import NoGuidance, NoGuidanceParams
from jppd_builtin.orca_planner import OrcaParams, OrcaPlanner
from jppd_builtin.passthrough import PassthroughFilter, PassthroughParams
from jppd_builtin.straight import StraightParams, StraightPlanner
from jppd_core.hookspecs import ComponentInfo, hookimpl


@hookimpl
def jppd_register_trackers() -> list[ComponentInfo]:
    return [
        ComponentInfo(
            "ground_truth", "tracker", GroundTruthTracker.from_params,
            "Simulator detections as tracks with world-frame histories, re-expressed every cycle.",
            GroundTruthParams,
        )
    ]


@hookimpl
def jppd_register_predictors() -> list[ComponentInfo]:
    return [
        ComponentInfo(
            "constant_velocity", "predictor", ConstantVelocityPredictor.from_params,
            "Every participant keeps its velocity (one sample).",
            ConstantVelocityParams,
        )
    ]


@hookimpl
def jppd_register_planners() -> list[ComponentInfo]:
    return [
        ComponentInfo(
            "straight", "planner", StraightPlanner.from_params,
            "Straight at the goal at cruise speed, ignoring everyone; stops on the goal.",
            StraightParams,
        ),
        ComponentInfo(
            "orca", "planner", OrcaPlanner.from_params,
            "ORCA toward the goal, avoiding tracked participants and static geometry.",
            OrcaParams,
        ),
    ]


@hookimpl
def jppd_register_guidance() -> list[ComponentInfo]:
    return [
        ComponentInfo(
            "none", "guidance", NoGuidance.from_params,
            "No guidance: zero cost and zero gradient (ablation).",
            NoGuidanceParams,
        )
    ]


@hookimpl
def jppd_register_safety_filters() -> list[ComponentInfo]:
    return [
        ComponentInfo(
            "passthrough", "safety_filter", PassthroughFilter.from_params,
            "Nominal command unchanged; brakes on a non-finite one. Checks no barrier.",
            PassthroughParams,
        )
    ]
