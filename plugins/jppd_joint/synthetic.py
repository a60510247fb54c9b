"""Tiny synthetic episodes in the ``jppd data generate`` format (docs/data.md), for tests.

The robot drives at constant speed toward its goal; participants walk straight lines; two walls
bound a corridor. Not training data for a shipped model: it only exercises the pipeline.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np


def synthetic_episode(seed: int, steps: int = 60, participants: int = 4, dt: float = 0.1) -> dict[str, np.ndarray]:
    """One episode's arrays (world frame), keys as docs/data.md."""
    rng = np.random.default_rng(seed)
    t = np.arange(steps + 1) * dt
    start, goal = np.array([0.0, 0.0]), np.array([8.0, rng.uniform(-1, 1)])
    heading = np.arctan2(goal[1] - start[1], goal[0] - start[0])
    v = 0.8 * np.array([np.cos(heading), np.sin(heading)])
    robot = start + t[:, None] * v
    p0 = np.stack([rng.uniform(1, 8, participants), rng.uniform(-1.5, 1.5, participants)], -1)
    pv = rng.normal(0, 0.5, (participants, 2))
    ppos = p0[None] + t[:, None, None] * pv[None]
    return {
        "times": t, "control_period": np.float64(dt),
        "robot_pos": robot.astype(np.float32), "robot_vel": np.repeat(v[None], steps + 1, 0).astype(np.float32),
        "robot_heading": np.full(steps + 1, heading, np.float32),
        "goal": goal, "robot_radius": np.float64(0.2), "max_speed": np.float64(1.0), "max_accel": np.float64(1.5),
        "holonomic": np.bool_(True),
        "part_pos": ppos.astype(np.float32), "part_vel": np.repeat(pv[None], steps + 1, 0).astype(np.float32),
        "part_active": np.ones((steps + 1, participants), bool), "part_visible": np.ones((steps + 1, participants), bool),
        "part_radii": np.full(participants, 0.25, np.float32), "part_class": np.zeros(participants, np.int8),
        "static_segments": np.array([[[-2, -2.5], [12, -2.5]], [[-2, 2.5], [12, 2.5]]], np.float32),
        "static_discs": np.zeros((0, 3), np.float32),
    }


SYNTHETIC = "synthetic"  # the manifest's simulator field: made by no simulator, never stale


def write_synthetic_dataset(out: str | Path, episodes: int = 8, seed: int = 1000, **kw) -> Path:
    """Write ``episodes`` synthetic episodes and their manifest into ``out``."""
    out = Path(out)
    (out / "episodes").mkdir(parents=True, exist_ok=True)
    lines = []
    for i in range(episodes):
        ep = synthetic_episode(seed + i, **kw)
        name = f"episodes/{i:06d}.npz"
        np.savez(out / name, **ep)
        lines.append(json.dumps({"index": i, "file": name, "scenario": "synthetic", "family": "synthetic",
                                 "simulator": SYNTHETIC, "episode_seed": seed + i,
                                 "expert": "constant_velocity"}))
    (out / "manifest.jsonl").write_text("\n".join(lines) + "\n")
    return out
