"""Per-episode metrics over a recorded ``EpisodeHistory`` (EVALUATION.md; definitions in docs/metrics.md).

Metrics observe, never steer: they run after the episode on what the loop recorded. Everything
returned by ``episode_metrics`` is deterministic for a seed and JSON-serialisable (python bool,
int, float, str, None, dict; never NaN or inf). Wall-clock timings are summarised separately by
``latency_summary`` and belong in their own file.

Conventions used throughout (index ``t`` over control cycles, states have T + 1 rows):

* cycle ``t`` takes the state from row ``t`` to row ``t + 1``; per-cycle conditions that need a
  speed use the state the cycle ended in (row ``t + 1``), so the robot at rest at t = 0 is not a
  stall;
* "within X m of the robot" means the cycle's recorded clearance (edge to edge, closest approach
  over the physics substeps, ``min_clearance_per_cycle``) is ``<= X``.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from jppd_core.config import Metrics
from jppd_core.history import EpisodeHistory, ParticipantTrace
from jppd_core.shortest_path import path_length
from jppd_core.tracking_metrics import TRACKING_KEYS, tracking_metrics

OUTCOMES = ("success", "collision", "timeout")

# Keys of the per-episode dict, in output order (docs/metrics.md documents each).
METRIC_KEYS: tuple[str, ...] = (
    "success", "collision", "timeout", "robot_at_fault",
    "collision_with", "collision_toward_speed", "at_fault_speed",
    "time_to_goal_s", "path_efficiency",
    "min_clearance_m", "min_static_clearance_m", "near_misses",
    "blockage_s", "induced_deviation_m", "induced_deviation_count",
    "hard_brakes",
    "filter_interventions", "filter_infeasible", "filter_brakes",
    "fallbacks", "fallbacks_total",
    "dropped_agents", "dropped_agents_max", "planner_fallback_cycles",
    "steps", "duration_s", "travelled_m",
    "pred_min_ade_m", "pred_min_fde_m", "pred_mean_ade_m", "pred_mean_fde_m",
    *TRACKING_KEYS,  # tracker against ground truth (jppd_core/tracking_metrics.py); None for ground_truth
)


def episode_metrics(h: EpisodeHistory, thresholds: Metrics | None = None) -> dict[str, Any]:
    """All per-episode metrics of one recorded episode.

    Args:
        h: the episode as recorded by the closed loop (robot run, optional twin).
        thresholds: the scenario's ``metrics`` block; defaults to ``Metrics()``.
    Returns:
        A dict with exactly the keys of ``METRIC_KEYS`` (see docs/metrics.md); values are python
        scalars, None or (for ``fallbacks``) a dict of str -> int.
    Raises:
        ValueError: an unknown ``h.outcome`` or per-cycle arrays whose length is not ``h.steps``.
    """
    th = thresholds if thresholds is not None else Metrics()
    if h.outcome not in OUTCOMES:
        raise ValueError(f"episode_metrics: outcome must be one of {OUTCOMES}, got {h.outcome!r}")
    steps = h.steps
    n = int(np.asarray(h.participant_radii).shape[0])
    clear = _per_cycle(h.min_clearance_per_cycle, (steps, n), "min_clearance_per_cycle")
    static_clear = _per_cycle(h.min_static_clearance_per_cycle, (steps,), "min_static_clearance_per_cycle")

    success = h.outcome == "success"
    collision = h.outcome == "collision"
    travelled = path_length(h.robot_positions)

    out: dict[str, Any] = {
        "success": success,
        "collision": collision,
        "timeout": h.outcome == "timeout",
        "robot_at_fault": _robot_at_fault(h, th) if collision else None,
        # what robot_at_fault was decided on: toward_speed > at_fault_speed (checkable from the record)
        "collision_with": (h.collision_with or None) if collision else None,
        "collision_toward_speed": _toward_speed(h) if collision else None,
        "at_fault_speed": float(th.at_fault_speed),
        "time_to_goal_s": _time_to_goal(h) if success else None,
        "path_efficiency": _path_efficiency(h, travelled) if success else None,
        "min_clearance_m": _finite_min(clear),
        "min_static_clearance_m": _finite_min(static_clear),
        "near_misses": _near_misses(h, clear, th),
        "blockage_s": _blockage_s(h, clear, th),
    }
    dev, dev_count = _induced_deviation(h, clear, th)
    out["induced_deviation_m"] = dev
    out["induced_deviation_count"] = dev_count
    out["hard_brakes"] = _hard_brakes(h, th)
    out.update(_filter_counts(h, th))
    fallbacks = {str(k): int(v) for k, v in sorted(h.fallbacks.items())}
    out["fallbacks"] = fallbacks
    out["fallbacks_total"] = int(sum(fallbacks.values()))
    out["dropped_agents"] = {str(k): int(v) for k, v in sorted(h.dropped_agents.items())}
    out["dropped_agents_max"] = {str(k): int(v) for k, v in sorted(h.dropped_agents_max.items())}
    out["planner_fallback_cycles"] = int(h.planner_fallback_cycles)
    out["steps"] = int(steps)
    out["duration_s"] = float(h.duration) if len(h.times) else 0.0
    out["travelled_m"] = travelled
    out.update(_prediction_errors(h))
    out.update(tracking_metrics(h))
    assert tuple(out) == METRIC_KEYS
    return _json_safe(out)


def latency_summary(h: EpisodeHistory) -> dict[str, dict[str, Any]]:
    """Median and 95th percentile of each stage's wall-clock time, for the timings file.

    Args:
        h: the episode; ``h.latencies`` maps stage -> (T,) [s] (non-finite samples are dropped).
    Returns:
        ``{stage: {"median_ms": float | None, "p95_ms": float | None, "n": int}}``, stages sorted;
        None where a stage has no finite sample. Never mix this into ``episode_metrics`` output:
        timings differ between runs of the same seed.
    """
    out: dict[str, dict[str, Any]] = {}
    for stage in sorted(h.latencies):
        x = np.asarray(h.latencies[stage], dtype=np.float64).ravel()
        x = x[np.isfinite(x)]
        if x.size == 0:
            out[stage] = {"median_ms": None, "p95_ms": None, "n": 0}
        else:
            out[stage] = {
                "median_ms": float(np.median(x) * 1e3),
                "p95_ms": float(np.percentile(x, 95) * 1e3),
                "n": int(x.size),
            }
    return out


# ------------------------------------------------------------------------------------- helpers
def _per_cycle(a: np.ndarray, shape: tuple[int, ...], name: str) -> np.ndarray:
    arr = np.asarray(a, dtype=np.float64)
    if arr.size == 0 and math.prod(shape) == 0:
        return arr.reshape(shape)
    if arr.shape != shape:
        raise ValueError(f"episode_metrics: {name} has shape {arr.shape}, expected {shape} (steps, ...)")
    return arr


def _finite_min(a: np.ndarray) -> float | None:
    """Minimum over finite entries (inactive participants are +inf); None if there is none."""
    x = a[np.isfinite(a)]
    return float(x.min()) if x.size else None


def _robot_at_fault(h: EpisodeHistory, th: Metrics) -> bool | None:
    """The loop's verdict; if it recorded none, an estimate from the last cycle (participants only)."""
    if h.robot_at_fault is not None:
        return bool(h.robot_at_fault)
    speed = _toward_speed(h)
    return None if speed is None else bool(speed > th.at_fault_speed)


