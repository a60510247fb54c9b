"""The DDPM variant (JPPD-DDPM ablation): the same network predicts noise instead of a field.

Schedule: cosine alpha-bar (Nichol and Dhariwal 2021) over ``T`` training steps; the network's
time input is ``t / T`` in [0, 1] (t = T is noise). Sampling runs over S evenly spaced steps, so S
network evaluations as the flow sampler: DDIM (Song et al. 2021) with ``eta`` = 0 (deterministic)
or the DDPM ancestral sampler with ``eta`` = 1 (at each step a fresh draw of the posterior noise
sigma_s = eta sqrt((1 - ab_next) / (1 - ab)) sqrt(1 - ab / ab_next), the DDPM posterior variance
on the strided schedule).

The clean estimate is clipped to +-X0_CLIP at every step and the noise estimate recomputed from
it (as image DDIM clips to the pixel range): at t = 1 the cosine schedule's sqrt(alpha-bar) is
0.003, so x0_hat = (x - sqrt(1 - ab) eps_hat) / sqrt(ab) multiplies the network's error by about
300, and the deterministic DDIM sampler never recovers from it. Measured on 60 held-out training
windows (M = 16, S = 10, no guidance; ``python benchmarks/ddpm_sampler_probe.py
/tmp/jppd_runs/data_v1 --clip 5 3``): robot / participant minADE_16 0.207 / 0.294 m unclipped
DDIM, 0.074 / 0.135 m clipped at 5 (0.066 / 0.112 at 3); ancestral DDPM 0.071 / 0.136 m
unclipped, 0.060 / 0.094 m at 5 (0.068 / 0.099 at 3). 5 (in units of sigma_data, 2.4 m in 1.6 s)
covers 99.96 % of the training coordinates.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import torch

Guide = Callable[[torch.Tensor, float], torch.Tensor]
X0_CLIP = 5.0  # |clean estimate| bound in units of sigma_data (module doc)


def alpha_bar(t: torch.Tensor) -> torch.Tensor:
    """Cosine schedule alpha-bar at normalised time t in [0, 1] (1 -> ~0)."""
    s = 0.008
    f = torch.cos((t + s) / (1 + s) * math.pi / 2) ** 2
    f0 = math.cos(s / (1 + s) * math.pi / 2) ** 2
    return (f / f0).clamp(1e-5, 1.0)


def noise(y0: torch.Tensor, eps: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
    """x_t for data y0, noise eps (B, A, K, 2) and t (B,) in [0, 1]."""
    ab = alpha_bar(t)[:, None, None, None]
    return ab.sqrt() * y0 + (1 - ab).sqrt() * eps


def clean_estimate(x: torch.Tensor, eps_hat: torch.Tensor, t: torch.Tensor | float) -> torch.Tensor:
    tt = t if isinstance(t, torch.Tensor) else torch.tensor(float(t))
    ab = alpha_bar(tt)
    if ab.ndim:
        ab = ab[:, None, None, None]
    return (x - (1 - ab).sqrt() * eps_hat) / ab.sqrt()


def eps_loss(eps_hat: torch.Tensor, eps: torch.Tensor, loss_mask: torch.Tensor) -> torch.Tensor:
    """Masked mean of ||eps_hat - eps||^2; loss_mask (B, A, K)."""
    err = ((eps_hat - eps) ** 2).sum(-1)
    return (err * loss_mask).sum() / loss_mask.sum().clamp(min=1)


def train_time(batch: int, steps: int, generator: torch.Generator | None = None) -> torch.Tensor:
    """Discrete training times i / T for i uniform in 1..T, as (B,) floats in (0, 1]."""
    i = torch.randint(1, steps + 1, (batch,), generator=generator)
    return i.float() / steps


def sample(eps_model: Callable[[torch.Tensor, float], torch.Tensor], z: torch.Tensor, steps: int,
           guide: Guide | None = None, eta: float = 0.0, generator: torch.Generator | None = None,
           x0_clip: float | None = X0_CLIP) -> torch.Tensor:
    """From t = 1 to 0 in ``steps`` evaluations: DDIM (``eta`` 0) or DDPM ancestral (``eta`` 1).

    ``generator`` draws the per-step noise when ``eta`` > 0; guidance and ``x0_clip`` (None: no
    clipping) as in the module doc.
    """
    x = z
    ts = torch.linspace(1.0, 0.0, steps + 1)
    for s in range(steps):
        t, t_next = float(ts[s]), float(ts[s + 1])
        ab = float(alpha_bar(torch.tensor(t)))
        ab_next = float(alpha_bar(torch.tensor(t_next))) if t_next > 0 else 1.0
        eps = eps_model(x, t)
        if guide is not None:
            x0 = (x - math.sqrt(1 - ab) * eps) / math.sqrt(ab)
            eps = eps + math.sqrt(1 - ab) * guide(x0, math.sqrt(ab))
        x0 = (x - math.sqrt(1 - ab) * eps) / math.sqrt(ab)
        if x0_clip is not None:
            x0 = x0.clamp(-x0_clip, x0_clip)
            eps = (x - math.sqrt(ab) * x0) / math.sqrt(1 - ab)
        sig = eta * math.sqrt((1 - ab_next) / (1 - ab) * (1 - ab / ab_next)) if eta > 0.0 else 0.0
        x = math.sqrt(ab_next) * x0 + math.sqrt(max(1 - ab_next - sig * sig, 0.0)) * eps
        if sig > 0.0:
            x = x + sig * torch.randn(x.shape, generator=generator)
    return x
