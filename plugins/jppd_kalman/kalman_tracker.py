"""Tracker ``kalman``: LiDAR scan -> disc detections -> constant-velocity Kalman tracks.

Parameters (``stack.tracker.params``):

| name | type | default | unit | meaning |
|---|---|---|---|---|
| ``process_noise`` | float > 0 | 0.5 | m^2/s^3 | white-acceleration spectral density per axis |
| ``measurement_std`` | float > 0 | 0.08 | m | standard deviation of a detected centre |
| ``initial_velocity_std`` | float > 0 | 1.5 | m/s | velocity standard deviation of a new track |
| ``gate`` | float > 0 | 9.21 | - | squared Mahalanobis gate (chi-square, 2 dof, 99 %) |
| ``n_birth`` | int >= 1 | 3 | - | consecutive hits that confirm a tentative track |
| ``m_delete`` | int >= 1 | 10 | - | consecutive missed scans that delete a confirmed track |
| ``recover_distance`` | float >= 0 | 0.8 | m | stage 2: a lost confirmed track takes a free detection this close |
| ``cluster_distance`` | float > 0 | 0.3 | m | single-linkage distance of the clustering |
| ``min_points`` | int >= 1 | 1 | - | clusters with fewer LiDAR returns are ignored |
| ``static_tolerance`` | float >= 0 | 0.1 | m | returns this close to a wall or prop are removed |
| ``default_radius`` | float > 0 | 0.25 | m | radius of clusters with fewer than 3 returns |
| ``min_radius``, ``max_radius`` | float > 0 | 0.15, 0.6 | m | bounds of a radius estimate |
| ``history_steps`` | int >= 1 or null | null | - | history length H (null: ``context.history_steps``) |

Pipeline per scan (``observation.scan``, planning frame): returns within ``static_tolerance`` of
the static map are dropped, the rest clustered and fitted with discs (``detection.py``: the
centre is placed one radius behind the visible arc). Detected centres go to the WORLD frame
(``frame.points_to_world``), where every filter lives, since the planning frame moves every cycle.
Each track is predicted to the scan's stamp (dt from the stamps). Detections are assigned by the
Hungarian method (``scipy.optimize.linear_sum_assignment``) in three stages on what is still free:
confirmed tracks on the squared Mahalanobis distance (pairs beyond ``gate`` refused), confirmed
tracks left over on the Euclidean distance up to ``recover_distance``, tentative tracks on the
Mahalanobis distance. A tentative track is confirmed (and only then given its id) after
``n_birth`` consecutive hits and dropped at its first miss; a confirmed track is deleted after
``m_delete`` consecutive misses, or at once when, coasting, it sits on a track fused this scan
(the same disc twice). An unmatched detection starts a tentative track unless it lies within the
radius of an existing track (a fragment of that track's disc). Only confirmed tracks are output.

A track's radius is the mean estimate over the scans in which its cluster was not cut short
(occluded at an end, next to a removed static return, or at the edge of the field of view); while
every scan cut it short, the mean of all estimates but at least ``default_radius``. The defaults
of ``process_noise``, ``measurement_std``, ``m_delete`` and ``recover_distance`` were chosen on
plaza_crossing episode seeds 1000-1007 (never on evaluation seeds).

Outputs are re-expressed in the current planning frame: positions, velocities, covariances
(rotated, (x, y, vx, vy)) and histories of H samples spaced by the control period, ending at the
current estimate, interpolated from the per-cycle estimates (``history_valid`` False before a track
was first seen; those slots repeat its oldest position).

Time: ``Tracks.stamp`` is the stamp of the last scan fused. No scan (``observation.scan`` None,
a dropped scan or a blackout) or a scan whose stamp did not advance fuses nothing: the tracks are
predicted to the observation's stamp (growing covariance), no miss is counted, and ``Tracks.stamp``
keeps the old stamp so the loop's stale-track watchdog brakes. Non-finite stamps, an observation
stamp that does not increase, a scan stamp that goes back or lies after the observation's raise
``ClockError`` (SAFETY.md rule 6).
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.optimize import linear_sum_assignment

from jppd_core.errors import ClockError
from jppd_core.interfaces import ComponentContext, Tracker
from jppd_core.types import Frame2D, Observation, Tracks
from jppd_kalman import cv_filter
from jppd_kalman.params import KalmanParams
from jppd_kalman.cv_filter import KalmanFilter
from jppd_kalman.detection import detect_discs

_REFUSED = 1e9  # assignment cost of a gated-out pair


@dataclass
class _Track:
    kf: KalmanFilter
    stamp: float  # [s] time of the filter state (last scan fused)
    first_stamp: float  # [s] first detection
    radius_sum: float  # [m] sum of the radius estimates of every hit
    clear_radius_sum: float = 0.0  # [m] the same over hits whose cluster was not occluded
    clear_hits: int = 0
    prior_radius: float = 0.0  # [m] lower bound while every hit was occluded
    hits: int = 1  # consecutive
    hits_total: int = 1
    misses: int = 0  # consecutive
    track_id: int | None = None  # set at confirmation
    samples: deque = field(default_factory=deque)  # (stamp, world position (2,)) per cycle

    @property
    def radius(self) -> float:
        """[m] mean radius estimate of the unoccluded hits; while there is none, the mean of all
        hits but at least ``prior_radius`` (a partly hidden disc shows a narrower arc, so its
        estimate is biased low: the conservative side for a planner is the larger radius)."""
        if self.clear_hits:
            return self.clear_radius_sum / self.clear_hits
        return max(self.radius_sum / self.hits_total, self.prior_radius)

    def add_radius(self, radius: float, occluded: bool) -> None:
        self.radius_sum += radius
        if not occluded:
            self.clear_radius_sum += radius
            self.clear_hits += 1


def _rotation_4(frame: Frame2D) -> np.ndarray:
    """(4, 4) world -> frame rotation of a (x, y, vx, vy) state."""
    rt = frame.rotation.T
    out = np.zeros((4, 4))
    out[:2, :2] = rt
    out[2:, 2:] = rt
    return out


class KalmanTracker(Tracker):
    """LiDAR clustering + per-track constant-velocity Kalman filters + Hungarian assignment."""

    def __init__(self, context: ComponentContext, params: KalmanParams | Mapping[str, Any] | None = None):
        super().__init__(context)
        self.params = KalmanParams.model_validate(params if params is not None else {})
        p = self.params
        if not p.min_radius <= p.default_radius <= p.max_radius:
            raise ValueError(f"kalman: need min_radius <= default_radius <= max_radius, got "
                             f"{p.min_radius}, {p.default_radius}, {p.max_radius}")
        self.history_steps = p.history_steps if p.history_steps is not None else context.history_steps
        self.reset(0)

    @classmethod
    def from_params(cls, params: Mapping[str, Any], context: ComponentContext) -> "KalmanTracker":
        return cls(context, params)

    def reset(self, seed: int) -> None:  # deterministic: nothing random to seed
        self._tracks: list[_Track] = []
        self._next_id = 0
        self._last_stamp: float | None = None  # last observation
        self._last_scan_stamp: float | None = None  # last scan fused
        self._first_stamp: float | None = None

    # ----------------------------------------------------------------------------- time
    def _check_clock(self, observation: Observation) -> bool:
        """Raise ``ClockError`` on a bad stamp; return whether the scan is new and must be fused."""
        stamp = float(observation.stamp)
        if not math.isfinite(stamp):
            raise ClockError(f"kalman: non-finite observation stamp {stamp}")
        if self._last_stamp is not None and stamp <= self._last_stamp:
            raise ClockError(f"kalman: observation stamp {stamp!r} s does not increase "
                             f"(previous {self._last_stamp!r} s)")
        scan = observation.scan
        if scan is None:
            return False
        s = float(scan.stamp)
        if not math.isfinite(s):
            raise ClockError(f"kalman: non-finite scan stamp {s}")
        if s > stamp + 1e-9:
            raise ClockError(f"kalman: scan stamp {s!r} s is after the observation's {stamp!r} s")
        if self._last_scan_stamp is not None and s < self._last_scan_stamp:
            raise ClockError(f"kalman: scan stamp {s!r} s goes back (previous {self._last_scan_stamp!r} s)")
        return self._last_scan_stamp is None or s > self._last_scan_stamp

    # ----------------------------------------------------------------------------- update
    def _update(self, observation: Observation) -> Tracks:
        fuse = self._check_clock(observation)
        now = float(observation.stamp)
        self._last_stamp = now
        if self._first_stamp is None:
            self._first_stamp = now
        if fuse:
            assert observation.scan is not None
            self._fuse(observation)
        return self._output(observation, now)

    def _fuse(self, observation: Observation) -> None:
        p = self.params
        scan = observation.scan
        assert scan is not None
        t = float(scan.stamp)
        det = detect_discs(scan, observation.static_map, static_tolerance=p.static_tolerance,
                           cluster_distance=p.cluster_distance, min_points=p.min_points,
                           default_radius=p.default_radius, min_radius=p.min_radius, max_radius=p.max_radius)
        ok = np.all(np.isfinite(det.centres), axis=1) & np.isfinite(det.radii)
        z = observation.frame.points_to_world(det.centres[ok]).reshape(-1, 2)
        radii = det.radii[ok]
        occluded = (det.occluded if det.occluded is not None else np.zeros(len(ok), bool))[ok]
        for tr in self._tracks:
            if t > tr.stamp:
                cv_filter.predict(tr.kf, t - tr.stamp, p.process_noise)
                tr.stamp = t
        rows, cols = self._assign(z)
        matched_tracks, matched_dets = set(rows.tolist()), set(cols.tolist())
        for i, j in zip(rows.tolist(), cols.tolist()):
            tr = self._tracks[i]
            cv_filter.update(tr.kf, z[j])
            tr.hits += 1
            tr.hits_total += 1
            tr.misses = 0
            tr.add_radius(float(radii[j]), bool(occluded[j]))
            if tr.track_id is None and tr.hits >= p.n_birth:
                tr.track_id = self._next_id
                self._next_id += 1
        survivors = []
        for i, tr in enumerate(self._tracks):
            if i not in matched_tracks:
                tr.hits = 0
                tr.misses += 1
                if tr.track_id is None or tr.misses >= p.m_delete:
                    continue
            survivors.append(tr)
        survivors = self._drop_duplicates(survivors)
        for j in range(len(z)):
            if j in matched_dets:
                continue
            # a fragment of a known disc (e.g. an arc split by an occluder) starts no track
            if any(np.linalg.norm(z[j] - tr.kf.x[:2, 0]) < tr.radius for tr in survivors):
                continue
            kf = cv_filter.new_filter(z[j], p.measurement_std, p.initial_velocity_std, p.measurement_std)
            tr = _Track(kf=kf, stamp=t, first_stamp=t, radius_sum=0.0, hits_total=1, prior_radius=p.default_radius)
            tr.add_radius(float(radii[j]), bool(occluded[j]))
            if p.n_birth <= 1:
                tr.track_id = self._next_id
                self._next_id += 1
            survivors.append(tr)
        self._tracks = survivors
        self._last_scan_stamp = t

    @staticmethod
    def _drop_duplicates(tracks: list[_Track]) -> list[_Track]:
        """Remove coasting confirmed tracks that sit on a track fused this scan (the same disc twice).

        Two discs cannot overlap by more than half the smaller radius, so a coasting track whose
        centre lies that close to a hit track has lost its participant to it.
        """
        hit = [tr for tr in tracks if tr.misses == 0]
        coasting = [i for i, tr in enumerate(tracks) if tr.misses > 0 and tr.track_id is not None]
        if not hit or not coasting:
            return tracks
        ph = np.array([tr.kf.x[:2, 0] for tr in hit])  # (K, 2)
        rh = np.array([tr.radius for tr in hit])
        drop = set()
        for i in coasting:
            tr = tracks[i]
            d = np.linalg.norm(ph - tr.kf.x[:2, 0], axis=1)
            limit = 0.5 * np.minimum(rh, tr.radius) + 0.5 * np.maximum(rh, tr.radius)
            if np.any(d < limit):
                drop.add(i)
        return [tr for i, tr in enumerate(tracks) if i not in drop]

    def _assign(self, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Detections ``z`` (M, 2) to tracks, in three Hungarian stages on what is still free.

        1. confirmed tracks, squared Mahalanobis distance within ``gate``;
        2. confirmed tracks left over, Euclidean distance within ``recover_distance`` (a centre that
           jumped under partial occlusion, or a sudden stop, falls outside a tight gate; without
           this stage the track would be lost and reborn under a new id);
        3. tentative tracks, Mahalanobis within ``gate``,
        so a tentative duplicate never takes a detection that an established track explains.
        """
        rows_out, cols_out = [], []
        free = np.arange(len(z))
        matched: set[int] = set()
        confirmed = np.array([i for i, tr in enumerate(self._tracks) if tr.track_id is not None], np.int64)
        tentative = np.array([i for i, tr in enumerate(self._tracks) if tr.track_id is None], np.int64)
        for stage in ("gate", "recover", "tentative"):
            if stage == "tentative":
                group = tentative
            else:
                group = np.array([i for i in confirmed if i not in matched], np.int64)
            if not len(group) or not len(free):
                continue
            if stage == "recover":
                x = np.array([self._tracks[i].kf.x[:2, 0] for i in group])
                d = np.linalg.norm(z[free][None] - x[:, None], axis=-1)
                cost = np.where(d <= self.params.recover_distance, d, _REFUSED)
            else:
                d2 = self._mahalanobis2(group, z[free])
                cost = np.where(d2 <= self.params.gate, d2, _REFUSED)
            rows, cols = linear_sum_assignment(cost)
            keep = cost[rows, cols] < _REFUSED
            rows_out.append(group[rows[keep]])
            cols_out.append(free[cols[keep]])
            matched.update(group[rows[keep]].tolist())
            free = np.setdiff1d(free, free[cols[keep]])
        if not rows_out:
            return np.zeros(0, np.int64), np.zeros(0, np.int64)
        return np.concatenate(rows_out), np.concatenate(cols_out)

    def _mahalanobis2(self, tracks: np.ndarray, z: np.ndarray) -> np.ndarray:
        """(N, M) squared Mahalanobis distance of detections ``z`` (M, 2) to the predicted ``tracks``."""
        x = np.array([self._tracks[i].kf.x[:2, 0] for i in tracks])  # (N, 2)
        s = np.array([self._tracks[i].kf.P[:2, :2] for i in tracks]) + np.eye(2) * self.params.measurement_std**2
        y = z[None, :, :] - x[:, None, :]  # (N, M, 2)
        a, b, c = s[:, 0, 0], s[:, 0, 1], s[:, 1, 1]
        det = a * c - b * b
        return (c[:, None] * y[..., 0] ** 2 - 2 * b[:, None] * y[..., 0] * y[..., 1]
                + a[:, None] * y[..., 1] ** 2) / det[:, None]

    # ----------------------------------------------------------------------------- output
    def _output(self, observation: Observation, now: float) -> Tracks:
        H, dt, q = self.history_steps, self.context.control_period, self.params.process_noise
        frame = observation.frame
        stamp = self._last_scan_stamp if self._last_scan_stamp is not None else float(self._first_stamp)
        states, covs = [], []
        keep_after = now - H * dt - 1e-9
        for tr in self._tracks:
            x, pc = cv_filter.extrapolate(tr.kf.x[:, 0], tr.kf.P, now - tr.stamp, q)
            states.append(x)
            covs.append(pc)
            if tr.samples and tr.samples[-1][0] >= now:
                tr.samples.pop()
            tr.samples.append((now, x[:2].copy()))
            while len(tr.samples) > 2 and tr.samples[1][0] <= keep_after:
                tr.samples.popleft()  # keep one sample older than the history window to interpolate
        confirmed = [i for i, tr in enumerate(self._tracks) if tr.track_id is not None]
        if not confirmed:
            return Tracks.empty(stamp, H, dt)
        confirmed.sort(key=lambda i: self._tracks[i].track_id)
        times = now - dt * np.arange(H - 1, -1, -1)  # (H,) [s] oldest first
        history = np.zeros((len(confirmed), H, 2))
        valid = np.zeros((len(confirmed), H), bool)
        for row, i in enumerate(confirmed):
            tr = self._tracks[i]
            ts = np.array([s[0] for s in tr.samples])
            ps = np.array([s[1] for s in tr.samples])
            history[row, :, 0] = np.interp(times, ts, ps[:, 0])  # clamps: before the first = oldest
            history[row, :, 1] = np.interp(times, ts, ps[:, 1])
            valid[row] = times >= tr.first_stamp - 1e-9
        x = np.array([states[i] for i in confirmed])  # (N, 4) world
        rot = _rotation_4(frame)
        cov = rot[None] @ np.array([covs[i] for i in confirmed]) @ rot.T[None]
        return Tracks(
            stamp=float(stamp),
            ids=np.array([self._tracks[i].track_id for i in confirmed], np.int64),
            positions=frame.points_to_frame(x[:, :2]),
            velocities=frame.vectors_to_frame(x[:, 2:]),
            radii=np.array([self._tracks[i].radius for i in confirmed]),
            covariances=0.5 * (cov + np.swapaxes(cov, 1, 2)),
            history=frame.points_to_frame(history),
            history_valid=valid,
            history_dt=dt,
        )
