"""Guidance plugins ``dspg`` and ``fixed_repulsion`` behind the core's numpy interface.

``prepare(context)`` once per cycle; ``value_and_grad(Y)`` with Y (M, N + 1, K, 2) [m] in the
planning frame, row 0 the robot and rows 1..N in ``context.tracks`` order. Returns the cost (M,)
and its gradient with respect to every row (callers choose which rows to use). The JPPD planner
calls the same torch code directly (its fast path) with its own condition encoding.

``dspg`` parameters: ``checkpoint`` (JPPD checkpoint holding the occupancy head; default
``jppd.pt``), ``alpha``, ``p_max``, ``delta``, ``delta_wall`` (CostWeights). Without the planner's
condition (``context.condition``) the encoding is built from the tracks and the map, with the
robot at rest and the goal along +x.
``fixed_repulsion`` parameters: ``influence`` [m] (1.0), ``gain`` (1.0).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
import torch

from jppd_core.interfaces import ComponentContext, Guidance, GuidanceContext
from jppd_joint.guidance_params import DspgParams, FixedRepulsionParams
from jppd_joint.features import CLASS_CODES, build_condition
from jppd_joint.safety_cost import CostWeights, StaticGeometry, safety_cost
from jppd_joint.sampler import condition_tensors, fixed_repulsion


def _static(ctx: GuidanceContext, reach: float) -> StaticGeometry:
    # float64 behind the numpy interface: callers (and the conformance kit) differentiate numerically
    return StaticGeometry.near(ctx.static_map.edges, ctx.static_map.discs, reach, torch.float64)


class DspgGuidance(Guidance):
    """Learned occupancy + pairwise clearance + walls (U_safe), gradient by autograd."""

    def __init__(self, context: ComponentContext, params: Mapping[str, Any] | None = None):
        super().__init__(context)
        from jppd_joint.checkpoint import load_checkpoint
        from jppd_joint.planner import resolve_checkpoint, trusts_checkpoints

        self.params = DspgParams.model_validate(params or {})
        self.model, _ = load_checkpoint(resolve_checkpoint(self.params.checkpoint, "guidance.params.checkpoint"),
                                        expect_sha256=self.params.checkpoint_sha256,
                                        trust=trusts_checkpoints(self.params, context))
        self.model.double()  # float64 behind the numpy interface (finite differences agree)
        p = self.params
        self.weights = CostWeights(alpha=p.alpha, p_max=p.p_max, delta=p.delta, delta_wall=p.delta_wall)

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

    def __init__(self, context: ComponentContext, params: Mapping[str, Any] | None = None):
        super().__init__(context)
        self.params = FixedRepulsionParams.model_validate(params or {})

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