def _toward_speed(h: EpisodeHistory) -> float | None:
    """[m/s] the executed velocity's component toward what the robot touched.

    The loop's ``collision_toward_speed`` when it recorded one; else, for a participant, the last
    cycle's executed planar velocity projected on the direction to it at the final state.
    """
    if h.collision_toward_speed is not None:
        return float(h.collision_toward_speed)
    who = h.collision_with or ""
    if not who.startswith("participant:") or h.steps == 0:
        return None
    try:
        i = int(who.split(":", 1)[1])
    except ValueError:
        return None
    if not 0 <= i < h.participants.positions.shape[1]:
        return None
    offset = h.participants.positions[-1, i] - h.robot_positions[-1]
    dist = float(np.linalg.norm(offset))
    v = np.asarray(h.executed_commands[-1, :2], dtype=np.float64)
    if dist <= 0 or not np.all(np.isfinite(v)):
        return None
    return float(v @ offset) / dist


def _time_to_goal(h: EpisodeHistory) -> float:
    """Time of the first recorded state within the goal tolerance (the episode's end if none is)."""
    d = np.linalg.norm(h.robot_positions - np.asarray(h.goal)[None], axis=1)
    hit = np.nonzero(d <= h.goal_tolerance + 1e-9)[0]
    t_end = h.times[hit[0]] if hit.size else h.times[-1]
    return float(t_end - h.times[0])


