"""SARL's value network (Chen et al. 2019, Fig. 3; the original's ``ValueNetwork`` of ``sarl.py``).

Per entity: ``e_i = mlp1([self, entity_i])`` (interaction module, ReLU after its last layer),
``h_i = mlp2(e_i)``; attention scores ``a_i = attention([e_i, mean_j e_j])`` (the mean over the
scene's entities: the global state), softmax weights over the entities; the crowd feature
``c = sum_i w_i h_i``; the value ``V = mlp3([self, c])``. Padded entities are masked out of the
mean and the softmax; a scene with no entity at all has ``c = 0``.

Local occupancy map: not included (the original's ``with_om`` is off for SARL; it is LM-SARL's).
"""

from __future__ import annotations

import torch
from torch import nn

from jppd_sarl.features import ENTITY_DIM, SELF_DIM
from jppd_sarl.sarl_config import NetworkConfig


def mlp(width_in: int, widths: tuple[int, ...], last_relu: bool = False) -> nn.Sequential:
    """Linear layers of ``widths`` with ReLUs between them (and after the last with ``last_relu``)."""
    layers: list[nn.Module] = []
    for i, w in enumerate(widths):
        layers.append(nn.Linear(width_in, w))
        if i < len(widths) - 1 or last_relu:
            layers.append(nn.ReLU())
        width_in = w
    return nn.Sequential(*layers)


class SarlValueNetwork(nn.Module):
    """V(joint state) of a batch of scenes."""

    def __init__(self, cfg: NetworkConfig):
        super().__init__()
        self.cfg = cfg
        row = SELF_DIM + ENTITY_DIM
        self.mlp1 = mlp(row, cfg.mlp1, last_relu=True)
        self.mlp2 = mlp(cfg.mlp1[-1], cfg.mlp2)
        self.attention = mlp(cfg.mlp1[-1] * (2 if cfg.global_state else 1), (*cfg.attention, 1))
        self.mlp3 = mlp(SELF_DIM + cfg.mlp2[-1], (*cfg.mlp3, 1))

    def _attend(self, own: torch.Tensor, entities: torch.Tensor,
                mask: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(attention weights (B, E), per-entity features h (B, E, mlp2[-1])); see ``forward``."""
        b, e, _ = entities.shape
        rows = torch.cat([own[:, None, :].expand(b, e, own.shape[1]), entities], dim=-1)
        e1 = self.mlp1(rows)  # (B, E, mlp1[-1])
        h = self.mlp2(e1)
        if self.cfg.global_state:
            m = mask.to(e1.dtype)[..., None]
            mean = (e1 * m).sum(dim=1, keepdim=True) / m.sum(dim=1, keepdim=True).clamp(min=1.0)
            scores = self.attention(torch.cat([e1, mean.expand_as(e1)], dim=-1))[..., 0]
        else:
            scores = self.attention(e1)[..., 0]
        scores = scores.masked_fill(~mask, float("-inf"))
        # A scene without entities has only -inf scores: its weights are 0, not NaN.
        weights = torch.softmax(torch.where(mask.any(dim=1, keepdim=True), scores, torch.zeros_like(scores)), dim=1)
        return weights * mask.to(weights.dtype), h

    def forward(self, own: torch.Tensor, entities: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        """Values (B,) of scenes: ``own`` (B, 7) self states, ``entities`` (B, E, 7) entity states
        (padding anywhere, E >= 1), ``mask`` (B, E) bool, True for a real entity."""
        weights, h = self._attend(own, entities, mask)
        crowd = (weights[..., None] * h).sum(dim=1)
        return self.mlp3(torch.cat([own, crowd], dim=-1))[:, 0]

    @torch.no_grad()
    def attention_weights(self, own: torch.Tensor, entities: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        """(B, E) the softmax weight of each entity (diagnostics; 0 for padding)."""
        return self._attend(own, entities, mask)[0]
