"""Predictor registry of the ETH/UCY protocol: name -> factory(training trajectories) -> model.

A factory receives the training folds' tracks (never the test scenes') and returns a model with
``predict(observed, samples, rng) -> (S, W, K, 2)`` [m]. To add a row (``jppd``,
``diffusion_predictor``, ``social_lstm``), register a factory in ``MODELS``; training budgets and
checkpoints belong to that factory.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Protocol

import numpy as np

from jppd_core.sim.recorded import Recording

from .windows import ObservedWindows, backward_velocity


class ProtocolModel(Protocol):
    deterministic: bool

    def predict(self, observed: ObservedWindows, samples: int, horizon: int,
                rng: np.random.Generator) -> np.ndarray:
        """(S, W, K, 2) [m] sampled futures of every window."""
        ...


class ConstantVelocity:
    """Every pedestrian keeps the last backward-difference velocity of its history."""

    deterministic = True

    def predict(self, observed: ObservedWindows, samples: int, horizon: int,
                rng: np.random.Generator) -> np.ndarray:
        v = backward_velocity(observed.history, observed.dt)[:, -1]  # (W, 2)
        steps = observed.dt * np.arange(1, horizon + 1)
        pred = observed.history[:, -1][:, None] + steps[None, :, None] * v[:, None]
        return np.broadcast_to(pred, (samples, *pred.shape)).copy()


Factory = Callable[[list[Recording]], ProtocolModel]


def _social_lstm(train: list[Recording]) -> ProtocolModel:
    from .social_lstm import social_lstm_factory  # torch is imported only when this row is asked for

    return social_lstm_factory(train)


def _social_lstm_mean(train: list[Recording]) -> ProtocolModel:
    from .social_lstm import social_lstm_factory

    return social_lstm_factory(train, mean_rollout=True)


def _diffusion_predictor(train: list[Recording]) -> ProtocolModel:
    from .diffusion_rows import diffusion_factory  # torch only when asked for

    return diffusion_factory(train, "diffusion_predictor")


def _jppd(train: list[Recording]) -> ProtocolModel:
    from .diffusion_rows import diffusion_factory

    return diffusion_factory(train, "jppd")


MODELS: dict[str, Factory] = {
    "constant_velocity": lambda train: ConstantVelocity(),
    # Checkpoint per training set (plugins/jppd_ethucy/checkpoints/), trained by
    # benchmarks/train_ethucy_predictor.py; sampling rollout (S joint samples) / mean rollout.
    "social_lstm": _social_lstm,
    "social_lstm_mean": _social_lstm_mean,
    # Retrained at H = 8, K = 12, 0.4 s with the robot row absent (diffusion_rows.py); checkpoint
    # per training set, trained by benchmarks/train_ethucy_diffusion.py.
    "diffusion_predictor": _diffusion_predictor,  # BLADE stage 1 (predictor role)
    "jppd": _jppd,  # the participant rows of the joint model (joint role, robot row masked)
}


def _regime_row(name: str) -> Factory:
    def factory(train: list[Recording]) -> ProtocolModel:
        from .regimes import regime_factory  # torch only when asked for

        return regime_factory(train, name)

    return factory


# The domain-correction regimes of the diffusion rows (regimes.py): trained on synthetic episodes
# (zero_shot), + an MMD term against unlabelled real training-scene tracks (mmd), or fine-tuned on
# them (finetune); benchmarks/train_ethucy_regimes.py trains each.
MODELS.update({f"{m}@{r}": _regime_row(f"{m}@{r}") for m in ("diffusion_predictor", "jppd")
               for r in ("zero_shot", "mmd", "finetune")})