def _path_efficiency(h: EpisodeHistory, travelled: float) -> float | None:
    """Shortest path / (travelled + remaining straight distance to the goal), at most 1."""
    sp = float(h.shortest_path_m)
    if not math.isfinite(sp) or sp <= 0:
        return None
    completed = travelled + float(np.linalg.norm(h.robot_positions[-1] - np.asarray(h.goal)))
    if completed <= 0:
        return None
    return float(min(1.0, sp / completed))


def _collision_participant(h: EpisodeHistory) -> int | None:
    if h.outcome != "collision" or not (h.collision_with or "").startswith("participant:"):
        return None
    try:
        return int(str(h.collision_with).split(":", 1)[1])
    except ValueError:
        return None


def _near_misses(h: EpisodeHistory, clear: np.ndarray, th: Metrics) -> int:
    """Entries below ``near_miss_m`` per participant, re-armed above ``near_miss_m + rearm``.

    An entry that reaches contact (clearance < 0, or still open when the episode ends in a
    collision with that participant) is a collision, not a near miss.
    """
    enter, rearm = th.near_miss_m, th.near_miss_m + th.near_miss_rearm_m
    hit_id = _collision_participant(h)
    count = 0
    for i in range(clear.shape[1]):
        inside, contact = False, False
        for c in clear[:, i]:
            if not inside:
                if c < enter:
                    inside, contact = True, bool(c < 0)
            elif c > rearm:  # +inf (inactive) also ends an entry
                count += 0 if contact else 1
                inside = False
            elif c < 0:
                contact = True
        if inside and not contact and i != hit_id:
            count += 1
    return count


