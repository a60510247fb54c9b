"""Small ETH/UCY-format scene files for the tests (frame, id, x, y; 0.4 s between rows)."""

from __future__ import annotations

from pathlib import Path

import numpy as np


def write_walkers(directory: Path, name: str, peds: int = 3, rows: int = 24, seed: int = 0) -> Path:
    """A scene of ``peds`` walkers abreast (0.8 m apart), straight with noise, all in every frame."""
    rng = np.random.default_rng(seed)
    lines = []
    for i in range(peds):
        v = np.array([1.0 + 0.2 * rng.normal(), 0.1 * rng.normal()])
        xy = np.array([0.0, 0.8 * i]) + np.arange(rows)[:, None] * 0.4 * v + 0.02 * rng.normal(size=(rows, 2))
        lines += [f"{10.0 * k}\t{float(i + 1)}\t{x!r}\t{y!r}\n" for k, (x, y) in enumerate(xy.tolist())]
    path = directory / f"{name}.txt"
    path.write_text("".join(lines))
    return path
