"""CDiT: the cross-trajectory diffusion Transformer that denoises the joint future tensor.

Shapes: B batch, A = n_max + 1 agents (row 0 the robot), K steps, D width. ``valid`` (B, A) is
True where an agent is present and may attend / be attended to. Every boolean attention mask here
follows ``scaled_dot_product_attention``: True = may attend. A query row that is absent attends
to itself only (no fully masked row, so no NaN) and its output is zeroed at the end. Absent rows'
inputs are replaced by learned null tokens before anything reads them, so whatever values fill an
absent slot cannot change a present agent's output.

The condition is encoded once per control cycle (``encode``) and reused at every sampling step
(``denoise``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import nn

from jppd_joint.ego_context import extras_size
from jppd_joint.features import AGENT_FEATURES, EGO_FEATURES
from jppd_joint.model_config import ModelConfig


def sinusoidal(x: torch.Tensor, dim: int, max_period: float = 1000.0) -> torch.Tensor:
    """(..., ) values in [0, 1] -> (..., dim) sinusoidal features."""
    half = dim // 2
    freqs = torch.exp(-math.log(max_period) * torch.arange(half, dtype=x.dtype, device=x.device) / half)
    ang = (x[..., None] * 1000.0) * freqs
    return torch.cat([torch.cos(ang), torch.sin(ang)], dim=-1)


def mlp(d_in: int, d_hidden: int, d_out: int) -> nn.Sequential:
    return nn.Sequential(nn.Linear(d_in, d_hidden), nn.SiLU(), nn.Linear(d_hidden, d_out))


@dataclass
class Encoding:
    """The encoded condition of a batch: reused at every sampling step.

    global_: (B, D); agent: (B, A, D) per-agent condition tokens; valid: (B, A) bool.
    """

    global_: torch.Tensor
    agent: torch.Tensor
    valid: torch.Tensor

    def repeat(self, m: int) -> "Encoding":
        """Each batch element repeated ``m`` times (batch b*m + j is sample j of element b)."""
        return Encoding(self.global_.repeat_interleave(m, 0), self.agent.repeat_interleave(m, 0),
                        self.valid.repeat_interleave(m, 0))


class ConditionEncoder(nn.Module):
    """Robot state, goal, participant histories, static grid, presence -> ``Encoding``."""

    def __init__(self, cfg: ModelConfig):
        super().__init__()
        d = cfg.d_model
        self.ego = mlp(EGO_FEATURES + extras_size(cfg.ego_extras), d, d)
        self.grid = mlp(cfg.grid * cfg.grid, d, d)
        self.agent = mlp(cfg.history * 3 + AGENT_FEATURES, d, d)
        self.null_agent = nn.Parameter(torch.zeros(d))
        self.robot_type = nn.Parameter(torch.zeros(d))
        self.participant_type = nn.Parameter(torch.zeros(d))
        nn.init.normal_(self.null_agent, std=0.02)
        nn.init.normal_(self.robot_type, std=0.02)
        nn.init.normal_(self.participant_type, std=0.02)

    def forward(self, cond: dict[str, torch.Tensor], robot_valid: torch.Tensor | None = None) -> Encoding:
        """cond: the arrays of ``features.stack_conditions`` as tensors; robot_valid (B,) bool."""
        ego = self.ego(cond["ego"])
        glob = ego + self.grid(cond["grid"].flatten(1))
        hv = cond["hist_valid"]
        hist = torch.where(hv[..., None], cond["agent_hist"], torch.zeros_like(cond["agent_hist"]))
        valid_p = cond["valid"]
        feat = torch.where(valid_p[..., None], cond["agent_feat"], torch.zeros_like(cond["agent_feat"]))
        x = torch.cat([hist.flatten(2), hv.to(hist.dtype), feat], dim=-1)
        agent = self.agent(x) + self.participant_type
        agent = torch.where(valid_p[..., None], agent, self.null_agent.expand_as(agent))
        robot = (ego + self.robot_type)[:, None]
        b = ego.shape[0]
        if robot_valid is None:
            robot_valid = torch.ones(b, dtype=torch.bool, device=ego.device)
        robot = torch.where(robot_valid[:, None, None], robot, self.null_agent.expand_as(robot))
        return Encoding(glob, torch.cat([robot, agent], dim=1), torch.cat([robot_valid[:, None], valid_p], dim=1))


class Block(nn.Module):
    """Pre-norm Transformer block with adaptive layer norm (shift, scale, gate) from flow time."""

    def __init__(self, d: int, heads: int):
        super().__init__()
        self.heads = heads
        self.norm1 = nn.LayerNorm(d, elementwise_affine=False, eps=1e-6)
        self.norm2 = nn.LayerNorm(d, elementwise_affine=False, eps=1e-6)
        self.qkv = nn.Linear(d, 3 * d)
        self.proj = nn.Linear(d, d)
        self.ff = mlp(d, 4 * d, d)
        self.ada = nn.Linear(d, 6 * d)
        nn.init.zeros_(self.ada.weight)  # adaLN-zero: each block starts as the identity
        nn.init.zeros_(self.ada.bias)

    def forward(self, x: torch.Tensor, mod: torch.Tensor, attn_valid: torch.Tensor) -> torch.Tensor:
        """x (B, T, D); mod (B, D); attn_valid (B, 1, T, T) bool, True = may attend."""
        s1, c1, g1, s2, c2, g2 = self.ada(F.silu(mod))[:, None].chunk(6, dim=-1)
        h = self.norm1(x) * (1 + c1) + s1
        b, t, d = h.shape
        q, k, v = self.qkv(h).view(b, t, 3, self.heads, d // self.heads).permute(2, 0, 3, 1, 4)
        a = F.scaled_dot_product_attention(q, k, v, attn_mask=attn_valid)
        x = x + g1 * self.proj(a.transpose(1, 2).reshape(b, t, d))
        h = self.norm2(x) * (1 + c2) + s2
        return x + g2 * self.ff(h)


class CDiT(nn.Module):
    """Condition encoder + denoiser over the joint tensor Y (B, A, K, 2) (normalised displacements)."""

    def __init__(self, cfg: ModelConfig):
        super().__init__()
        self.cfg = cfg
        d, k = cfg.d_model, cfg.horizon
        self.encoder = ConditionEncoder(cfg)
        per_token = k * 2 if cfg.layout == "agent" else 2
        self.inp = nn.Linear(per_token, d)
        self.null_future = nn.Parameter(torch.zeros(d))
        self.time_emb = nn.Parameter(torch.zeros(k, d))  # agent_time layout only
        nn.init.normal_(self.time_emb, std=0.02)
        self.rho_mlp = mlp(d, d, d)
        if cfg.shortcut:  # the step size's embedding; zero at first, so a student starts as its teacher
            self.step_mlp = mlp(d, d, d)
            nn.init.zeros_(self.step_mlp[2].weight)
            nn.init.zeros_(self.step_mlp[2].bias)
        self.blocks = nn.ModuleList([Block(d, cfg.heads) for _ in range(cfg.blocks)])
        self.out_norm = nn.LayerNorm(d, elementwise_affine=False, eps=1e-6)
        self.out_ada = nn.Linear(d, 2 * d)
        nn.init.zeros_(self.out_ada.weight)
        nn.init.zeros_(self.out_ada.bias)
        self.out = nn.Linear(d, per_token)
        nn.init.zeros_(self.out.weight)
        nn.init.zeros_(self.out.bias)
        self._mask_cache: dict[tuple, torch.Tensor] = {}

    # ------------------------------------------------------------------ masks
    def edge_mask(self, device: torch.device, agents: int | None = None) -> torch.Tensor:
        """(T, T) bool structural mask of the layout and attention kind (True = may attend).

        ``agents``: number of agent rows (default n_max + 1; fewer when a caller compacts away
        empty slots, which is exact because tokens carry no slot index).
        """
        cfg = self.cfg
        a = cfg.n_max + 1 if agents is None else agents
        key = (str(device), cfg.layout, cfg.attention, a)
        if key not in self._mask_cache:
            k = cfg.horizon
            agent = torch.arange(a, device=device)
            if cfg.layout == "agent":
                q_agent, k_agent = agent[:, None], agent[None, :]
                m = torch.ones(a, a, dtype=torch.bool, device=device)
            else:
                ai = agent.repeat_interleave(k)
                ki = torch.arange(k, device=device).repeat(a)
                q_agent, k_agent = ai[:, None], ai[None, :]
                m = ki[None, :] <= ki[:, None] + cfg.delta_ctx
            if cfg.attention == "unidirectional":
                m = m & ~((q_agent >= 1) & (k_agent == 0))
            self._mask_cache[key] = m
        return self._mask_cache[key]

    def attention_valid(self, valid: torch.Tensor) -> torch.Tensor:
        """valid (B, A) -> (B, 1, T, T): structural edges among present tokens, self-edges always."""
        tok_valid = valid if self.cfg.layout == "agent" else valid.repeat_interleave(self.cfg.horizon, 1)
        m = self.edge_mask(valid.device, valid.shape[1])[None] & tok_valid[:, :, None] & tok_valid[:, None, :]
        eye = torch.eye(m.shape[-1], dtype=torch.bool, device=valid.device)
        return (m | eye)[:, None]

    # ------------------------------------------------------------------ forward
    def encode(self, cond: dict[str, torch.Tensor], robot_valid: torch.Tensor | None = None) -> Encoding:
        return self.encoder(cond, robot_valid)

    def denoise(self, y: torch.Tensor, t: torch.Tensor, enc: Encoding,
                attn_valid: torch.Tensor | None = None, step: torch.Tensor | None = None) -> torch.Tensor:
        """Field (flow) or noise estimate (ddpm) at y (B, A, K, 2) and time t (B,) in [0, 1].

        ``step`` (B,) (a ``shortcut`` model only; default 0): the step size d; the output is then the
        mean field over [t, t + d] (d = 0: the instantaneous field).
        """
        cfg = self.cfg
        b, a, k, _ = y.shape
        valid = enc.valid
        if cfg.layout == "agent":
            x = self.inp(y.reshape(b, a, k * 2)) + enc.agent
            x = torch.where(valid[..., None], x, self.null_future.expand_as(x))
        else:
            x = self.inp(y) + enc.agent[:, :, None] + self.time_emb
            x = torch.where(valid[:, :, None, None], x, self.null_future.expand_as(x))
            x = x.reshape(b, a * k, -1)
        mod = self.rho_mlp(sinusoidal(t, cfg.d_model)) + enc.global_
        if cfg.shortcut:
            mod = mod + self.step_mlp(sinusoidal(torch.zeros_like(t) if step is None else step, cfg.d_model))
        elif step is not None:
            raise ValueError("a step size goes with a shortcut model (ModelConfig.shortcut)")
        if attn_valid is None:
            attn_valid = self.attention_valid(valid)
        for blk in self.blocks:
            x = blk(x, mod, attn_valid)
        shift, scale = self.out_ada(F.silu(mod))[:, None].chunk(2, dim=-1)
        out = self.out(self.out_norm(x) * (1 + scale) + shift).reshape(b, a, k, 2)
        return out * valid[:, :, None, None].to(out.dtype)  # absent rows: zero output
