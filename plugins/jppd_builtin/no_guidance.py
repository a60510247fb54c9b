"""Guidance ``none``: zero cost, zero gradient (the no-guidance ablation).

Parameters (``stack.guidance.params``): none (an empty block; any key is reported as unknown).

``value_and_grad(Y)`` with ``Y`` (M, N + 1, K, 2) [m] returns ``zeros(M)`` and ``zeros_like(Y)``.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
from pydantic import BaseModel, ConfigDict

from jppd_core.interfaces import ComponentContext, Guidance


class NoGuidanceParams(BaseModel):
    """``none`` has no parameters."""

    model_config = ConfigDict(extra="forbid", frozen=True, strict=True)


class NoGuidance(Guidance):
    """A safety cost that is identically zero."""

    is_zero = True

    def __init__(self, context: ComponentContext, params: NoGuidanceParams | Mapping[str, Any] | None = None):
        super().__init__(context)
        self.params = NoGuidanceParams.model_validate(params if params is not None else {})

    @classmethod
    def from_params(cls, params: Mapping[str, Any], context: ComponentContext) -> "NoGuidance":
        return cls(context, params)

    def _value_and_grad(self, joint: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        y = np.asarray(joint, dtype=np.float64)
        if y.ndim != 4 or y.shape[-1] != 2:
            raise ValueError(f"guidance 'none': expected Y of shape (M, N + 1, K, 2), got {y.shape}")
        return np.zeros(y.shape[0]), np.zeros_like(y)
