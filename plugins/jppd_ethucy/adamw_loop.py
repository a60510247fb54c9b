"""The AdamW loop every ETH/UCY diffusion training shares: the native schedule, clipping, resumable state.

``run_adamw`` takes one optimiser step per call of ``batch_loss(rng, gen, mmd_rng)`` (the caller
draws its batch from ``rng`` and its noise from ``gen``; ``mmd_rng`` is for terms with their own
draws) until ``p.steps``: AdamW (``p.lr``, ``p.weight_decay``), the native warm-up + cosine
schedule (``training.loop._lr``: it reads lr, warmup and steps only), gradient norm clipped at 1.
The generators are seeded from ``seed`` (``seed * 1000``; ``mmd_rng`` ``seed * 1000 + 1``), so the
same seed and data give the same weights, and a run resumed from a saved state continues exactly.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from typing import Any

import numpy as np
import torch

from jppd_joint.training.loop import _lr

BatchLoss = Callable[[np.random.Generator, torch.Generator, np.random.Generator], tuple[torch.Tensor, dict[str, float]]]


def run_adamw(net: torch.nn.Module, p: Any, batch_loss: BatchLoss, seed: int, *,
              state: dict[str, Any] | None = None, extra_state: dict[str, Any] | None = None,
              progress: Callable[[int, dict[str, float]], None] | None = None, log_every: int = 100,
              save_state: Callable[[dict[str, Any]], None] | None = None,
              state_every: int = 500) -> list[dict[str, float]]:
    """Train ``net`` in place; return the loss parts of every step (with ``"total"``: the optimised loss).

    Args:
        p: has ``steps``, ``lr``, ``warmup``, ``weight_decay``.
        state: a state ``save_state`` wrote (resume from it), or None.
        extra_state: saved beside the loop's own state (e.g. ``sigma``).
        progress: progress(step, mean of each part over the last ``log_every`` steps).
    """
    opt = torch.optim.AdamW(net.parameters(), lr=p.lr, weight_decay=p.weight_decay)
    gen = torch.Generator().manual_seed(seed * 1000)
    rng = np.random.default_rng(seed * 1000)
    mmd_rng = np.random.default_rng(seed * 1000 + 1)
    log: list[dict[str, float]] = []
    step = 0
    if state:
        net.load_state_dict(state["model"])
        opt.load_state_dict(state["opt"])
        gen.set_state(state["gen"])
        rng.bit_generator.state = json.loads(state["np_rng"])
        mmd_rng.bit_generator.state = json.loads(state["mmd_rng"])
        log = json.loads(state["log"])
        step = int(state["step"])
    net.train()
    while step < p.steps:
        for group in opt.param_groups:
            group["lr"] = _lr(step, p)
        loss, parts = batch_loss(rng, gen, mmd_rng)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(net.parameters(), 1.0)
        opt.step()
        log.append({**parts, "total": float(loss.detach())})
        step += 1
        if progress is not None and step % log_every == 0:
            recent = log[-log_every:]
            progress(step, {k: float(np.nanmean([r.get(k, np.nan) for r in recent])) for k in recent[-1]})
        if save_state is not None and (step % state_every == 0 or step == p.steps):
            save_state({"model": net.state_dict(), "opt": opt.state_dict(), "step": step, "gen": gen.get_state(),
                        "np_rng": json.dumps(rng.bit_generator.state), "mmd_rng": json.dumps(mmd_rng.bit_generator.state),
                        "log": json.dumps(log), **(extra_state or {})})
    net.eval()
    return log


__all__ = ["BatchLoss", "run_adamw"]