def _twin_rows(twin: ParticipantTrace, rows: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Twin positions, velocities and activity at state ``rows``; inactive beyond its length."""
    length = twin.positions.shape[0]
    if length == 0:
        return np.zeros((len(rows), n, 2)), np.zeros((len(rows), n, 2)), np.zeros((len(rows), n), bool)
    ok = rows < length
    safe = np.where(ok, rows, 0)
    pos = np.asarray(twin.positions, dtype=np.float64)[safe].reshape(len(rows), n, 2)
    vel = np.asarray(twin.velocities, dtype=np.float64)[safe].reshape(len(rows), n, 2)
    act = np.asarray(twin.active, dtype=bool)[safe].reshape(len(rows), n) & ok[:, None]
    return pos, vel, act


def _blockage_s(h: EpisodeHistory, clear: np.ndarray, th: Metrics) -> float:
    """Seconds of cycles that are a stall, or in which the robot slowed a participant its twin did not."""
    steps = h.steps
    if steps == 0:
        return 0.0
    end = np.arange(1, steps + 1)  # the state each cycle ended in
    v_r = np.linalg.norm(h.robot_velocities[end], axis=1)
    d_goal = np.linalg.norm(h.robot_positions[end] - np.asarray(h.goal)[None], axis=1)
    blocked = (v_r < th.stall_speed) & (d_goal > h.goal_tolerance)
    n = clear.shape[1]
    if h.twin is not None and n > 0:
        slow_at = th.blockage_speed_share * np.asarray(h.participant_pref_speeds, dtype=np.float64)[None]
        active = np.asarray(h.participants.active, dtype=bool)[end]
        speed = np.linalg.norm(h.participants.velocities[end], axis=2)
        _, twin_vel, twin_active = _twin_rows(h.twin, end, n)
        twin_speed = np.linalg.norm(twin_vel, axis=2)
        slowed = (clear <= th.blockage_radius_m) & active & (speed < slow_at)
        slowed &= twin_active & (twin_speed >= slow_at)
        blocked |= np.any(slowed, axis=1)
    return float(np.count_nonzero(blocked) * h.control_period)


def _induced_deviation(h: EpisodeHistory, clear: np.ndarray, th: Metrics) -> tuple[float | None, int | None]:
    """Mean over participants that came within ``deviation_radius_m`` of their largest distance
    to the twin's path (polyline of the twin's active positions over the robot episode)."""
    if h.twin is None:
        return None, None
    n = clear.shape[1]
    rows = np.arange(h.steps + 1)
    close = np.any(np.isfinite(clear) & (clear <= th.deviation_radius_m), axis=0) if h.steps else np.zeros(n, bool)
    twin_pos, _, twin_active = _twin_rows(h.twin, rows, n)
    devs: list[float] = []
    for i in np.nonzero(close)[0]:
        real = h.participants.positions[rows, i][np.asarray(h.participants.active, dtype=bool)[rows, i]]
        act = twin_active[:, i]
        if real.shape[0] == 0 or not act.any():
            continue
        p = twin_pos[:, i]
        both = act[:-1] & act[1:]
        lone = act & ~np.concatenate([[False], both]) & ~np.concatenate([both, [False]])
        a = np.concatenate([p[:-1][both], p[lone]])  # segments, plus isolated points
        b = np.concatenate([p[1:][both], p[lone]])
        devs.append(float(_distance_to_segments(real, a, b).max()))
    if not devs:
        return None, 0
    return float(np.mean(devs)), len(devs)


def _distance_to_segments(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(P,) distance from each point ``p`` (P, 2) to the nearest of the segments ``a``-``b`` (S, 2)."""
    out = np.empty(len(p))
    abx, aby = b[:, 0] - a[:, 0], b[:, 1] - a[:, 1]
    den = abx * abx + aby * aby
    inv = np.where(den > 0, 1.0 / np.where(den > 0, den, 1.0), 0.0)
    for lo in range(0, len(p), 512):  # x and y apart: reductions over a length-2 axis are slow
        dx = p[lo : lo + 512, 0, None] - a[None, :, 0]
        dy = p[lo : lo + 512, 1, None] - a[None, :, 1]
        t = np.clip((dx * abx + dy * aby) * inv, 0.0, 1.0)
        dx -= t * abx
        dy -= t * aby
        out[lo : lo + 512] = np.sqrt(np.min(dx * dx + dy * dy, axis=1))
    return out


def _hard_brakes(h: EpisodeHistory, th: Metrics) -> int:
    """Entries into cycles whose deceleration along the velocity exceeds the threshold."""
    if h.steps == 0:
        return 0
    limit = th.hard_brake_mps2 if th.hard_brake_mps2 is not None else 0.7 * h.max_accel
    v = np.asarray(h.robot_velocities, dtype=np.float64)
    dt = np.diff(np.asarray(h.times, dtype=np.float64))
    dt = np.where(dt > 0, dt, h.control_period)
    accel = np.diff(v, axis=0) / dt[:, None]
    speed = np.linalg.norm(v[:-1], axis=1)
    along = np.sum(accel * v[:-1], axis=1) / np.where(speed > 1e-9, speed, 1.0)
    hard = (speed > 1e-9) & (-along > limit)
    return int(np.count_nonzero(hard[1:] & ~hard[:-1]) + int(hard[0]))


