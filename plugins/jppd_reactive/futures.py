"""Participants' future positions at a planner's rollout times, from any predictor's forecast.

A forecast (M samples, any step ``dt``, any horizon) is resampled at the requested times by linear
interpolation between the track's current position and the forecast's steps, and extrapolated past
its last step with the velocity of its last segment. Participants the forecast does not cover (or
every participant when there is no forecast) move at their tracked constant velocity.
"""

from __future__ import annotations

import numpy as np

from jppd_core.types import Forecast, Tracks


def constant_velocity(tracks: Tracks, times: np.ndarray) -> np.ndarray:
    """(N, T, 2) [m] positions ``p + v t`` at ``times`` (T,) [s] after the tracks' stamp."""
    return tracks.positions[:, None, :] + tracks.velocities[:, None, :] * times[None, :, None]


def participant_futures(tracks: Tracks, forecast: Forecast | None, times: np.ndarray,
                        stamp: float) -> tuple[np.ndarray, np.ndarray, int]:
    """Participants' positions at ``stamp + times`` for every forecast sample.

    Args:
        tracks: the cycle's tracks (N participants), planning frame.
        forecast: M weighted samples of (some of) those participants, or None.
        times: (T,) [s] non-decreasing query times relative to ``stamp``.
        stamp: [s] the observation's stamp.
    Returns:
        positions (M, N, T, 2) [m] in tracks order, weights (M,), and the number of participants
        whose future came from the forecast (the others: constant velocity).
    """
    times = np.asarray(times, dtype=np.float64)
    age = stamp - tracks.stamp  # the tracks may be a cycle old (tracker fallback)
    cv = constant_velocity(tracks, times + age)
    if forecast is None or forecast.trajectories.shape[1] == 0 or tracks.count == 0:
        return cv[None], np.ones(1), 0
    traj = np.asarray(forecast.trajectories, dtype=np.float64)  # (M, Nf, Kf, 2)
    m, _, kf, _ = traj.shape
    rows = {int(i): j for j, i in enumerate(forecast.ids.tolist())}
    out = np.repeat(cv[None], m, axis=0)
    # Knot times relative to ``stamp``: the track's present, then the forecast's steps.
    knots = np.concatenate([[tracks.stamp - stamp], forecast.stamp - stamp + forecast.dt * np.arange(1, kf + 1)])
    idx = np.clip(np.searchsorted(knots, times, side="right") - 1, 0, kf - 1)  # segment of each time
    span = knots[idx + 1] - knots[idx]
    frac = (times - knots[idx]) / np.where(span > 0, span, 1.0)  # > 1 past the last knot: extrapolation
    frac = np.maximum(frac, 0.0)
    used = 0
    for n, pid in enumerate(tracks.ids.tolist()):
        j = rows.get(int(pid))
        if j is None:
            continue
        path = np.concatenate([np.repeat(tracks.positions[n][None, None], m, axis=0), traj[:, j]], axis=1)  # (M, Kf+1, 2)
        a, b = path[:, idx], path[:, idx + 1]
        out[:, n] = a + frac[None, :, None] * (b - a)
        used += 1
    w = np.asarray(forecast.weights, dtype=np.float64)
    return out, w / max(float(w.sum()), 1e-12), used
