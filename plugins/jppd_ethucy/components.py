"""The ETH/UCY protocol rows as closed-loop predictor components (``ethucy_<row>``).

Each learned row of ``models.MODELS`` but the real-only ``jppd`` (no shipped checkpoint; ``@``
written ``_``: ``ethucy_social_lstm``, ``ethucy_jppd_finetune``, ...) is registered by ``plugin.py`` as a ``predictor``: it runs the
row's checkpoint on the tracker's histories and returns its samples at the control period.

Parameters (``stack.predictor.params``):

| key | default | meaning |
|---|---|---|
| ``checkpoint`` | null | a checkpoint path, or a file name in the checkpoint folders (``jppd_core.checkpoints``); null: the shipped one of the UNIV fold (training scenes biwi_eth, biwi_hotel, crowds_zara03, uni_examples; the zero-shot rows: ``<row>@zero_shot__synthetic.pt``) |
| ``samples`` | 20 | M samples, equally weighted |

Adapter (an approximation of the protocol's input, not the protocol): the rows were trained on
8 positions 0.4 s apart (3.2 s). Each track's history (H samples, ``history_dt`` apart) is
interpolated linearly at t = -2.8, -2.4, ..., 0 s; before its oldest valid sample it is
extrapolated backward at the track's current velocity. All tracks of one cycle form one group
of co-present people (the rows' neighbours). The 12 predicted positions (0.4 to 4.8 s) are
interpolated linearly, from the current position, at the control period's K steps; beyond
4.8 s the last predicted step's velocity is held.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from jppd_core.checkpoints import find_checkpoint
from jppd_core.errors import PredictorFailure
from jppd_core.interfaces import ComponentContext, Predictor
from jppd_core.types import Forecast, Observation, Tracks

from .windows import OBS_STEPS, PRED_STEPS, ObservedWindows

PROTOCOL_DT = 0.4  # [s] between the rows' steps
DEFAULT_TRAIN_SCENES = ("biwi_eth", "biwi_hotel", "crowds_zara03", "uni_examples")  # the shipped UNIV fold
# Every learned row with a shipped default checkpoint: the real-only ``jppd`` row ships none (with
# no robot in the data it is ``diffusion_predictor`` under the joint role tag, docs/ethucy.md).
LEARNED_ROWS = ("social_lstm", "social_lstm_mean", "diffusion_predictor",
                *(f"{m}@{r}" for m in ("diffusion_predictor", "jppd") for r in ("zero_shot", "mmd", "finetune")))


class EthucyPredictorParams(BaseModel):
    """Parameters of every ``ethucy_<row>`` predictor (table in the module docstring)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    checkpoint: str | None = None
    samples: int = Field(20, ge=1)


def component_name(row: str) -> str:
    """``jppd@finetune`` -> ``ethucy_jppd_finetune``."""
    return "ethucy_" + row.replace("@", "_")


def default_checkpoint(row: str) -> str:
    """The shipped file name of ``row`` for the UNIV fold (zero-shot rows: the synthetic one)."""
    stem = "social_lstm" if row.startswith("social_lstm") else row
    scenes = "synthetic" if row.endswith("@zero_shot") else "+".join(sorted(DEFAULT_TRAIN_SCENES))
    return f"{stem}__{scenes}.pt"


def resample_history(tracks: Tracks, steps: int = OBS_STEPS, dt: float = PROTOCOL_DT) -> np.ndarray:
    """(N, steps, 2) [m] each track's positions at t = -(steps - 1) dt, ..., 0 s (module docstring)."""
    n, h = tracks.history.shape[:2]
    want = dt * np.arange(-(steps - 1), 1)  # (steps,) [s]
    have = tracks.history_dt * np.arange(-(h - 1), 1)  # (H,) [s]
    out = np.empty((n, steps, 2))
    for i in range(n):
        ok = tracks.history_valid[i] if h else np.zeros(0, bool)
        t, p = (have[ok], tracks.history[i, ok]) if ok.any() else (np.zeros(1), tracks.positions[i][None])
        for d in range(2):
            out[i, :, d] = np.interp(want, t, p[:, d])
        early = want < t[0]
        out[i, early] = p[0] + (want[early] - t[0])[:, None] * tracks.velocities[i]
    out[:, -1] = tracks.positions  # t = 0 is the current position, exactly
    return out


def to_control_period(current: np.ndarray, pred: np.ndarray, dt: float, k: int) -> np.ndarray:
    """(M, N, k, 2) [m]: protocol-rate futures ``pred`` (M, N, 12, 2) at t = (1..k) dt from
    ``current`` (N, 2); the last step's velocity is held beyond the 12th."""
    knots = PROTOCOL_DT * np.arange(pred.shape[2] + 1)  # 0 .. 4.8 s
    path = np.concatenate([np.broadcast_to(current, (pred.shape[0], *current.shape))[:, :, None], pred], axis=2)
    t = dt * np.arange(1, k + 1)
    inside = np.minimum(t, knots[-1])
    j = np.clip(np.searchsorted(knots, inside, side="right") - 1, 0, len(knots) - 2)
    w = ((inside - knots[j]) / PROTOCOL_DT)[None, None, :, None]
    out = path[:, :, j] * (1 - w) + path[:, :, j + 1] * w
    v_last = (path[:, :, -1] - path[:, :, -2]) / PROTOCOL_DT  # (M, N, 2)
    return out + (t - inside)[None, None, :, None] * v_last[:, :, None]


class EthucyPredictor(Predictor):
    """One ETH/UCY protocol row run in the closed loop (module docstring)."""

    def __init__(self, context: ComponentContext, row: str, params: EthucyPredictorParams | Mapping[str, Any] | None = None):
        super().__init__(context)
        from .models import load_model_file  # torch only when built

        self.row = row
        self.params = EthucyPredictorParams.model_validate(params if params is not None else {})
        name = self.params.checkpoint or default_checkpoint(row)
        self.checkpoint = find_checkpoint(name, "jppd_ethucy", Path(__file__).resolve().parent,
                                          key="stack.predictor.params.checkpoint",
                                          hint="train one with: jppd predict-train --data DIR --scene SPLIT "
                                               f"--models {row.replace('social_lstm_mean', 'social_lstm')}")
        self.model = load_model_file(row, self.checkpoint)
        self.rng = np.random.default_rng(0)

    def reset(self, seed: int) -> None:
        self.rng = np.random.default_rng(seed)

    def _predict(self, tracks: Tracks, observation: Observation) -> Forecast:
        dt, k, m = self.context.control_period, self.context.horizon_steps, self.params.samples
        n = tracks.count
        if n == 0:
            return Forecast(stamp=tracks.stamp, ids=tracks.ids, trajectories=np.zeros((m, 0, k, 2)),
                            weights=np.full(m, 1.0 / m), dt=dt)
        history = resample_history(tracks)
        if not np.isfinite(history).all():
            raise PredictorFailure(f"{component_name(self.row)}: tracks hold non-finite positions or velocities")
        observed = ObservedWindows(history=history, scene=("tracks",) * n, frame=np.zeros(n), pid=tracks.ids.astype(float),
                                   dt=PROTOCOL_DT)
        pred = self.model.predict(observed, m, PRED_STEPS, self.rng)  # (M, N, 12, 2)
        traj = to_control_period(history[:, -1], pred, dt, k)
        if not np.isfinite(traj).all():
            raise PredictorFailure(f"{component_name(self.row)}: non-finite prediction")
        return Forecast(stamp=tracks.stamp, ids=tracks.ids, trajectories=traj, weights=np.full(m, 1.0 / m), dt=dt)
