"""Independent, named random streams derived from one episode seed.

Every source of randomness (each participant, each sensor, each fault, each component) draws from
its own stream, so removing the robot or swapping the planner shifts no other draw
(EVALUATION.md, counterfactual twin).
"""

from __future__ import annotations

import hashlib
from collections.abc import Iterable

import numpy as np


def _name_key(name: str) -> int:
    # A stable 64-bit key: Python's hash() is salted per process.
    return int.from_bytes(hashlib.sha256(name.encode()).digest()[:8], "little")


def stream_seed(episode_seed: int, name: str) -> np.random.SeedSequence:
    """The seed sequence of stream ``name`` of episode ``episode_seed``."""
    return np.random.SeedSequence(entropy=[int(episode_seed), _name_key(name)])


def stream(episode_seed: int, name: str) -> np.random.Generator:
    """A fresh generator for stream ``name`` (e.g. ``"participant/3"``, ``"sensor/lidar"``)."""
    return np.random.Generator(np.random.PCG64(stream_seed(episode_seed, name)))


def stream_int(episode_seed: int, name: str) -> int:
    """A 63-bit integer seed for stream ``name`` (for components' ``reset(seed)``)."""
    return int(stream_seed(episode_seed, name).generate_state(2, np.uint64)[0] >> np.uint64(1))


def episode_seed(seed: int, episode: int, stride: int = 200) -> int:
    """Episode seed of suite seed ``seed``, episode ``episode`` (EVALUATION.md: 200 s + e)."""
    if episode < 0 or episode >= stride:
        raise ValueError(f"episode index {episode} outside [0, {stride})")
    return stride * seed + episode


def describe_episode_seeds(seeds: Iterable[int], episodes: int, strides: Iterable[int] = (200,)) -> str:
    """The episode seeds a run will play, in words, printed before it starts.

    ``"suite seed 4: episode seeds 800-849"``; with several seeds they are joined by ``"; "``,
    with several strides (families of one suite may differ) each stride's range is given.
    """
    strides = sorted(set(strides))
    parts = []
    for s in seeds:
        ranges = []
        for stride in strides:
            lo, hi = episode_seed(s, 0, stride), episode_seed(s, episodes - 1, stride)
            ranges.append(str(lo) if lo == hi else f"{lo}-{hi}")
        parts.append(f"suite seed {s}: episode seed{'s' if episodes > 1 or len(ranges) > 1 else ''} "
                     f"{', '.join(dict.fromkeys(ranges))}")
    return "; ".join(parts)
