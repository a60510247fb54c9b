"""Tracker ``ground_truth``: the simulator's detections, turned into tracks with histories.

Parameters (``stack.tracker.params``):

| name | type | default | unit | meaning |
|---|---|---|---|---|
| ``position_std`` | float >= 0 | 0.01 | m | standard deviation reported in the position covariance |
| ``velocity_std`` | float >= 0 | 0.05 | m/s | standard deviation reported in the velocity covariance |

Detections arrive in the planning frame of their cycle, which moves with the robot. Histories are
therefore kept in the WORLD frame (``observation.frame.points_to_world``) and re-expressed in the
current planning frame every cycle. A history holds ``context.history_steps`` samples spaced by
``context.control_period`` (one per update); a new id gets a short history (``history_valid``
False for the missing samples, which repeat the oldest known position); an id not detected in
this cycle is dropped. A detections message whose stamp did not advance is stale: no history
sample is added and the tracks keep that older stamp (so the loop's watchdog sees the staleness).
Clock problems are rejected, not absorbed (SAFETY.md rule 6): ``ClockError`` on an observation
stamp that does not increase, a detections stamp that goes back or lies in the future, or a
non-finite stamp.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Mapping
from typing import Any

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from jppd_core.errors import ClockError, TrackerFailure
from jppd_core.interfaces import ComponentContext, Tracker
from jppd_core.types import Observation, Tracks


class GroundTruthParams(BaseModel):
    """Parameters of ``ground_truth`` (see the module table)."""

    model_config = ConfigDict(extra="forbid", frozen=True, strict=True)

    position_std: float = Field(0.01, ge=0, allow_inf_nan=False)  # [m]
    velocity_std: float = Field(0.05, ge=0, allow_inf_nan=False)  # [m/s]


def history_array(pasts: list[deque[np.ndarray]], H: int) -> tuple[np.ndarray, np.ndarray]:
    """(N, H, 2) histories and (N, H) validity from N non-empty deques of world positions (2,),
    oldest first: each row ends with its L positions, the oldest repeated before them (invalid).

    One array of all rows at once (copies of the same values as a row-by-row fill).
    """
    rows: list[np.ndarray] = []
    lengths = []
    for past in pasts:
        rows.extend([past[0]] * (H - len(past)))
        rows.extend(past)
        lengths.append(len(past))
    history = np.array(rows, dtype=np.float64).reshape(len(pasts), H, 2)
    valid = np.arange(H)[None, :] >= (H - np.array(lengths, dtype=np.int64))[:, None]
    return history, valid


class GroundTruthTracker(Tracker):
    """Perfect-association tracker over ``Observation.detections`` (already line-of-sight limited)."""

    def __init__(self, context: ComponentContext, params: GroundTruthParams | Mapping[str, Any] | None = None):
        super().__init__(context)
        self.params = GroundTruthParams.model_validate(params if params is not None else {})
        self.reset(0)

    @classmethod
    def from_params(cls, params: Mapping[str, Any], context: ComponentContext) -> "GroundTruthTracker":
        return cls(context, params)

    def reset(self, seed: int) -> None:
        self._history: dict[int, deque[np.ndarray]] = {}  # id -> world positions (2,) [m]
        self._current: dict[int, tuple[np.ndarray, np.ndarray, float, str]] = {}  # world pos, vel, r, class
        self._last_stamp: float | None = None
        self._last_detection_stamp: float | None = None

    def _check_clock(self, observation: Observation) -> None:
        stamp, dstamp = float(observation.stamp), float(observation.detections.stamp)
        if not (math.isfinite(stamp) and math.isfinite(dstamp)):
            raise ClockError(f"ground_truth: non-finite stamp (observation {stamp}, detections {dstamp})")
        if self._last_stamp is not None and stamp <= self._last_stamp:
            raise ClockError(
                f"ground_truth: observation stamp {stamp!r} s does not increase "
                f"(previous {self._last_stamp!r} s)"
            )
        if dstamp > stamp + 1e-9:
            raise ClockError(f"ground_truth: detections stamp {dstamp!r} s is after the observation's {stamp!r} s")
        if self._last_detection_stamp is not None and dstamp < self._last_detection_stamp:
            raise ClockError(
                f"ground_truth: detections stamp {dstamp!r} s goes back "
                f"(previous {self._last_detection_stamp!r} s)"
            )

    def _ingest(self, observation: Observation) -> None:
        det, frame = observation.detections, observation.frame
        ok = (
            np.all(np.isfinite(det.positions), axis=1)
            & np.all(np.isfinite(det.velocities), axis=1)
            & np.isfinite(det.radii)
        )
        ids = det.ids[ok]
        if len(np.unique(ids)) != len(ids):
            raise TrackerFailure(f"ground_truth: duplicate detection ids {sorted(ids.tolist())}")
        positions = frame.points_to_world(det.positions[ok])
        velocities = frame.vectors_to_world(det.velocities[ok])
        radii = det.radii[ok]
        classes = [c for c, keep in zip(det.classes, ok, strict=True) if keep] if det.classes else ["unknown"] * len(ids)
        history: dict[int, deque[np.ndarray]] = {}
        current: dict[int, tuple[np.ndarray, np.ndarray, float, str]] = {}
        for i, pid in enumerate(ids.tolist()):
            past = self._history.get(pid, deque(maxlen=self.context.history_steps))
            past.append(positions[i])
            history[pid] = past
            current[pid] = (positions[i], velocities[i], float(radii[i]), classes[i])
        self._history, self._current = history, current
        self._last_detection_stamp = float(det.stamp)

    def _update(self, observation: Observation) -> Tracks:
        self._check_clock(observation)
        self._last_stamp = float(observation.stamp)
        if self._last_detection_stamp is None or observation.detections.stamp > self._last_detection_stamp:
            self._ingest(observation)
        H = self.context.history_steps
        frame = observation.frame
        ids = sorted(self._current)
        if not ids:
            return Tracks.empty(float(self._last_detection_stamp or observation.detections.stamp), H,
                                self.context.control_period)
        history, valid = history_array([self._history[pid] for pid in ids], H)
        p_var, v_var = self.params.position_std**2, self.params.velocity_std**2
        return Tracks(
            stamp=float(self._last_detection_stamp),
            ids=np.array(ids, np.int64),
            positions=frame.points_to_frame(np.array([self._current[i][0] for i in ids])),
            velocities=frame.vectors_to_frame(np.array([self._current[i][1] for i in ids])),
            radii=np.array([self._current[i][2] for i in ids]),
            covariances=np.tile(np.diag([p_var, p_var, v_var, v_var]), (len(ids), 1, 1)),
            history=frame.points_to_frame(history),
            history_valid=valid,
            history_dt=self.context.control_period,
            classes=tuple(self._current[i][3] for i in ids),
        )
