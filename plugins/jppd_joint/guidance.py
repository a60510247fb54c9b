"""Guidance plugins ``dspg`` and ``fixed_repulsion`` behind the core's numpy interface.

``prepare(context)`` once per cycle; ``value_and_grad(Y)`` with Y (M, N + 1, K, 2) [m] in the
planning frame, row 0 the robot and rows 1..N in ``context.tracks`` order. Returns the cost (M,)
and its gradient with respect to every row (callers choose which rows to use).

The JPPD planners (``uses_guidance``) evaluate the guidance ``build_stack`` hands them on their
sampler's own torch tensors instead (the fast path: canonical frame, the planner's condition
encoding): ``joint_settings`` turns this instance's kind and parameters into the sampler's
``GuidanceSettings``, and the planner reports the time spent in it (``add_latency``). With the
default parameters the fast path is exactly the sampler's built-in guidance of the preset
variants (``jppd`` = dspg, ``jppd_fixedrep`` = fixed_repulsion).

``dspg`` parameters: ``checkpoint`` (JPPD checkpoint holding the occupancy head; default: the
planner's when a JPPD planner uses it, ``jppd.pt`` on its own), ``alpha``, ``p_max``, ``delta``,
``delta_wall`` (CostWeights). On its own (numpy interface), without the planner's condition
(``context.condition``) the encoding is built from the tracks and the map, with the robot at
rest and the goal along +x; the checkpoint is loaded at the first ``prepare``.
``fixed_repulsion`` parameters: ``influence`` [m] (1.0), ``gain`` (1.0).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import replace
from typing import Any

import numpy as np
import torch

from jppd_core.interfaces import ComponentContext, Guidance, GuidanceContext
from jppd_joint.guidance_params import DspgParams, FixedRepulsionParams
from jppd_joint.features import CLASS_CODES, build_condition
from jppd_joint.safety_cost import CostWeights, StaticGeometry, safety_cost
from jppd_joint.sampler import GuidanceSettings, condition_tensors, fixed_repulsion

STANDALONE_CHECKPOINT = "jppd.pt"  # dspg's checkpoint when no planner's is given


def _static(ctx: GuidanceContext, reach: float) -> StaticGeometry:
    # float64 behind the numpy interface: callers (and the conformance kit) differentiate numerically
    return StaticGeometry.near(ctx.static_map.edges, ctx.static_map.discs, reach, torch.float64)


class DspgGuidance(Guidance):
    """Learned occupancy + pairwise clearance + walls (U_safe), gradient by autograd."""

    joint_kind = "dspg"  # what a JPPD sampler evaluates on its fast path (``joint_settings``)

    def __init__(self, context: ComponentContext, params: Mapping[str, Any] | None = None):
        super().__init__(context)
        from jppd_joint.planner import resolve_checkpoint

        self.params = DspgParams.model_validate(params or {})
        p = self.params
        # a named checkpoint is found now (a missing file is a build-time error); loaded at the
        # first prepare (on the fast path a JPPD planner uses its own model's occupancy head)
        self.checkpoint_path = resolve_checkpoint(p.checkpoint, "guidance.params.checkpoint") if p.checkpoint else None
        self._model = None
        self.weights = CostWeights(alpha=p.alpha, p_max=p.p_max, delta=p.delta, delta_wall=p.delta_wall)

    @property
    def model(self):
        """The checkpoint's model in float64 (the numpy interface; finite differences agree)."""
        if self._model is None:
            from jppd_joint.checkpoint import load_checkpoint
            from jppd_joint.planner import resolve_checkpoint, trusts_checkpoints

            if self.checkpoint_path is None:
                self.checkpoint_path = resolve_checkpoint(STANDALONE_CHECKPOINT, "guidance.params.checkpoint")
            model, _ = load_checkpoint(self.checkpoint_path, expect_sha256=self.params.checkpoint_sha256,
                                       trust=trusts_checkpoints(self.params, self.context))
            self._model = model.double()
        return self._model

    def joint_settings(self, settings: GuidanceSettings) -> GuidanceSettings:
        """The sampler's settings with this guidance: kind ``dspg`` and the cost's weights (the
        planner keeps its ``w_occ``: ``guide_occupancy``)."""
        return replace(settings, kind="dspg", weights=replace(self.weights, w_occ=settings.weights.w_occ))

    def _prepare(self, context: GuidanceContext) -> None:
        self.guidance_context = context
        tr = context.tracks
        cfg = self.model.cfg
        classes = np.array([CLASS_CODES.get(c, 0) for c in tr.classes] if tr.classes else np.zeros(tr.count, int))
        cond, _ = build_condition(
            cfg.feature_spec(), robot_velocity=np.zeros(2), robot_heading=0.0, goal=np.array([1.0, 0.0]),
            robot_radius=context.robot_radius, max_speed=1.0, holonomic=True, positions=tr.positions,
            velocities=tr.velocities, radii=tr.radii, classes=classes, history=tr.history,
            history_valid=tr.history_valid, segments=context.static_map.edges, discs=context.static_map.discs)
        with torch.no_grad():
            tensors = {k: (v.double() if v.is_floating_point() else v) for k, v in condition_tensors(cond).items()}
            self.encoding = self.model.net.encode(tensors)
        self.static = _static(context, 6.0)
        self.radii = torch.tensor(np.array(tr.radii), dtype=torch.float64)

    def _value_and_grad(self, joint: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        y = torch.tensor(np.asarray(joint, dtype=np.float64), requires_grad=True)
        m, k = y.shape[0], y.shape[2]
        enc = self.encoding.repeat(m)
        steps = torch.arange(k).expand(m, -1)
        logits = self.model.occ(y[:, 0], steps, enc)
        valid = torch.ones(y.shape[1] - 1, dtype=torch.bool)
        u = safety_cost(y[:, 0], y[:, 1:], self.radii[: y.shape[1] - 1], valid,
                        self.guidance_context.robot_radius, self.static, self.weights, logits)
        (grad,) = torch.autograd.grad(u.sum(), y)
        return u.detach().double().numpy(), grad.double().numpy()


class FixedRepulsionGuidance(Guidance):
    """APF-style fixed repulsion from participants and walls (the `jppd_fixedrep` ablation)."""

    joint_kind = "fixed_repulsion"

    def __init__(self, context: ComponentContext, params: Mapping[str, Any] | None = None):
        super().__init__(context)
        self.params = FixedRepulsionParams.model_validate(params or {})

    def joint_settings(self, settings: GuidanceSettings) -> GuidanceSettings:
        """The sampler's settings with this guidance: kind ``fixed_repulsion``, its range and gain."""
        return replace(settings, kind="fixed_repulsion", influence=self.params.influence, gain=self.params.gain)

    def _prepare(self, context: GuidanceContext) -> None:
        self.guidance_context = context
        self.static = _static(context, 6.0)
        self.radii = torch.tensor(np.array(context.tracks.radii), dtype=torch.float64)

    def _value_and_grad(self, joint: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        y = torch.tensor(np.asarray(joint, dtype=np.float64), requires_grad=True)
        n = y.shape[1] - 1
        u = fixed_repulsion(y[:, 0], y[:, 1:], self.radii[:n], torch.ones(n, dtype=torch.bool),
                            self.guidance_context.robot_radius, self.static, self.params.influence, self.params.gain)
        (grad,) = torch.autograd.grad(u.sum(), y)
        return u.detach().double().numpy(), grad.double().numpy()
