"""Conditional flow matching over the joint tensor: interpolation, loss, clean estimate, samplers.

Convention (the paper's): ``Y_rho = (1 - rho) Z + rho Y0``; rho = 0 is noise, rho = 1 is data;
the target field is ``Y0 - Z``. (With a diffusers-style sigma = 1 - rho the field flips sign, and
so would the guidance term.) The clean estimate is ``Y0_hat = Y_rho + (1 - rho) v``.

A sampler integrates rho from 0 to 1 in S steps. ``guide(y0_hat, rho) -> (B, A, K, 2)`` returns the
guidance term already scaled (``lambda(rho) * grad U``, in the normalised units of Y), which is
subtracted from the field: ``v~ = v - guide``.
"""

from __future__ import annotations

from collections.abc import Callable

import torch

Field = Callable[[torch.Tensor, float], torch.Tensor]  # (y, rho) -> v
Guide = Callable[[torch.Tensor, float], torch.Tensor]  # (y0_hat, rho) -> scaled gradient


def interpolate(y0: torch.Tensor, z: torch.Tensor, rho: torch.Tensor) -> torch.Tensor:
    """Y_rho for data y0 and noise z (B, A, K, 2), rho (B,)."""
    r = rho[:, None, None, None]
    return (1 - r) * z + r * y0


def clean_estimate(y: torch.Tensor, v: torch.Tensor, rho: torch.Tensor | float) -> torch.Tensor:
    """Y0_hat = Y_rho + (1 - rho) v."""
    r = rho[:, None, None, None] if isinstance(rho, torch.Tensor) else rho
    return y + (1 - r) * v


def flow_loss(v: torch.Tensor, y0: torch.Tensor, z: torch.Tensor, loss_mask: torch.Tensor) -> torch.Tensor:
    """Masked mean of ||v - (y0 - z)||^2 over present (agent, step) entries; loss_mask (B, A, K)."""
    err = ((v - (y0 - z)) ** 2).sum(-1)
    return (err * loss_mask).sum() / loss_mask.sum().clamp(min=1)


def guidance_scale(rho: float, lambda_max: float, rho0: float) -> float:
    """lambda(rho) = lambda_max * clip((rho - rho0) / (1 - rho0), 0, 1); 0 for rho < rho0."""
    if rho0 >= 1.0:
        return 0.0
    return lambda_max * min(max((rho - rho0) / (1.0 - rho0), 0.0), 1.0)


def sample(field: Field, z: torch.Tensor, steps: int, method: str = "euler",
           guide: Guide | None = None, rho_start: float = 0.0) -> torch.Tensor:
    """Integrate dY/drho = v~(Y, rho) from ``rho_start`` to 1 in ``steps`` network evaluations.

    ``method``: ``euler`` (one evaluation per step) or ``midpoint`` / ``heun`` (second order, two
    evaluations per step, so ``steps // 2`` steps at equal evaluations; Heun's last step is an
    Euler step, as in Karras et al. 2022, since its corrector would evaluate at rho = 1, so it
    takes ``(steps + 1) // 2`` steps). ``rho_start`` > 0 starts from a partially noised state
    (warm start).
    """

    def guided(y: torch.Tensor, rho: float) -> torch.Tensor:
        v = field(y, rho)
        if guide is not None:
            v = v - guide(clean_estimate(y, v, rho), rho)
        return v

    y = z
    if method == "euler":
        n = steps
        h = (1.0 - rho_start) / n
        for s in range(n):
            rho = rho_start + s * h
            y = y + h * guided(y, rho)
        return y
    if method not in ("midpoint", "heun"):
        raise ValueError(f"unknown ODE method {method!r}; expected euler, midpoint or heun")
    n = max(steps // 2 if method == "midpoint" else (steps + 1) // 2, 1)
    h = (1.0 - rho_start) / n
    for s in range(n):
        rho = rho_start + s * h
        v1 = guided(y, rho)
        if method == "midpoint":
            y = y + h * guided(y + 0.5 * h * v1, rho + 0.5 * h)
        elif s == n - 1:
            y = y + h * v1
        else:
            v2 = guided(y + h * v1, rho + h)
            y = y + 0.5 * h * (v1 + v2)
    return y


StepField = Callable[[torch.Tensor, float, float], torch.Tensor]  # (y, rho, d) -> mean field over [rho, rho + d]
ScaledGuide = Callable[[torch.Tensor, float, float], torch.Tensor]  # (y0_hat, rho, lambda) -> lambda * grad U


def matched_guidance_scales(steps: int, lambda_max: float, rho0: float, reference_steps: int = 10) -> list[float]:
    """lambda per step of a ``steps``-step sampler that applies the guidance of the ``reference_steps``
    Euler flow: step s (rho in [s/S, (s+1)/S)) takes the sum of the reference's ``h_ref lambda(rho_j)``
    over the reference steps j that start inside it, divided by its own h = 1/S, so the summed
    guidance (sum of h lambda) is the reference's whatever S (1.0 at lambda_max 5, rho0 0.5)."""
    h_ref, h = 1.0 / reference_steps, 1.0 / steps
    scales = [0.0] * steps
    for j in range(reference_steps):
        s = min(int(j * steps // reference_steps), steps - 1)  # the step that holds rho_j = j h_ref, exactly
        scales[s] += h_ref * guidance_scale(j * h_ref, lambda_max, rho0) / h
    return scales


def sample_shortcut(field: StepField, z: torch.Tensor, steps: int, guide: ScaledGuide | None = None,
                    scales: list[float] | None = None) -> torch.Tensor:
    """Integrate a shortcut model from rho = 0 to 1 in ``steps`` jumps of d = 1 / steps, one network
    evaluation each: ``Y <- Y + d (u(Y, rho, d) - guide)``. ``guide(y0_hat, rho, lambda)`` is taken at
    the clean estimate ``Y + (1 - rho) u`` (on the last step, the step's own end point) with
    ``scales[s]`` (``matched_guidance_scales``); a step whose scale is 0 evaluates no guidance."""
    if steps < 1:
        raise ValueError(f"steps must be >= 1 (found {steps})")
    if scales is not None and len(scales) != steps:
        raise ValueError(f"{len(scales)} guidance scales for {steps} steps")
    d = 1.0 / steps
    y = z
    for s in range(steps):
        rho = s * d
        u = field(y, rho, d)
        lam = scales[s] if scales is not None else 0.0
        if guide is not None and lam != 0.0:
            u = u - guide(clean_estimate(y, u, rho), rho, lam)
        y = y + d * u
    return y
