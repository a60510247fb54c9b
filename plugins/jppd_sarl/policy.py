"""SARL's decision: the value of every action by one-step lookahead, and the choice among them.

``Q(s, a) = R(s, a) + gamma_bar V(s'_a)`` for the next joint state ``s'_a`` of each action
(``features.propagate``: constant-velocity entities, the robot after its acceleration limit), and
``R(s, a)`` alone for an action that collides or reaches the goal. The greedy action maximises it
(the first of equals: the stop action wins a tie); training explores epsilon-greedily around it.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch

from jppd_sarl.features import ENTITY_DIM, Lookahead, Scene, action_set, discount, propagate
from jppd_sarl.network import SarlValueNetwork
from jppd_sarl.sarl_config import SarlConfig


def pad_entities(entities: Sequence[np.ndarray], width: int | None = None) -> tuple[torch.Tensor, torch.Tensor]:
    """Entity states of B scenes (each (E_b, 7)) as ((B, W, 7) float32, mask (B, W) bool), W =
    ``width`` or the largest E_b, at least 1 (a scene without entities is all padding)."""
    w = max(1, width if width is not None else max((len(e) for e in entities), default=0))
    out = np.zeros((len(entities), w, ENTITY_DIM), np.float32)
    mask = np.zeros((len(entities), w), bool)
    for i, e in enumerate(entities):
        out[i, : len(e)] = e
        mask[i, : len(e)] = True
    return torch.from_numpy(out), torch.from_numpy(mask)


class SarlPolicy:
    """A value network with the config it was trained with."""

    def __init__(self, net: SarlValueNetwork, config: SarlConfig):
        self.net, self.config = net, config
        self._actions: dict[float, np.ndarray] = {}

    def actions(self, v_pref: float) -> np.ndarray:
        """(A, 2) [m/s] the action set at this preferred speed (rotated frame; computed once)."""
        got = self._actions.get(v_pref)
        if got is None:
            got = self._actions[v_pref] = action_set(v_pref, self.config.state)
        return got

    @torch.no_grad()
    def action_values(self, scene: Scene, dt: float) -> tuple[Lookahead, np.ndarray]:
        """(the lookahead of every action, Q (A,)) of one scene; ``dt`` [s] is the decision period."""
        look = propagate(scene, self.actions(scene.v_pref), dt, self.config.reward)
        n_a, n_e = look.entities.shape[:2]
        if n_e:
            ent, mask = torch.from_numpy(look.entities), torch.ones((n_a, n_e), dtype=torch.bool)
        else:
            ent, mask = torch.zeros((n_a, 1, ENTITY_DIM)), torch.zeros((n_a, 1), dtype=torch.bool)
        self.net.eval()
        v = self.net(torch.from_numpy(look.own), ent, mask).double().numpy()
        gamma_bar = discount(dt, scene.v_pref, self.config.reward)
        return look, look.reward + np.where(look.terminal, 0.0, gamma_bar * v)

    def choose(self, scene: Scene, dt: float, epsilon: float = 0.0,
               rng: np.random.Generator | None = None) -> tuple[int, float]:
        """(action index, its Q) greedily, or with probability ``epsilon`` a uniformly drawn action
        (from ``rng``; the draw is made only when ``epsilon > 0``, so greedy play draws nothing)."""
        if epsilon > 0.0:
            assert rng is not None, "epsilon-greedy needs a generator"
            if rng.random() < epsilon:
                return int(rng.integers(len(self.actions(scene.v_pref)))), float("nan")
        _, q = self.action_values(scene, dt)
        best = int(np.argmax(q))
        return best, float(q[best])

    @torch.no_grad()
    def state_values(self, owns: np.ndarray, entities: Sequence[np.ndarray]) -> np.ndarray:
        """V (B,) of B joint states: ``owns`` (B, 7), ``entities`` each (E_b, 7)."""
        if len(owns) == 0:
            return np.zeros(0)
        ent, mask = pad_entities(entities)
        self.net.eval()
        return self.net(torch.from_numpy(np.asarray(owns, np.float32)), ent, mask).double().numpy()
