"""Tracker metrics against ground truth (jppd_core.tracking_metrics) on hand-built histories."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest
from scipy.optimize import linear_sum_assignment

from jppd_core.history import ParticipantTrace, TrackRecord
from jppd_core.tracking_metrics import TRACKING_KEYS, _hungarian_min, match_tracks, tracking_metrics

DT = 0.1


def scene(cycles: int = 10, n: int = 2):
    """Participants i at (2 i, 0) moving +x at (i + 1) * 0.5 m/s, all active."""
    t = DT * np.arange(cycles + 1)
    v = np.array([[(i + 1) * 0.5, 0.0] for i in range(n)])
    pos = np.array([[2.0 * i, 0.0] for i in range(n)])[None] + v[None] * t[:, None, None]
    trace = ParticipantTrace(pos, np.broadcast_to(v, pos.shape).copy(), np.ones((cycles + 1, n), bool))
    return t, trace


def history(trace, times, records, visible, tracker="kalman"):
    return SimpleNamespace(tracker=tracker, tracks=records, visible_ids=visible, participants=trace, times=times)


def record(k, ids, positions, velocities):
    return TrackRecord(step=k, stamp=k * DT, ids=np.asarray(ids, np.int64),
                       positions=np.asarray(positions, float).reshape(-1, 2),
                       velocities=np.asarray(velocities, float).reshape(-1, 2))


def test_offset_tracks_give_the_offset_as_rmse() -> None:
    times, trace = scene()
    recs = [record(k, [7, 8], trace.positions[k] + [0.0, 0.1], trace.velocities[k] + [0.2, 0.0])
            for k in range(10)]
    m = tracking_metrics(history(trace, times, recs, [np.array([0, 1])] * 10))
    assert m["tracker_pos_rmse_m"] == pytest.approx(0.1)
    assert m["tracker_vel_rmse_m_s"] == pytest.approx(0.2)
    assert m["tracker_id_switches"] == 0
    assert m["tracker_missed_share"] == 0.0
    assert m["tracker_false_tracks_per_cycle"] == 0.0
    assert m["tracker_latency_s"] is None  # everyone was visible from cycle 0 (seen in the warm-up)


def test_id_switch_latency_misses_and_false_tracks() -> None:
    times, trace = scene(cycles=10)
    recs, visible = [], []
    for k in range(10):
        vis = [0] if k < 3 else [0, 1]  # participant 1 comes into view at cycle 3
        ids, pos, vel = [5 if k < 6 else 9], [trace.positions[k, 0]], [trace.velocities[k, 0]]  # 0: 5 -> 9
        if k >= 5:  # participant 1's track starts 2 cycles after it became visible
            ids.append(6)
            pos.append(trace.positions[k, 1])
            vel.append(trace.velocities[k, 1])
        if k == 8:  # a ghost far from everyone
            ids.append(11)
            pos.append([50.0, 50.0])
            vel.append([0.0, 0.0])
        recs.append(record(k, ids, pos, vel))
        visible.append(np.array(vis))
    m = tracking_metrics(history(trace, times, recs, visible))
    assert m["tracker_id_switches"] == 1
    assert m["tracker_latency_s"] == pytest.approx(0.2)
    assert m["tracker_missed_share"] == pytest.approx(2 / 17)  # 17 visible pairs, 1 missed at cycles 3, 4
    assert m["tracker_false_tracks_per_cycle"] == pytest.approx(0.1)
    assert m["tracker_pos_rmse_m"] == pytest.approx(0.0)


def test_coasting_track_of_a_hidden_participant_is_not_false() -> None:
    times, trace = scene(cycles=4)
    recs = [record(k, [1, 2], trace.positions[k], trace.velocities[k]) for k in range(4)]
    m = tracking_metrics(history(trace, times, recs, [np.array([0])] * 4))  # participant 1 hidden
    assert m["tracker_false_tracks_per_cycle"] == 0.0 and m["tracker_missed_share"] == 0.0


def test_gate_refuses_far_pairs_and_none_when_nothing_matched() -> None:
    times, trace = scene(cycles=3)
    recs = [record(k, [1], trace.positions[k, 0] + [0.0, 1.5], [0.0, 0.0]) for k in range(3)]
    m = tracking_metrics(history(trace, times, recs, [np.array([0, 1])] * 3))
    assert m["tracker_pos_rmse_m"] is None and m["tracker_vel_rmse_m_s"] is None
    assert m["tracker_missed_share"] == 1.0 and m["tracker_false_tracks_per_cycle"] == 1.0


def test_ground_truth_tracker_gives_none_for_every_key() -> None:
    times, trace = scene(cycles=3)
    recs = [record(k, [0, 1], trace.positions[k], trace.velocities[k]) for k in range(3)]
    m = tracking_metrics(history(trace, times, recs, [np.array([0, 1])] * 3, tracker="ground_truth"))
    assert tuple(m) == TRACKING_KEYS and all(v is None for v in m.values())


def test_numpy_hungarian_matches_scipy() -> None:
    rng = np.random.default_rng(0)
    for trial in range(300):
        n, m = (int(x) for x in rng.integers(1, 9, 2))
        cost = rng.random((n, m))
        if trial % 3 == 0:
            cost = np.round(cost * 3)  # ties
        rows, cols = _hungarian_min(cost)
        r2, c2 = linear_sum_assignment(cost)
        assert len(rows) == min(n, m) == len(set(rows.tolist())) == len(set(cols.tolist()))
        assert cost[rows, cols].sum() == pytest.approx(cost[r2, c2].sum())


def test_match_tracks_prefers_the_global_optimum() -> None:
    # greedy nearest-first would pair track 0 with participant 1 and leave participant 0 out of the gate
    tracks = np.array([[0.5, 0.0], [1.3, 0.0]])
    truth = np.array([[-0.3, 0.0], [0.6, 0.0]])
    rows, cols = match_tracks(tracks, truth, gate_m=1.0)
    assert sorted(zip(rows.tolist(), cols.tolist())) == [(0, 0), (1, 1)]
