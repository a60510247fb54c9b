"""Input arrays shared by the participants' motion models (ORCA, social force)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class AgentArrays:
    """Float64 copies of a motion model's inputs with checked shapes."""

    pos: np.ndarray  # (N, 2) [m]
    vel: np.ndarray  # (N, 2) [m/s]
    rad: np.ndarray  # (N,) [m]
    pref: np.ndarray  # (N, 2) [m/s]
    vmax: np.ndarray  # (N,) [m/s]
    act: np.ndarray  # (N,) bool rows to compute

    @property
    def n(self) -> int:
        return int(self.pos.shape[0])


def agent_arrays(positions, velocities, radii, pref_velocities, max_speeds, active) -> AgentArrays:
    """Coerce and shape-check the per-agent inputs; ``active`` None means every row."""
    pos = np.asarray(positions, dtype=np.float64).reshape(-1, 2)
    n = pos.shape[0]
    return AgentArrays(
        pos=pos,
        vel=np.asarray(velocities, dtype=np.float64).reshape(n, 2),
        rad=np.asarray(radii, dtype=np.float64).reshape(n),
        pref=np.asarray(pref_velocities, dtype=np.float64).reshape(n, 2),
        vmax=np.asarray(max_speeds, dtype=np.float64).reshape(n),
        act=np.ones(n, dtype=bool) if active is None else np.asarray(active, dtype=bool).reshape(n),
    )