def _filter_counts(h: EpisodeHistory, th: Metrics) -> dict[str, int]:
    status = list(h.filter_status)
    nominal = np.asarray(h.nominal_commands, dtype=np.float64).reshape(-1, 3)
    if h.filtered_commands is not None:
        after = np.asarray(h.filtered_commands, dtype=np.float64).reshape(-1, 3)
        considered = np.ones(len(nominal), bool)
    else:
        # executed = filter output after actuator limits; on "pass" cycles the filter left the
        # nominal alone, so a difference there is the actuator's, not an intervention
        after = np.asarray(h.executed_commands, dtype=np.float64).reshape(-1, 3)
        considered = np.array([s != "pass" for s in status], bool).reshape(len(nominal))
    diff = np.linalg.norm(after[:, :2] - nominal[:, :2], axis=1)
    changed = ~(diff <= th.intervention_threshold)  # non-finite nominal replaced = changed
    return {
        "filter_interventions": int(np.count_nonzero(changed & considered)),
        "filter_infeasible": sum(1 for s in status if s == "released"),
        "filter_brakes": sum(1 for s in status if s == "brake"),
    }


def _prediction_errors(h: EpisodeHistory) -> dict[str, float | None]:
    """Closed-loop ADE/FDE of recorded forecasts against what happened (EVALUATION.md).

    Forecast step k of a record made at cycle s is compared with state row s + 1 + k. Scored:
    forecasts whose horizon ends within the episode (s + K <= steps), participants active at every
    row s + 1 .. s + K, finite predictions. min over samples and error of the weighted sample mean,
    each averaged over all scored (forecast, participant) pairs.
    """
    keys = ("pred_min_ade_m", "pred_min_fde_m", "pred_mean_ade_m", "pred_mean_fde_m")
    sums = np.zeros(4)
    scored = 0
    pos = np.asarray(h.participants.positions, dtype=np.float64)
    active = np.asarray(h.participants.active, dtype=bool)
    n_part = pos.shape[1] if pos.ndim == 3 else 0
    for rec in h.predictions:
        traj = np.asarray(rec.trajectories, dtype=np.float64)
        if traj.ndim != 4 or traj.shape[0] == 0 or traj.shape[2] == 0:
            continue
        m, _, k, _ = traj.shape
        s = int(rec.step)
        if s < 0 or s + k > h.steps:
            continue
        w = np.asarray(rec.weights, dtype=np.float64).reshape(-1)
        if w.shape != (m,) or not np.all(np.isfinite(w)) or np.any(w < 0) or w.sum() <= 0:
            w = np.full(m, 1.0 / m)
        w = w / w.sum()
        rows = np.arange(s + 1, s + 1 + k)
        ids = np.asarray(rec.ids).reshape(-1).astype(np.int64)
        if ids.shape[0] != traj.shape[1]:
            continue
        in_range = (ids >= 0) & (ids < n_part)
        ok = in_range.copy()
        ok[in_range] = np.all(active[rows][:, ids[in_range]], axis=0)
        ok &= np.all(np.isfinite(traj), axis=(0, 2, 3))
        if not ok.any():
            continue
        pred = traj[:, ok]  # (M, n, K, 2)
        truth = pos[rows][:, ids[ok]].transpose(1, 0, 2)  # (n, K, 2)
        err = np.sqrt(np.sum((pred - truth[None]) ** 2, axis=3))  # (M, n, K)
        mean_pred = np.tensordot(w, pred, axes=1)  # (n, K, 2)
        mean_err = np.sqrt(np.sum((mean_pred - truth) ** 2, axis=2))  # (n, K)
        sums += (
            err.mean(axis=2).min(axis=0).sum(),
            err[:, :, -1].min(axis=0).sum(),
            mean_err.mean(axis=1).sum(),
            mean_err[:, -1].sum(),
        )
        scored += int(ok.sum())
    if scored == 0:
        return dict.fromkeys(keys)
    return {key: float(v / scored) for key, v in zip(keys, sums)}


def _json_safe(x: Any) -> Any:
    """Python scalars only; non-finite floats become None (NaN never reaches a results file)."""
    if isinstance(x, dict):
        return {str(k): _json_safe(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_json_safe(v) for v in x]
    if isinstance(x, (bool, np.bool_)):
        return bool(x)
    if isinstance(x, (int, np.integer)):
        return int(x)
    if isinstance(x, (float, np.floating)):
        f = float(x)
        return f if math.isfinite(f) else None
    return x
