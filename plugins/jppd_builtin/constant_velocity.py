"""Predictor ``constant_velocity``: every participant keeps its current velocity.

Parameters (``stack.predictor.params``): none (an empty block; any key is reported as unknown).

Output: one sample (M = 1, weight 1.0) of K = ``context.horizon_steps`` steps at the control
period, ``p_k = p + v * (k + 1) * dt``, in the planning frame of the tracks.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
from pydantic import BaseModel, ConfigDict

from jppd_core.errors import PredictorFailure
from jppd_core.interfaces import ComponentContext, Predictor
from jppd_core.types import Forecast, Observation, Tracks


class ConstantVelocityParams(BaseModel):
    """``constant_velocity`` has no parameters."""

    model_config = ConfigDict(extra="forbid", frozen=True, strict=True)


class ConstantVelocityPredictor(Predictor):
    """p(t) = p + v t, one sample."""

    def __init__(self, context: ComponentContext, params: ConstantVelocityParams | Mapping[str, Any] | None = None):
        super().__init__(context)
        self.params = ConstantVelocityParams.model_validate(params if params is not None else {})

    @classmethod
    def from_params(cls, params: Mapping[str, Any], context: ComponentContext) -> "ConstantVelocityPredictor":
        return cls(context, params)

    def _predict(self, tracks: Tracks, observation: Observation) -> Forecast:
        if not (np.all(np.isfinite(tracks.positions)) and np.all(np.isfinite(tracks.velocities))):
            raise PredictorFailure("constant_velocity: tracks hold non-finite positions or velocities")
        dt = self.context.control_period
        t = dt * np.arange(1, self.context.horizon_steps + 1)  # (K,) [s]
        traj = tracks.positions[:, None, :] + tracks.velocities[:, None, :] * t[None, :, None]  # (N, K, 2)
        return Forecast(stamp=tracks.stamp, ids=tracks.ids, trajectories=traj[None], weights=np.ones(1), dt=dt)
