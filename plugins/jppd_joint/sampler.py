"""One cycle of joint sampling: encode the condition once, draw M joint futures with guidance.

Outputs are positions in metres in the canonical frame: ``start + sigma_data * Y`` per row (row 0
the robot, which starts at the origin).

DSPG's gradient (``GuidanceSettings.gradient``): ``analytic`` (default) takes the pairwise and
static terms in closed form and the occupancy term by autograd through the learned head on its
per-cycle constants (``OccupancyHead.prepare``, kept in ``SampleSet.occupancy`` for the
selector); ``autograd`` differentiates the whole ``safety_cost`` (the reference; the samples it
gives are those of the code before the analytic path, bit for bit). Both agree to float
rounding (tests/test_guidance_gradients.py).

Samplers (``JointSampler.sampler``): ``flow`` integrates the flow (``flow.sample``, S Euler steps by
default: the reference); ``shortcut`` (a ``shortcut`` checkpoint, distilled from a flow teacher by
training/distill.py) jumps 0 -> 1 in S steps of d = 1 / S (``flow.sample_shortcut``), with the
reference's summed guidance spread over its steps (``flow.matched_guidance_scales``).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Literal

import numpy as np
import torch

from jppd_joint import ddpm, flow
from jppd_joint.checkpoint import JointModel
from jppd_joint.features import Condition, stack_conditions
from jppd_joint.model import Encoding
from jppd_joint.safety_cost import (CostWeights, PreparedOccupancy, StaticGeometry, clearance_grad, occupancy_grad,
                                    safety_cost)


@dataclass(frozen=True)
class GuidanceSettings:
    """How the safety gradient enters the sampler."""

    kind: Literal["dspg", "fixed_repulsion", "none"] = "dspg"
    lambda_max: float = 1.0  # scale of the gradient in normalised units per unit of U
    rho0: float = 0.5  # flow time at which guidance starts
    rows: Literal["robot", "all"] = "robot"
    clip: float = 1.0  # max norm of each waypoint's (normalised) gradient
    weights: CostWeights = CostWeights()
    gradient: Literal["analytic", "autograd"] = "analytic"  # how DSPG's gradient is taken (module doc)
    influence: float = 1.0  # [m] fixed_repulsion: range d0 of the potential
    gain: float = 1.0  # fixed_repulsion: its gain


@dataclass
class SampleSet:
    """M joint samples (canonical frame, metres) and what produced them."""

    joint: np.ndarray  # (M, A, K, 2) positions [m]
    valid: np.ndarray  # (A,) bool, row 0 the robot
    encoding: Encoding
    occupancy: PreparedOccupancy | None = None  # the occupancy head's per-cycle constants (analytic DSPG)


def condition_tensors(cond: Condition) -> dict[str, torch.Tensor]:
    return {k: torch.from_numpy(v) for k, v in stack_conditions([cond]).items()}


class JointSampler:
    """Encodes once and integrates the (guided) flow or DDPM sampler for M samples in one batch."""

    def __init__(self, model: JointModel, steps: int = 10, samples: int = 16, method: str = "euler",
                 guidance: GuidanceSettings = GuidanceSettings(), ddpm_eta: float = 0.0, sampler: str = "flow"):
        self.model = model.eval()
        self.cfg = model.cfg
        self.steps, self.samples, self.method, self.guidance = steps, samples, method, guidance
        if sampler not in ("flow", "shortcut"):
            raise ValueError(f"unknown sampler {sampler!r}; expected flow or shortcut")
        if sampler == "shortcut" and not (self.cfg.shortcut and self.cfg.objective == "flow"):
            raise ValueError("sampler shortcut needs a shortcut checkpoint (ModelConfig.shortcut, made by "
                             "`jppd train configs/distill_jppd.yaml`)")
        self.sampler = sampler  # flow: ``flow.sample`` (the reference); shortcut: ``flow.sample_shortcut``
        self.ddpm_eta = ddpm_eta  # DDPM checkpoints only: 0 DDIM, 1 ancestral (ddpm.sample)
        self.last_guidance_s = 0.0  # [s] time spent in guidance during the last ``sample``

    @torch.no_grad()  # not inference_mode: guidance differentiates through ops that read it
    def encode(self, cond: Condition) -> Encoding:
        """The condition encoding; a ``predictor`` model encodes the robot as absent."""
        robot_valid = torch.tensor([self.cfg.role != "predictor"])
        return self.model.net.encode(condition_tensors(cond), robot_valid)

    def sample(self, cond: Condition, enc: Encoding, static: StaticGeometry | None, robot_radius: float,
               generator: torch.Generator, warm: np.ndarray | None = None, warm_rho: float = 0.5,
               frozen: np.ndarray | None = None) -> SampleSet:
        """Draw M joint samples; ``warm`` (A, K, 2) [m] re-noised to ``warm_rho`` starts the flow there.

        ``frozen`` (M, A, K, 2) [m, canonical] (a ``planner`` model only): the participant rows of
        sample m are held at ``frozen[m]`` throughout (their field is zero), so only the robot row
        is generated, conditioned on them; the returned participant rows are exactly ``frozen``.
        """
        m, sigma = self.samples, self.cfg.sigma_data
        if (frozen is not None) != (self.cfg.role == "planner"):
            raise ValueError(f"frozen participant futures go with a planner-role model (this one: {self.cfg.role})")
        # Compute only the robot and the present slots: absent rows cannot influence present ones
        # (masks + null tokens, tested) and tokens carry no slot index, so this is exact and
        # makes sparse scenes cheaper.
        rows = np.concatenate([[0], 1 + np.flatnonzero(cond.valid)])
        rows_t = torch.from_numpy(rows)
        encm = Encoding(enc.global_, enc.agent[:, rows_t], enc.valid[:, rows_t]).repeat(m)
        net = self.model.net
        attn = net.attention_valid(encm.valid)
        start = torch.from_numpy(cond.start[rows])[None, :, None]  # (1, A', 1, 2)
        radius = torch.from_numpy(cond.agent_feat[rows[1:] - 1, 0])
        pvalid = torch.ones(len(rows) - 1, dtype=torch.bool)
        a, k = len(rows), self.cfg.horizon
        z = torch.randn((m, a, k, 2), generator=generator)
        self.last_guidance_s = 0.0
        g = self.guidance
        t_prep = time.perf_counter()
        prep = self.model.occ.prepare(encm) if g.kind == "dspg" and g.gradient == "analytic" else None
        self.last_guidance_s += time.perf_counter() - t_prep

        def guide(y0_hat: torch.Tensor, rho: float, lam: float | None = None) -> torch.Tensor:
            if lam is None:
                lam = flow.guidance_scale(rho, g.lambda_max, g.rho0)
            if lam == 0.0 or g.kind == "none":
                return torch.zeros_like(y0_hat)
            t0 = time.perf_counter()
            grad = self.cost_gradient(y0_hat, start, radius, pvalid, robot_radius, static, encm, prep,
                                      g.rows == "all" and frozen is None)
            if g.rows == "robot" or frozen is not None:
                grad[:, 1:] = 0.0
            norm = grad.norm(dim=-1, keepdim=True)
            grad = grad * torch.clamp(g.clip / norm.clamp(min=1e-9), max=1.0)
            self.last_guidance_s += time.perf_counter() - t0
            return lam * grad * pvalid_rows(pvalid)[None, :, None, None]

        with torch.no_grad():
            use_guide = guide if g.kind != "none" else None
            if self.cfg.objective == "flow":
                rho_start = 0.0
                if warm is not None:
                    y_warm = (torch.from_numpy(warm[rows]).float() - start[0]) / sigma
                    rho_start = warm_rho
                    z = flow.interpolate(y_warm[None].expand_as(z), z, torch.full((m,), rho_start))
                if frozen is not None:
                    given = torch.from_numpy(np.ascontiguousarray(frozen[:, rows[1:]])).float()
                    z[:, 1:] = (given - start[:, 1:]) / sigma

                def field(yy: torch.Tensor, rho: float) -> torch.Tensor:
                    v = net.denoise(yy, torch.full((m,), rho), encm, attn)
                    if frozen is not None:
                        v[:, 1:] = 0.0  # given rows stay where they are
                    return v

                if self.sampler == "shortcut":
                    if warm is not None or frozen is not None:
                        raise ValueError("sampler shortcut starts from noise: no warm start, no frozen rows")
                    scales = flow.matched_guidance_scales(self.steps, g.lambda_max, g.rho0)
                    y = flow.sample_shortcut(
                        lambda yy, rho, d: net.denoise(yy, torch.full((m,), rho), encm, attn, torch.full((m,), d)),
                        z, self.steps, use_guide, scales)
                else:
                    y = flow.sample(field, z, self.steps, self.method, use_guide, rho_start)
            else:
                y = ddpm.sample(lambda yy, t: net.denoise(yy, torch.full((m,), t), encm, attn), z, self.steps,
                                use_guide, self.ddpm_eta, generator)
        joint = np.broadcast_to(cond.start[None, :, None], (m, self.cfg.n_max + 1, k, 2)).astype(np.float32)
        joint[:, rows] = (start + sigma * y).numpy()
        if frozen is not None:
            joint[:, rows[1:]] = frozen[:, rows[1:]]  # exactly the given futures, no round trip
        return SampleSet(joint=joint, valid=np.concatenate([[True], cond.valid]), encoding=encm, occupancy=prep)

    def cost_gradient(self, y0_hat: torch.Tensor, start: torch.Tensor, radius: torch.Tensor, pvalid: torch.Tensor,
                      robot_radius: float, static: StaticGeometry | None, encm: Encoding,
                      prep: PreparedOccupancy | None, others_too: bool) -> torch.Tensor:
        """Gradient of the guidance cost at the clean estimate (M, A', K, 2), normalised units.

        ``prep`` given (DSPG, ``gradient: analytic``): the pairwise and static terms in closed
        form, the occupancy term by autograd through the prepared head; participant rows only
        with ``others_too``. Else autograd of ``cost`` (participant rows detached unless
        ``guide_rows: all``).
        """
        g, sigma = self.guidance, self.cfg.sigma_data
        if prep is not None:
            pos = start + sigma * y0_hat
            robot, others = pos[:, 0], pos[:, 1:]
            g_robot, g_others = clearance_grad(robot, others, radius, pvalid, robot_radius, static, g.weights,
                                               with_others=others_too)
            if g.weights.w_occ != 0.0:
                g_robot = g_robot + occupancy_grad(self.model.occ, prep, robot, g.weights)[0]
            grad = torch.zeros_like(y0_hat)
            grad[:, 0] = sigma * g_robot
            if g_others is not None:
                grad[:, 1:] = sigma * g_others
            return grad
        with torch.enable_grad():
            y = y0_hat.detach().clone().requires_grad_(True)
            pos = start + sigma * y
            robot, others = pos[:, 0], pos[:, 1:]
            if g.rows == "robot":
                others = others.detach()
            u = self.cost(robot, others, radius, pvalid, robot_radius, static, encm)
            if not u.requires_grad:  # nothing to keep clear of (and no occupancy term): a constant
                return torch.zeros_like(y0_hat)
            (grad,) = torch.autograd.grad(u.sum(), y)
        return grad

    @torch.no_grad()
    def occupancy(self, robot: np.ndarray, encm: Encoding, prep: PreparedOccupancy | None = None) -> np.ndarray:
        """DSPG occupancy probabilities (B, K) at robot waypoints (B, K, 2) [m, canonical].

        With ``prep`` (``SampleSet.occupancy``) any number of rows in one evaluation of the
        prepared head; without, ``robot`` must have as many rows as ``encm``.
        """
        rt = torch.from_numpy(np.ascontiguousarray(robot)).float()
        if prep is not None:
            return torch.sigmoid(self.model.occ.prepared_logits(rt, prep)).numpy().astype(np.float64)
        steps = torch.arange(rt.shape[1]).expand(rt.shape[0], -1)
        return torch.sigmoid(self.model.occ(rt, steps, encm)).numpy().astype(np.float64)

    def cost(self, robot: torch.Tensor, others: torch.Tensor, radius: torch.Tensor, pvalid: torch.Tensor,
             robot_radius: float, static: StaticGeometry | None, encm: Encoding) -> torch.Tensor:
        """U_safe (DSPG) or the fixed repulsion over (M, K, 2) robot paths; (M,)."""
        w = self.guidance.weights
        if self.guidance.kind == "fixed_repulsion":
            return fixed_repulsion(robot, others, radius, pvalid, robot_radius, static, self.guidance.influence,
                                   self.guidance.gain)
        logits = None
        if w.w_occ != 0.0:  # without the term, not even the head's evaluation
            logits = self.model.occ(robot, torch.arange(robot.shape[1]).expand(robot.shape[0], -1), encm)
        return safety_cost(robot, others, radius, pvalid, robot_radius, static, w, logits)


def pvalid_rows(pvalid: torch.Tensor) -> torch.Tensor:
    """(A,) float: 1 for the robot row and present participant rows."""
    return torch.cat([torch.ones(1), pvalid.float()])


def fixed_repulsion(robot: torch.Tensor, others: torch.Tensor, radius: torch.Tensor, pvalid: torch.Tensor,
                    robot_radius: float, static: StaticGeometry | None, influence: float = 1.0,
                    gain: float = 1.0) -> torch.Tensor:
    """APF-style fixed potential (Khatib 1986): 0.5 gain (1/d - 1/d0)^2 inside the influence range.

    ``d`` is the surface distance to each participant or wall, ``d0 = influence`` [m]; the same
    everywhere, learned from nothing (the `jppd_fixedrep` ablation).
    """
    total = robot.new_zeros(robot.shape[0])
    eps = 0.05
    if others.shape[1]:
        d = (robot[:, None] - others).norm(dim=-1) - robot_radius - radius[None, :, None]
        d = d.clamp(min=eps)
        pot = 0.5 * gain * (1 / d - 1 / influence).clamp(min=0) ** 2
        total = total + (pot * pvalid[None, :, None].float()).sum((1, 2))
    if static is not None and (len(static.segments) or len(static.discs)):
        d = (static.distance(robot) - robot_radius).clamp(min=eps)
        total = total + (0.5 * gain * (1 / d - 1 / influence).clamp(min=0) ** 2).sum(-1)
    return total
