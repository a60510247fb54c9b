"""Predictor registry of the ETH/UCY protocol: name -> factory(training trajectories) -> model.

A factory receives the training folds' tracks (never the test scenes') and the checkpoint folder
(``None``: the shipped one) and returns a model with ``predict(observed, samples, horizon, rng)
-> (S, W, K, 2)`` [m]. To add a row, register a factory in ``MODELS``; training budgets and
checkpoints belong to that factory (``jppd predict-train`` trains them, ``train_fold.py``).
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Protocol

import numpy as np

from jppd_core.errors import UserError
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


# factory(training recordings, checkpoint folder or None for the shipped one) -> model
Factory = Callable[..., ProtocolModel]


def _social_lstm(train: list[Recording], checkpoint_dir: Path | None = None) -> ProtocolModel:
    from .social_lstm import social_lstm_factory  # torch is imported only when this row is asked for

    return social_lstm_factory(train, checkpoint_dir)


def _social_lstm_mean(train: list[Recording], checkpoint_dir: Path | None = None) -> ProtocolModel:
    from .social_lstm import social_lstm_factory

    return social_lstm_factory(train, checkpoint_dir, mean_rollout=True)


def _diffusion_row(name: str) -> Factory:
    def factory(train: list[Recording], checkpoint_dir: Path | None = None) -> ProtocolModel:
        from .diffusion_rows import diffusion_factory  # torch only when asked for

        return diffusion_factory(train, name, checkpoint_dir)

    return factory


def _regime_row(name: str) -> Factory:
    def factory(train: list[Recording], checkpoint_dir: Path | None = None) -> ProtocolModel:
        from .regimes import regime_factory  # torch only when asked for

        return regime_factory(train, name, checkpoint_dir)

    return factory


MODELS: dict[str, Factory] = {
    "constant_velocity": lambda train, checkpoint_dir=None: ConstantVelocity(),
    # Checkpoint per training set (plugins/jppd_ethucy/checkpoints/ or --checkpoint-dir), trained by
    # `jppd predict-train --models social_lstm`; sampling rollout (S joint samples) / mean rollout.
    "social_lstm": _social_lstm,
    "social_lstm_mean": _social_lstm_mean,
    # Retrained at H = 8, K = 12, 0.4 s with the robot row absent (diffusion_rows.py); checkpoint
    # per training set, trained by `jppd predict-train --models diffusion_predictor,jppd`.
    "diffusion_predictor": _diffusion_row("diffusion_predictor"),  # BLADE stage 1 (predictor role)
    "jppd": _diffusion_row("jppd"),  # the participant rows of the joint model (joint role, robot row masked)
}
# The domain-correction regimes of the diffusion rows (regimes.py): trained on synthetic episodes
# (zero_shot), + an MMD term against unlabelled real training-scene tracks (mmd), or fine-tuned on
# them (finetune); `jppd predict-train --models <model>@<regime>` trains each.
MODELS.update({f"{m}@{r}": _regime_row(f"{m}@{r}") for m in ("diffusion_predictor", "jppd")
               for r in ("zero_shot", "mmd", "finetune")})


def load_model_file(name: str, path: str | Path) -> ProtocolModel:
    """Row ``name`` (a key of ``MODELS`` other than constant_velocity) from the checkpoint file
    ``path``, verified (sha256, config, role, regime) but not matched to any training scenes:
    what the closed-loop components (``components.py``) run.

    Raises:
        UserError: unknown row, or a checkpoint that fails verification (naming the file).
    """
    if name in ("social_lstm", "social_lstm_mean"):
        from .social_lstm import SocialLSTMPredictor, load_checkpoint

        net, _ = load_checkpoint(path)
        return SocialLSTMPredictor(net, mean_rollout=name == "social_lstm_mean")
    from . import diffusion_rows as dr
    from . import regimes as rg

    if name in dr.ROLES:
        net, params, _ = dr.load_row(path, name)
    elif "@" in name:
        model, regime = rg.parse_name(name)
        net, params, _ = rg.load_regime(path, model, regime)
    else:
        raise UserError(f"{name}: not a learned ETH/UCY row; expected one of {', '.join(sorted(set(MODELS) - {'constant_velocity'}))}")
    return dr.DiffusionRow(net, params.sampler_steps, params.method, params.threads)
