"""Tracker accuracy in closed loop: recorded tracks against the ground truth (numpy only).

Reads ``EpisodeHistory.tracks`` (one ``TrackRecord`` per cycle, world frame), ``visible_ids``
(participants the robot could see that cycle) and ``participants`` (the ground-truth trace). The
record of cycle k was made from the observation at ``times[k]``, so it is compared with state
row k (``participants.positions[k]``).

Matching, per cycle: tracks against every *active* participant, Hungarian assignment on the
Euclidean distance, pairs farther apart than ``gate_m`` refused. Matching against all active
participants, not only the visible ones, keeps a track that coasts through an occlusion from
counting as false and from being handed to a visible neighbour. Then:

* ``tracker_pos_rmse_m``, ``tracker_vel_rmse_m_s``: root mean square position / velocity error
  over matched pairs whose participant is visible that cycle;
* ``tracker_id_switches``: times a participant's matched track id differs from the id it was
  last matched with (over all matched pairs; unmatched cycles in between do not reset it);
* ``tracker_latency_s``: mean over visibility onsets (a participant visible at cycle k > 0 and not
  at k - 1) of the time to the first cycle of that visible run in which it is matched; runs never
  matched are left out (they count in ``tracker_missed_share``); onsets at cycle 0 are not
  scored, since the tracker already saw them in the warm-up;
* ``tracker_missed_share``: share of visible (participant, cycle) pairs left unmatched;
* ``tracker_false_tracks_per_cycle``: tracks matched to no active participant, per cycle.

Values are None when there is nothing to score (no cycle, no visible participant, no match).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from jppd_core.history import EpisodeHistory

TRACKING_KEYS: tuple[str, ...] = (
    "tracker_pos_rmse_m", "tracker_vel_rmse_m_s", "tracker_id_switches", "tracker_latency_s",
    "tracker_missed_share", "tracker_false_tracks_per_cycle",
)


def _hungarian_min(cost: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Minimum-cost assignment of a (n, m) cost matrix (rows, cols); numpy only.

    Shortest augmenting path (Jonker-Volgenant style, O(n^2 m)); n <= m is arranged by transposing.
    """
    c = np.asarray(cost, dtype=np.float64)
    transposed = c.shape[0] > c.shape[1]
    if transposed:
        c = c.T
    n, m = c.shape
    if n == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    inf = np.inf
    u, v = np.zeros(n + 1), np.zeros(m + 1)
    p = np.zeros(m + 1, np.int64)  # p[j]: row (1-based) assigned to column j; 0 = free
    way = np.zeros(m + 1, np.int64)
    for i in range(1, n + 1):
        p[0] = i
        j0 = 0
        minv = np.full(m + 1, inf)
        used = np.zeros(m + 1, bool)
        while True:
            used[j0] = True
            i0 = p[j0]
            free = ~used[1:]
            cur = c[i0 - 1] - u[i0] - v[1:]
            better = free & (cur < minv[1:])
            minv[1:][better] = cur[better]
            way[1:][better] = j0
            cand = np.where(free, minv[1:], inf)
            j1 = int(np.argmin(cand)) + 1
            delta = cand[j1 - 1]
            u[p[used]] += delta
            v[used] -= delta
            minv[1:][free] -= delta
            j0 = j1
            if p[j0] == 0:
                break
        while j0:
            j1 = way[j0]
            p[j0] = p[j1]
            j0 = j1
    cols = np.nonzero(p[1:])[0]
    rows = p[1:][cols] - 1
    order = np.argsort(rows)
    rows, cols = rows[order], cols[order]
    return (cols, rows) if transposed else (rows, cols)


def match_tracks(track_positions: np.ndarray, truth_positions: np.ndarray,
                 gate_m: float) -> tuple[np.ndarray, np.ndarray]:
    """Hungarian matching on distance with a gate.

    Args:
        track_positions: (N, 2) [m] track positions (world frame).
        truth_positions: (P, 2) [m] ground-truth positions.
        gate_m: [m] pairs farther apart are never matched.
    Returns:
        (rows, cols): matched track indices and participant indices, each (k,).
    """
    a = np.asarray(track_positions, dtype=np.float64).reshape(-1, 2)
    b = np.asarray(truth_positions, dtype=np.float64).reshape(-1, 2)
    if not len(a) or not len(b):
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    d = np.linalg.norm(a[:, None] - b[None], axis=-1)
    big = 1e6 + 10.0 * float(np.max(d, initial=0.0, where=np.isfinite(d)))
    cost = np.where(np.isfinite(d) & (d <= gate_m), d, big)
    rows, cols = _hungarian_min(cost)
    keep = cost[rows, cols] < big
    return rows[keep], cols[keep]


