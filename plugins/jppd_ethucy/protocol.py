"""The standard ETH/UCY prediction protocol (EVALUATION.md, docs/ethucy.md).

Per test split: windows of 8 observed + 12 future annotated steps (0.4 s apart) from the test
scenes, pooled; a model built from the training scenes only; minADE/minFDE over S samples (best
sample per window) and the ADE/FDE of the sample mean, averaged over windows.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from jppd_core.errors import UserError
from jppd_core.sim.recorded import load_recording

from .loader import ANNOTATION_PERIOD_S, split_files
from .checkpoint_hint import CheckpointNeeded
from .models import MODELS, ProtocolModel
from .windows import OBS_STEPS, PRED_STEPS, Windows, make_windows


@dataclass(frozen=True)
class SplitResult:
    split: str
    model: str
    test_scenes: tuple[str, ...]
    train_scenes: tuple[str, ...]
    windows: int
    samples: int
    min_ade: float
    min_fde: float
    mean_ade: float
    mean_fde: float

    def as_dict(self) -> dict:
        d = dict(self.__dict__)
        d["test_scenes"], d["train_scenes"] = list(self.test_scenes), list(self.train_scenes)
        return d


def score(pred: np.ndarray, future: np.ndarray) -> tuple[float, float, float, float]:
    """(minADE, minFDE, mean-sample ADE, mean-sample FDE) [m] of pred (S, W, K, 2) vs future (W, K, 2)."""
    if future.shape[0] == 0:
        raise UserError("no complete 20-frame window in the test scenes")
    err = np.linalg.norm(pred - future[None], axis=-1)  # (S, W, K)
    mean_err = np.linalg.norm(pred.mean(axis=0) - future, axis=-1)  # (W, K)
    return (float(err.mean(axis=2).min(axis=0).mean()), float(err[:, :, -1].min(axis=0).mean()),
            float(mean_err.mean()), float(mean_err[:, -1].mean()))


def load_predictor(data_dir: str | Path, split: str, model: str = "constant_velocity",
                   checkpoint_dir: str | Path | None = None) -> ProtocolModel:
    """The model of row ``model`` for ``split``'s training scenes (checkpoints from ``checkpoint_dir``,
    ``None``: the shipped folder).

    Raises:
        UserError: unknown model or split, malformed data, or no usable checkpoint: one line that
            names it and the exact ``jppd predict-train`` command for this data directory and split.
    """
    if model not in MODELS:
        raise UserError(f"--model {model}: unknown; expected one of {', '.join(sorted(MODELS))}")
    _, train_files = split_files(data_dir, split)
    train_recs = [load_recording(p, ANNOTATION_PERIOD_S) for p in train_files]
    try:
        return MODELS[model](train_recs, None if checkpoint_dir is None else Path(checkpoint_dir))
    except CheckpointNeeded as exc:
        raise UserError(exc.line(data_dir, split)) from None


def evaluate_split(data_dir: str | Path, split: str, model: str = "constant_velocity", samples: int = 20,
                   seed: int = 0, obs_steps: int = OBS_STEPS, pred_steps: int = PRED_STEPS,
                   checkpoint_dir: str | Path | None = None, predictor: ProtocolModel | None = None) -> SplitResult:
    """Run the protocol on one split.

    Args:
        data_dir: directory of ``<scene>.txt`` files (or of the Social-GAN ``<split>/{train,test}`` folders).
        split: eth | hotel | univ | zara1 | zara2, or a scene stem.
        model: a key of ``MODELS``.
        samples: S futures per window (best-of-S).
        seed: the model's sampling stream.
        checkpoint_dir: where the learned rows' checkpoints are (``None``: the shipped folder).
        predictor: the already loaded model (``load_predictor``), else it is loaded here.
    Raises:
        UserError: unknown model or split, malformed data, missing checkpoint.
    """
    if samples < 1:
        raise UserError(f"--samples {samples}: expected a positive integer")
    if predictor is None:
        predictor = load_predictor(data_dir, split, model, checkpoint_dir)
    test_files, train_files = split_files(data_dir, split)
    windows: Windows = make_windows([load_recording(p, ANNOTATION_PERIOD_S) for p in test_files], obs_steps, pred_steps)
    test, train = tuple(p.stem for p in test_files), tuple(p.stem for p in train_files)
    rng = np.random.default_rng(seed)
    pred = predictor.predict(windows.observed, samples, pred_steps, rng)
    if pred.shape != (samples, windows.observed.count, pred_steps, 2):
        raise UserError(f"model {model}: returned shape {pred.shape}, expected {(samples, windows.observed.count, pred_steps, 2)}")
    m = score(pred, windows.future)
    return SplitResult(split, model, test, train, windows.observed.count, samples, *m)
