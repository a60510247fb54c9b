"""Hook implementations of the jppd_joint plugin (entry point ``joint = "jppd_joint.plugin"``).

Planners ``jppd``, ``jppd_uni``, ``jppd_fixedrep``, ``jppd_noguide``, ``jppd_ddpm``, ``jppd_ddim``: one class
(``planner.JointPlanner``) with preset parameters; a scenario's ``params`` override the preset.
The guidance ablations are aliases: ``jppd_fixedrep`` is ``jppd`` with ``stack.guidance: {type:
fixed_repulsion}`` and ``jppd_noguide`` is ``jppd`` with ``params: {guidance: none}`` (its declared
default guidance; ``stack.guidance: none`` means "the planner's default", so plain ``jppd`` keeps
DSPG); each plays the same episodes as its spelled-out form (tests/test_guidance_injection.py).
Planner ``jppd_hybrid`` (``hybrid.py``: the samples plus deterministic candidates). Planner
``blade_separate`` and predictor ``diffusion_predictor`` (BLADE-Separate, ``blade.py``).
Guidance ``dspg`` and ``fixed_repulsion``. torch is imported only when one of them is built.
"""

from __future__ import annotations

from typing import Any

from jppd_core.hookspecs import ComponentInfo, hookimpl

VARIANTS: dict[str, tuple[dict[str, Any], str]] = {
    "jppd": ({"checkpoint": "jppd.pt", "guidance": "dspg"},
             "JPPD: joint flow-matching sampler (bidirectional CDiT) + DSPG guidance + risk-aware selection."),
    "jppd_uni": ({"checkpoint": "jppd_uni.pt", "guidance": "dspg"},
                 "JPPD ablation: unidirectional attention (participants cannot attend to the robot)."),
    "jppd_fixedrep": ({"checkpoint": "jppd.pt", "guidance": "fixed_repulsion"},
                      "JPPD ablation: a fixed APF-style repulsion instead of DSPG (= jppd + guidance fixed_repulsion)."),
    "jppd_noguide": ({"checkpoint": "jppd.pt", "guidance": "none"},
                     "JPPD ablation: no guidance, selection and the safety filter only (= jppd, params guidance: none)."),
    "jppd_ddpm": ({"checkpoint": "jppd_ddpm.pt", "guidance": "dspg", "ddpm_eta": 1.0},
                  "JPPD ablation: the same network trained and sampled as DDPM (noise prediction, ancestral sampler)."),
    "jppd_ddim": ({"checkpoint": "jppd_ddpm.pt", "guidance": "dspg", "ddpm_eta": 0.0},
                  "JPPD ablation: the DDPM network sampled with DDIM (eta = 0)."),
}


def _factory(params_model):
    def make(params, context):
        from jppd_joint.planner import JointPlanner

        return JointPlanner(context, params_model.model_validate(params))

    return make


def variant_params(name: str, preset: dict[str, Any]):
    """The variant's params model: JointPlannerParams with the preset as its defaults."""
    from pydantic import create_model

    from jppd_joint.planner_params import JointPlannerParams

    fields = {k: (JointPlannerParams.model_fields[k].annotation, v) for k, v in preset.items()}
    return create_model(f"{name}_params", __base__=JointPlannerParams, **fields)


@hookimpl
def jppd_register_planners() -> list[ComponentInfo]:
    from jppd_joint.planner_params import BladeParams, HybridParams

    out = []
    for name, (preset, text) in VARIANTS.items():
        model = variant_params(name, preset)
        out.append(ComponentInfo(name, "planner", _factory(model), text, model))

    def blade(params, context):
        from jppd_joint.blade import BladePlanner

        return BladePlanner(context, BladeParams.model_validate(params))

    def hybrid(params, context):
        from jppd_joint.hybrid import HybridPlanner

        return HybridPlanner(context, params)
    out.append(ComponentInfo("jppd_hybrid", "planner", hybrid,
                             "JPPD's samples plus the shifted previous plan, the route and mpc_cv's plan, "
                             "one selector (what the learned sampler adds to a classical planner).",
                             HybridParams))
    out.append(ComponentInfo("blade_separate", "planner", blade,
                             "BLADE-Separate: a diffusion predictor, then a planner on its frozen predictions.",
                             BladeParams))
    return out


@hookimpl
def jppd_register_predictors() -> list[ComponentInfo]:
    from jppd_joint.planner_params import DiffusionPredictorParams

    def make(params, context):
        from jppd_joint.blade import DiffusionPredictor

        return DiffusionPredictor(context, DiffusionPredictorParams.model_validate(params))

    return [ComponentInfo("diffusion_predictor", "predictor", make,
                          "BLADE's stage 1: flow-matching samples of the participants' futures.",
                          DiffusionPredictorParams)]


@hookimpl
def jppd_register_guidance() -> list[ComponentInfo]:
    from jppd_joint.guidance_params import DspgParams, FixedRepulsionParams

    def dspg(params, context):
        from jppd_joint.guidance import DspgGuidance

        return DspgGuidance(context, params.model_dump() if hasattr(params, "model_dump") else params)

    def fixed(params, context):
        from jppd_joint.guidance import FixedRepulsionGuidance

        return FixedRepulsionGuidance(context, params.model_dump() if hasattr(params, "model_dump") else params)

    return [
        ComponentInfo("dspg", "guidance", dspg, "DSPG: learned occupancy + pairwise clearance + walls (JPPD checkpoint).",
                      DspgParams),
        ComponentInfo("fixed_repulsion", "guidance", fixed, "Fixed APF-style repulsion from participants and walls.",
                      FixedRepulsionParams),
    ]
