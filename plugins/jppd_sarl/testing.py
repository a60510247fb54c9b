"""A small untrained SARL checkpoint for tests (the conformance kit builds ``sarl`` from it while no
trained ``sarl.pt`` is shipped)."""

from __future__ import annotations

from pathlib import Path

import torch

from jppd_sarl.checkpoint import save_checkpoint
from jppd_sarl.network import SarlValueNetwork
from jppd_sarl.sarl_config import NetworkConfig, SarlConfig, StateConfig

TINY = SarlConfig(state=StateConfig(max_humans=3, max_static=2),
                  network=NetworkConfig(mlp1=(16, 8), mlp2=(8, 8), attention=(8,), mlp3=(16,)))


def tiny_checkpoint(path: str | Path, seed: int = 0) -> Path:
    """Write (once) an untrained network of ``TINY`` at ``path`` with its ``.sha256``; returns the path."""
    path = Path(path)
    if not path.is_file():
        torch.manual_seed(seed)
        save_checkpoint(path, SarlValueNetwork(TINY.network), TINY, {"note": "untrained, for tests"})
    return path