def tracking_metrics(h: EpisodeHistory, gate_m: float = 1.0) -> dict[str, Any]:
    """The ``TRACKING_KEYS`` of one episode (None for the ``ground_truth`` tracker).

    Args:
        h: the recorded episode (``tracks``, ``visible_ids``, ``participants``, ``times``).
        gate_m: [m] matching gate between a track and a participant.
    Returns:
        dict with exactly ``TRACKING_KEYS``; python floats / ints or None.
    """
    out: dict[str, Any] = dict.fromkeys(TRACKING_KEYS)
    if h.tracker == "ground_truth" or not h.tracks:
        return out
    pos = np.asarray(h.participants.positions, dtype=np.float64)
    vel = np.asarray(h.participants.velocities, dtype=np.float64)
    active = np.asarray(h.participants.active, dtype=bool)
    times = np.asarray(h.times, dtype=np.float64)
    n_part = pos.shape[1] if pos.ndim == 3 else 0
    cycles = len(h.tracks)
    sq_pos, sq_vel, n_scored, n_vel = 0.0, 0.0, 0, 0
    visible_pairs, missed, false_tracks, switches = 0, 0, 0, 0
    last_id: dict[int, int] = {}
    visible_prev = np.zeros(n_part, bool)
    onset: dict[int, int] = {}  # participant -> cycle its current visible run began (pending match)
    latencies: list[float] = []
    for k, rec in enumerate(h.tracks):
        row = min(int(rec.step), pos.shape[0] - 1)
        vis = np.zeros(n_part, bool)
        ids = np.asarray(h.visible_ids[k] if k < len(h.visible_ids) else [], np.int64).reshape(-1)
        ids = ids[(ids >= 0) & (ids < n_part)]
        vis[ids] = True
        vis &= active[row]
        tp = np.asarray(rec.positions, dtype=np.float64).reshape(-1, 2)
        tv = np.asarray(rec.velocities, dtype=np.float64).reshape(-1, 2)
        tid = np.asarray(rec.ids, np.int64).reshape(-1)
        ok = np.all(np.isfinite(tp), axis=1)
        cand = np.flatnonzero(active[row])
        rows, cols = match_tracks(tp[ok], pos[row, cand], gate_m)
        track_idx = np.flatnonzero(ok)[rows]
        part_idx = cand[cols]
        false_tracks += int(len(tp) - len(rows))
        matched = np.zeros(n_part, bool)
        matched[part_idx] = True
        for ti, pi in zip(track_idx.tolist(), part_idx.tolist()):
            if pi in last_id and last_id[pi] != int(tid[ti]):
                switches += 1
            last_id[pi] = int(tid[ti])
            if vis[pi]:
                sq_pos += float(np.sum((tp[ti] - pos[row, pi]) ** 2))
                if np.all(np.isfinite(tv[ti])):
                    sq_vel += float(np.sum((tv[ti] - vel[row, pi]) ** 2))
                    n_vel += 1
                n_scored += 1
        visible_pairs += int(vis.sum())
        missed += int(np.count_nonzero(vis & ~matched))
        for pi in np.flatnonzero(vis & ~visible_prev).tolist():
            if k > 0:
                onset[pi] = k
        for pi in np.flatnonzero(~vis).tolist():
            onset.pop(pi, None)  # the visible run ended unmatched
        for pi in [p for p in onset if matched[p] and vis[p]]:
            latencies.append(float(times[row] - times[min(int(h.tracks[onset[pi]].step), len(times) - 1)]))
            del onset[pi]
        visible_prev = vis
    if n_scored:
        out["tracker_pos_rmse_m"] = float(np.sqrt(sq_pos / n_scored))
    if n_vel:
        out["tracker_vel_rmse_m_s"] = float(np.sqrt(sq_vel / n_vel))
    out["tracker_id_switches"] = int(switches)
    out["tracker_latency_s"] = float(np.mean(latencies)) if latencies else None
    out["tracker_missed_share"] = float(missed / visible_pairs) if visible_pairs else None
    out["tracker_false_tracks_per_cycle"] = float(false_tracks / cycles)
    return out
