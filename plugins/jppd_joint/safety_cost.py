"""DSPG's pieces in torch: the learned occupancy head and the differentiable safety cost U_safe.

Everything is in metres in the canonical frame (features.py). ``U_safe`` of a robot path x_k:

    U = w_occ  sum_k softplus(alpha (P(x_k, k) - p_max))                       learned occupancy
      + w_pair sum_k sum_i softplus(alpha (r_r + r_i + delta - ||x_k - o_i(k)||))  pairwise
      + w_wall sum_k softplus(alpha (r_r + delta_wall - d_static(x_k)))          walls and props

(the paper's eq. (safety cost) plus the static term of DEVIATIONS.md).

The sampler's guidance needs only the gradient of U with respect to the robot waypoints (and the
participant rows with ``guide_rows: all``). ``clearance_grad`` gives the pairwise and static
terms' gradient in closed form, without autograd; the occupancy term goes through the learned
head by autograd (``occupancy_grad``), on ``OccupancyHead.prepare``'s per-cycle constants (the
key/value projection of the condition tokens, the global and step parts of the first layers),
which the selector reuses. ``safety_cost`` (value, differentiable) is the reference and what
training uses.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from jppd_joint.model import Encoding


def fourier(p: torch.Tensor, n_freq: int = 6, base: float = 0.25) -> torch.Tensor:
    """(..., 2) [m] -> (..., 4 n_freq) features at wavelengths base * 2^j ... (gamma(p))."""
    freqs = (2 * math.pi / base) / (2.0 ** torch.arange(n_freq, dtype=p.dtype, device=p.device))
    ang = p[..., None] * freqs  # (..., 2, F)
    return torch.cat([torch.sin(ang), torch.cos(ang)], dim=-1).flatten(-2)


class OccupancyHead(nn.Module):
    """phi(gamma(p), gamma(k), e(c_t)) -> occupied log-odds of a robot centre at p at step k.

    The query attends over the condition's agent tokens (present ones only) so the head sees the
    participants; then a 3-layer MLP over the query, the attended context and the global encoding.
    """

    def __init__(self, d_model: int, hidden: int, horizon: int):
        super().__init__()
        self.horizon = horizon
        self.q = nn.Sequential(nn.Linear(24 + 16, hidden), nn.SiLU(), nn.Linear(hidden, d_model))
        self.kv = nn.Linear(d_model, 2 * d_model)
        self.head = nn.Sequential(nn.Linear(3 * d_model, hidden), nn.SiLU(), nn.Linear(hidden, hidden), nn.SiLU(),
                                  nn.Linear(hidden, 1))

    def forward(self, points: torch.Tensor, steps: torch.Tensor, enc: Encoding) -> torch.Tensor:
        """points (B, P, 2) [m]; steps (B, P) future step index 0..K-1; -> logits (B, P)."""
        k = steps.to(points.dtype) / max(self.horizon - 1, 1)
        kf = torch.cat([torch.sin(k[..., None] * torch.arange(1, 9, device=k.device) * math.pi / 2),
                        torch.cos(k[..., None] * torch.arange(1, 9, device=k.device) * math.pi / 2)], dim=-1)
        q = self.q(torch.cat([fourier(points), kf], dim=-1))  # (B, P, D)
        key, val = self.kv(enc.agent).chunk(2, dim=-1)  # (B, A, D)
        ctx = F.scaled_dot_product_attention(q[:, None], key[:, None], val[:, None],
                                             attn_mask=enc.valid[:, None, None, :])[:, 0]
        g = enc.global_[:, None].expand(-1, q.shape[1], -1)
        return self.head(torch.cat([q, ctx, g], dim=-1))[..., 0]

    @torch.no_grad()
    def prepare(self, enc: Encoding) -> "PreparedOccupancy":
        """The per-cycle constants of ``forward`` for an encoding whose B rows are all the same
        condition (the sampler's M copies): row 0's key/value projection, the global encoding's
        and every step's share of the first layers. ``prepared_logits`` then equals ``forward``
        (to float rounding) at a fraction of its cost, for any number of rows."""
        d = self.kv.out_features // 2
        key, val = self.kv(enc.agent[:1]).chunk(2, dim=-1)  # (1, A, D)
        h0, h1 = self.q[0], self.head[0]
        steps = torch.arange(self.horizon, dtype=key.dtype)
        k = steps / max(self.horizon - 1, 1)
        kf = torch.cat([torch.sin(k[..., None] * torch.arange(1, 9) * math.pi / 2),
                        torch.cos(k[..., None] * torch.arange(1, 9) * math.pi / 2)], dim=-1)  # (H, 16)
        n_f = h0.in_features - kf.shape[-1]
        step_part = kf @ h0.weight[:, n_f:].T + h0.bias  # (H, hidden)
        w1 = h1.weight  # (hidden, 3 D): [q | ctx | global]
        global_part = enc.global_[:1] @ w1[:, 2 * d:].T + h1.bias  # (1, hidden)
        bias = torch.zeros(enc.valid.shape[1], dtype=key.dtype).masked_fill(~enc.valid[0], float("-inf"))
        return PreparedOccupancy(key=key[0], val=val[0], mask_bias=bias, step_part=step_part,
                                 w_fourier=h0.weight[:, :n_f], w_q=w1[:, :d], w_ctx=w1[:, d:2 * d],
                                 global_part=global_part[0], scale=1.0 / math.sqrt(d))

    def prepared_logits(self, points: torch.Tensor, prep: "PreparedOccupancy") -> torch.Tensor:
        """points (B, K, 2) [m] at steps 0..K-1 -> logits (B, K), as ``forward`` (differentiable
        in ``points``)."""
        k = points.shape[1]
        h = F.silu(fourier(points) @ prep.w_fourier.T + prep.step_part[:k])
        q = self.q[2](h)  # (B, K, D)
        att = torch.softmax((q @ prep.key.T) * prep.scale + prep.mask_bias, dim=-1) @ prep.val
        x = F.silu(q @ prep.w_q.T + att @ prep.w_ctx.T + prep.global_part)
        return self.head[4](self.head[3](self.head[2](x)))[..., 0]


@dataclass(frozen=True)
class PreparedOccupancy:
    """``OccupancyHead.prepare``'s per-cycle constants (one condition)."""

    key: torch.Tensor  # (A, D)
    val: torch.Tensor  # (A, D)
    mask_bias: torch.Tensor  # (A,) 0 present, -inf absent
    step_part: torch.Tensor  # (H, hidden) step features' share of the query MLP's first layer + bias
    w_fourier: torch.Tensor  # (hidden, 24) the position features' weights of that layer
    w_q: torch.Tensor  # (hidden, D) the head's first layer on the query ...
    w_ctx: torch.Tensor  # (hidden, D) ... on the attended context
    global_part: torch.Tensor  # (hidden,) ... the global encoding's share + bias
    scale: float


@dataclass(frozen=True)
class CostWeights:
    """Weights and shape of U_safe (see the module docstring)."""

    alpha: float = 10.0  # [1/m] softplus sharpness
    p_max: float = 0.5  # occupancy probability allowed
    delta: float = 0.15  # [m] clearance margin to participants
    delta_wall: float = 0.10  # [m] clearance margin to walls and props
    w_occ: float = 1.0
    w_pair: float = 1.0
    w_wall: float = 1.0


@dataclass
class StaticGeometry:
    """Static edges (S, 2, 2) and discs (D, 3) near the robot as tensors (canonical frame, m)."""

    segments: torch.Tensor
    discs: torch.Tensor

    @staticmethod
    def near(segments, discs, reach: float, dtype: torch.dtype = torch.float32) -> "StaticGeometry":
        """Keep the geometry within ``reach`` [m] of the origin (numpy or tensors in, tensors out)."""
        seg = torch.tensor(np.asarray(segments), dtype=dtype).reshape(-1, 2, 2)
        dsc = torch.tensor(np.asarray(discs), dtype=dtype).reshape(-1, 3)
        if len(seg):
            a, b = seg[:, 0], seg[:, 1]
            ab = b - a
            t = (-(a * ab).sum(-1) / (ab * ab).sum(-1).clamp(min=1e-12)).clamp(0, 1)
            d = (a + t[:, None] * ab).norm(dim=-1)
            seg = seg[d <= reach]
        if len(dsc):
            dsc = dsc[(dsc[:, :2].norm(dim=-1) - dsc[:, 2]) <= reach]
        return StaticGeometry(seg, dsc)

    def distance(self, p: torch.Tensor) -> torch.Tensor:
        """Distance [m] from points (..., 2) to the nearest surface; +10 m without geometry."""
        out = torch.full(p.shape[:-1], 10.0, dtype=p.dtype, device=p.device)
        if len(self.segments):
            a, b = self.segments[:, 0], self.segments[:, 1]
            ab = b - a
            rel = p[..., None, :] - a
            t = ((rel * ab).sum(-1) / (ab * ab).sum(-1).clamp(min=1e-12)).clamp(0, 1)
            d = (rel - t[..., None] * ab).pow(2).sum(-1).clamp(min=1e-12).sqrt()
            out = torch.minimum(out, d.min(dim=-1).values)
        if len(self.discs):
            d = (p[..., None, :] - self.discs[:, :2]).pow(2).sum(-1).clamp(min=1e-12).sqrt() - self.discs[:, 2]
            out = torch.minimum(out, d.min(dim=-1).values)
        return out

    def distance_and_grad(self, p: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``distance(p)`` and its gradient (..., 2) with respect to ``p`` (the unit vector from the
        nearest surface point; zero without geometry), in closed form. At an exact tie between
        two surfaces autograd of ``distance`` averages the two gradients, this takes one."""
        out = torch.full(p.shape[:-1], 10.0, dtype=p.dtype, device=p.device)
        grad = torch.zeros_like(p)
        if len(self.segments):
            a, b = self.segments[:, 0], self.segments[:, 1]
            ab = b - a
            ab2 = (ab * ab).sum(-1).clamp(min=1e-12)
            rel = p[..., None, :] - a
            t_raw = (rel * ab).sum(-1) / ab2
            t = t_raw.clamp(0, 1)
            diff = rel - t[..., None] * ab  # (..., S, 2) from the nearest point of each segment
            sq = diff.pow(2).sum(-1)
            d, i = sq.clamp(min=1e-12).sqrt().min(dim=-1)
            idx = i[..., None]
            near = diff.gather(-2, idx[..., None].expand(*i.shape, 1, 2))[..., 0, :]
            sq_i = sq.gather(-1, idx)[..., 0]
            # where t is not clamped, the path through t removes the component of diff along the
            # segment (zero in exact arithmetic; in float32 it is what keeps this accurate)
            inner = ((t_raw >= 0) & (t_raw <= 1)).gather(-1, idx)[..., 0]
            ab_i = ab[i]  # (..., 2)
            along = (near * ab_i).sum(-1) / ab2[i]
            near = near - torch.where(inner, along, torch.zeros_like(along))[..., None] * ab_i
            closer = d < out
            out = torch.where(closer, d, out)
            # sqrt(clamp(.)) passes no gradient below the clamp
            g = torch.where((sq_i >= 1e-12)[..., None], near / d[..., None], torch.zeros_like(near))
            grad = torch.where(closer[..., None], g, grad)
        if len(self.discs):
            rel = p[..., None, :] - self.discs[:, :2]
            sq = rel.pow(2).sum(-1)
            d, i = (sq.clamp(min=1e-12).sqrt() - self.discs[:, 2]).min(dim=-1)
            near = rel.gather(-2, i[..., None, None].expand(*i.shape, 1, 2))[..., 0, :]
            sq_i = sq.gather(-1, i[..., None])[..., 0]
            closer = d < out
            out = torch.where(closer, d, out)
            g = torch.where((sq_i >= 1e-12)[..., None], near / sq_i.clamp(min=1e-12).sqrt()[..., None],
                            torch.zeros_like(near))
            grad = torch.where(closer[..., None], g, grad)
        return out, grad


def clearance_grad(robot: torch.Tensor, others: torch.Tensor, others_radius: torch.Tensor,
                   others_valid: torch.Tensor, robot_radius: float, static: StaticGeometry | None,
                   weights: CostWeights, with_others: bool = False) -> tuple[torch.Tensor, torch.Tensor | None]:
    """Gradient of U_safe's pairwise and static terms (``safety_cost`` without occupancy) in
    closed form: with respect to the robot positions (B, K, 2) and, with ``with_others``, the
    participant positions (B, N, K, 2) (else None). Shapes as ``safety_cost`` with (N,) radius
    and validity and a float robot radius. No autograd; equal to it to float rounding (tested).

    d/dx softplus(alpha (R - ||x - o||)) = -alpha sigmoid(alpha (R - ||x - o||)) (x - o) / ||x - o||
    """
    a = weights.alpha
    g_robot = torch.zeros_like(robot)
    g_others = torch.zeros_like(others) if with_others else None
    if others.shape[1]:
        diff = robot[:, None] - others  # (B, N, K, 2)
        sq = diff.pow(2).sum(-1)
        d = sq.clamp(min=1e-12).sqrt()
        slope = torch.sigmoid(a * (robot_radius + others_radius[:, None] + weights.delta - d))
        coef = (-a * weights.w_pair) * slope * others_valid[:, None].to(d.dtype) / d
        coef = torch.where(sq >= 1e-12, coef, torch.zeros_like(coef))
        g_pair = diff * coef[..., None]
        g_robot = g_robot + g_pair.sum(1)
        if g_others is not None:
            g_others = -g_pair
    if static is not None and (len(static.segments) or len(static.discs)):
        ds, unit = static.distance_and_grad(robot)  # (B, K), (B, K, 2)
        slope = torch.sigmoid(a * (robot_radius + weights.delta_wall - ds))
        g_robot = g_robot + ((-a * weights.w_wall) * slope)[..., None] * unit
    return g_robot, g_others


def occupancy_grad(head: OccupancyHead, prep: PreparedOccupancy, robot: torch.Tensor,
                   weights: CostWeights) -> tuple[torch.Tensor, torch.Tensor]:
    """Gradient of U_safe's occupancy term with respect to the robot positions (B, K, 2), by
    autograd through the learned head (on ``prep``), and the head's logits (B, K) there."""
    with torch.enable_grad():
        x = robot.detach().requires_grad_(True)
        logits = head.prepared_logits(x, prep)
        u = weights.w_occ * F.softplus(weights.alpha * (torch.sigmoid(logits) - weights.p_max)).sum()
        (g,) = torch.autograd.grad(u, x)
    return g, logits.detach()


def safety_cost(robot: torch.Tensor, others: torch.Tensor, others_radius: torch.Tensor,
                others_valid: torch.Tensor, robot_radius: float | torch.Tensor, static: StaticGeometry | None,
                weights: CostWeights, occupancy_logits: torch.Tensor | None = None,
                static_distance: torch.Tensor | None = None) -> torch.Tensor:
    """U_safe per sample.

    Args:
        robot: (B, K, 2) [m] robot positions; others: (B, N, K, 2) [m] participant positions;
        others_radius: (B, N) or (N,) [m]; others_valid: (B, N) or (N,) bool;
        robot_radius: [m], a float or (B,) per sample;
        static: the walls and props (None: no static term unless ``static_distance`` is given);
        occupancy_logits: (B, K) log-odds of the occupancy head at the robot positions (None: no
            occupancy term).
        static_distance: (B, K) [m] precomputed static distances of the robot positions (the
            training step reads them from the condition grid); used instead of ``static``.
    Returns:
        (B,) cost.
    """
    a = weights.alpha
    rr = torch.as_tensor(robot_radius, dtype=robot.dtype)
    rr_k = rr[:, None] if rr.ndim else rr  # broadcasts over (B, K)
    total = robot.new_zeros(robot.shape[0])
    if others.shape[1]:
        d = (robot[:, None] - others).pow(2).sum(-1).clamp(min=1e-12).sqrt()  # (B, N, K)
        r = others_radius if others_radius.ndim == 2 else others_radius[None]
        v = others_valid if others_valid.ndim == 2 else others_valid[None]
        pen = F.softplus(a * ((rr[:, None, None] if rr.ndim else rr) + r[..., None] + weights.delta - d))
        total = total + weights.w_pair * (pen * v[..., None].to(pen.dtype)).sum((1, 2))
    ds = static_distance
    if ds is None and static is not None and (len(static.segments) or len(static.discs)):
        ds = static.distance(robot)  # (B, K)
    if ds is not None:
        total = total + weights.w_wall * F.softplus(a * (rr_k + weights.delta_wall - ds)).sum(-1)
    if occupancy_logits is not None:
        total = total + weights.w_occ * F.softplus(a * (torch.sigmoid(occupancy_logits) - weights.p_max)).sum(-1)
    return total
