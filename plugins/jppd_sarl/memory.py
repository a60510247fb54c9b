"""The replay memory: (joint state, value target) pairs in a ring, as the original's ``ReplayMemory``.

Entities are stored valid-first in ``width`` slots (the state's ``max_entities``, at least 1), so a
batch is cut to its widest scene. Targets are fixed when a pair is pushed (the original computes
``r + gamma_bar V_target(s')`` once, at the end of each episode).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import torch

from jppd_sarl.features import ENTITY_DIM, SELF_DIM


class ReplayMemory:
    """A ring of ``capacity`` pairs; the oldest are overwritten first."""

    def __init__(self, capacity: int, width: int):
        self.capacity, self.width = int(capacity), max(1, int(width))
        self.own = np.zeros((self.capacity, SELF_DIM), np.float32)
        self.entities = np.zeros((self.capacity, self.width, ENTITY_DIM), np.float32)
        self.count = np.zeros(self.capacity, np.int64)  # real entities of each state
        self.value = np.zeros(self.capacity, np.float32)
        self.size = 0
        self.head = 0  # next slot written

    def push(self, owns: np.ndarray, entities: Sequence[np.ndarray], values: np.ndarray) -> None:
        """Append pairs: ``owns`` (B, 7), ``entities`` B arrays (E_b <= width, 7), ``values`` (B,)."""
        for own, ent, value in zip(owns, entities, values):
            i = self.head
            n = len(ent)
            self.own[i] = own
            self.entities[i] = 0.0
            self.entities[i, :n] = ent
            self.count[i] = n
            self.value[i] = value
            self.head = (i + 1) % self.capacity
            self.size = min(self.size + 1, self.capacity)

    def batch(self, index: np.ndarray) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        """(own (B, 7), entities (B, W, 7), mask (B, W), value (B,)) tensors, W the widest scene's count."""
        count = self.count[index]
        w = max(1, int(count.max(initial=0)))
        mask = np.arange(w)[None, :] < count[:, None]
        return (torch.from_numpy(self.own[index]), torch.from_numpy(self.entities[index, :w]),
                torch.from_numpy(mask), torch.from_numpy(self.value[index]))

    def state(self) -> dict[str, Any]:
        """What ``load`` needs (only the filled slots are kept)."""
        n = self.size
        return {"own": torch.from_numpy(self.own[:n].copy()), "entities": torch.from_numpy(self.entities[:n].copy()),
                "count": torch.from_numpy(self.count[:n].copy()), "value": torch.from_numpy(self.value[:n].copy()),
                "size": n, "head": self.head}

    def load(self, state: dict[str, Any]) -> None:
        n = int(state["size"])
        self.own[:n] = state["own"].numpy()
        self.entities[:n] = state["entities"].numpy()
        self.count[:n] = state["count"].numpy()
        self.value[:n] = state["value"].numpy()
        self.size, self.head = n, int(state["head"])
