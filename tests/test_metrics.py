"""Per-episode metrics and suite summaries on hand-built histories with known answers.

Time steps of 0.125 s and positions on multiples of 1/8 m keep the arithmetic exact in binary.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from jppd_core.config import Metrics
from jppd_core.history import EpisodeHistory, ParticipantTrace, PredictionRecord
from jppd_core.metrics import METRIC_KEYS, episode_metrics, latency_summary
from jppd_core.summary import format_summary_table, summarize

DT = 0.125  # [s]


def trace(positions, velocities=None, active=None) -> ParticipantTrace:
    """A ParticipantTrace from (T + 1, N, 2) positions; velocities by forward difference."""
    p = np.asarray(positions, dtype=float)
    if velocities is None:
        v = np.zeros_like(p)
        if len(p) > 1:
            v[:-1] = np.diff(p, axis=0) / DT
            v[-1] = v[-2]
    else:
        v = np.asarray(velocities, dtype=float)
    a = np.ones(p.shape[:2], bool) if active is None else np.asarray(active, bool)
    return ParticipantTrace(positions=p, velocities=v, active=a)


def make_history(
    robot_positions,
    *,
    robot_velocities=None,
    goal=None,
    goal_tolerance=0.25,
    shortest_path_m=None,
    participants: ParticipantTrace | None = None,
    radii=None,
    pref_speeds=None,
    twin: ParticipantTrace | None = None,
    clearance=None,
    static_clearance=None,
    outcome="timeout",
    collision_with=None,
    robot_at_fault=None,
    nominal=None,
    executed=None,
    filtered=None,
    status=None,
    fallbacks=None,
    predictions=(),
    latencies=None,
    max_accel=1.5,
) -> EpisodeHistory:
    """An EpisodeHistory from the robot's (T + 1, 2) positions plus whatever a test sets.

    Defaults: no participants, robot velocities by forward difference (last repeated), goal at
    the last position, clearances from the recorded states (edge to edge, min of a cycle's two
    ends, +inf where inactive), static clearance 10 m, commands equal to the robot velocity.
    """
    rp = np.asarray(robot_positions, dtype=float)
    steps = len(rp) - 1
    if robot_velocities is None:
        rv = np.zeros_like(rp)
        if steps:
            rv[:-1] = np.diff(rp, axis=0) / DT
            rv[-1] = rv[-2]
    else:
        rv = np.asarray(robot_velocities, dtype=float)
    parts = participants or trace(np.zeros((steps + 1, 0, 2)))
    n = parts.positions.shape[1]
    radii = np.full(n, 0.25) if radii is None else np.asarray(radii, float)
    pref = np.ones(n) if pref_speeds is None else np.asarray(pref_speeds, float)
    if clearance is None:
        d = np.linalg.norm(parts.positions - rp[:, None, :], axis=2) - 0.2 - radii[None]
        d = np.where(parts.active, d, np.inf)
        clearance = np.minimum(d[:-1], d[1:]) if steps else np.zeros((0, n))
    clearance = np.asarray(clearance, dtype=float).reshape(steps, n)
    cmd = np.column_stack([rv[:steps], np.zeros(steps)])
    nominal = cmd if nominal is None else np.asarray(nominal, float)
    executed = cmd if executed is None else np.asarray(executed, float)
    goal = rp[-1] if goal is None else np.asarray(goal, float)
    if shortest_path_m is None:
        shortest_path_m = float(np.linalg.norm(goal - rp[0]))
    return EpisodeHistory(
        scenario="test", family="test", episode_seed=0, planner="test",
        control_period=DT, substeps=10, time_limit=60.0,
        robot_radius=0.2, max_speed=1.0, max_accel=max_accel,
        start=rp[0], goal=goal, goal_tolerance=goal_tolerance, shortest_path_m=shortest_path_m,
        times=np.arange(steps + 1) * DT, robot_positions=rp, robot_velocities=rv,
        robot_headings=np.zeros(steps + 1),
        participant_radii=radii, participant_pref_speeds=pref,
        participant_classes=("pedestrian",) * n, participant_reactive=np.ones(n, bool),
        participants=parts, twin=twin,
        min_clearance_per_cycle=clearance,
        min_static_clearance_per_cycle=np.full(steps, 10.0) if static_clearance is None
        else np.asarray(static_clearance, float),
        nominal_commands=nominal, executed_commands=executed,
        filter_status=list(status) if status is not None else ["pass"] * steps,
        filter_slack=np.zeros(steps),
        outcome=outcome, collision_with=collision_with, robot_at_fault=robot_at_fault,
        fallbacks=dict(fallbacks or {}), predictions=list(predictions),
        latencies=dict(latencies or {}), filtered_commands=filtered,
    )


def straight(steps: int, speed: float = 1.0) -> np.ndarray:
    """Robot positions along x at ``speed`` from the origin, (steps + 1, 2)."""
    return np.column_stack([np.arange(steps + 1) * speed * DT, np.zeros(steps + 1)])


def far_participant(steps: int) -> ParticipantTrace:
    """One participant standing still at (0, 10): clearance 9.55 m, never within 3 m."""
    return trace(np.tile([[[0.0, 10.0]]], (steps + 1, 1, 1)))


def assert_json_clean(m: dict) -> None:
    json.dumps(m, allow_nan=False)
    for v in m.values():
        assert not isinstance(v, (np.generic, np.ndarray))


# ------------------------------------------------------------------------------ outcome, path
def test_straight_run_at_constant_speed():
    # 1 m/s towards (5, 0) with tolerance 0.25 m: the episode ends at x = 4.75 after 38 cycles
    h = make_history(straight(38), goal=np.array([5.0, 0.0]), outcome="success", shortest_path_m=5.0)
    m = episode_metrics(h, Metrics())
    assert tuple(m) == METRIC_KEYS
    assert m["success"] is True and m["collision"] is False and m["timeout"] is False
    assert m["robot_at_fault"] is None
    assert m["time_to_goal_s"] == 4.75
    assert m["travelled_m"] == 4.75
    assert m["path_efficiency"] == 1.0  # 5.0 / (4.75 travelled + 0.25 left to the goal point)
    assert m["steps"] == 38 and m["duration_s"] == 4.75
    assert m["hard_brakes"] == 0 and m["blockage_s"] == 0.0 and m["near_misses"] == 0
    assert m["min_clearance_m"] is None  # no participant
    assert m["min_static_clearance_m"] == 10.0
    assert m["filter_interventions"] == 0 and m["fallbacks_total"] == 0 and m["fallbacks"] == {}
    assert m["pred_min_ade_m"] is None
    assert_json_clean(m)


def test_detour_gives_efficiency_below_one_and_none_without_success():
    # out along x 2 m, then up 1.5 m: travelled 3.5 m for a 2.5 m straight shortest path
    p = np.concatenate([straight(16), np.column_stack([np.full(12, 2.0), np.arange(1, 13) * DT])])
    h = make_history(p, goal=np.array([2.0, 1.5]), outcome="success", shortest_path_m=2.5)
    assert episode_metrics(h)["path_efficiency"] == 2.5 / 3.5
    timeout = make_history(p, goal=np.array([9.0, 9.0]), outcome="timeout", shortest_path_m=12.0)
    m = episode_metrics(timeout)
    assert m["path_efficiency"] is None and m["time_to_goal_s"] is None and m["timeout"] is True


def test_unreachable_shortest_path_gives_none_not_nan():
    h = make_history(straight(8), outcome="success", shortest_path_m=math.inf)
    m = episode_metrics(h)
    assert m["path_efficiency"] is None
    assert_json_clean(m)


# ------------------------------------------------------------------------------- near misses
def test_near_miss_with_rearm_gives_exactly_two_events():
    # enter at 0.15; 0.25 does not re-arm (needs > 0.3); 0.35 re-arms; enter again at 0.19
    c = [1.0, 0.15, 0.1, 0.25, 0.15, 0.35, 0.19, 0.5, 0.25, 0.21]
    h = make_history(straight(len(c)), participants=far_participant(len(c)), clearance=np.array(c)[:, None])
    m = episode_metrics(h, Metrics())
    assert m["near_misses"] == 2
    assert m["min_clearance_m"] == 0.1


def test_near_misses_are_per_participant_and_an_open_entry_counts():
    c = np.array([[0.1, 1.0], [0.5, 0.1], [0.1, 0.15]])  # p0: two entries (last open), p1: one
    parts = trace(np.zeros((4, 2, 2)) + [0.0, 10.0])
    h = make_history(straight(3), participants=parts, clearance=c)
    assert episode_metrics(h)["near_misses"] == 3


def test_entry_that_ends_in_contact_is_a_collision_not_a_near_miss():
    c = [1.0, 0.15, 0.05, -0.01]
    h = make_history(straight(4), participants=far_participant(4), clearance=np.array(c)[:, None],
                     outcome="collision", collision_with="participant:0", robot_at_fault=True)
    m = episode_metrics(h)
    assert m["near_misses"] == 0
    assert m["collision"] is True and m["robot_at_fault"] is True
    assert m["min_clearance_m"] == -0.01
    # recorded clearance not yet below 0 but the episode ended in contact with this participant
    h2 = make_history(straight(3), participants=far_participant(3), clearance=np.array([[1.0], [0.15], [0.02]]),
                      outcome="collision", collision_with="participant:0")
    assert episode_metrics(h2)["near_misses"] == 0


def test_near_miss_rearm_threshold_comes_from_config():
    c = [0.15, 0.25, 0.15]  # with rearm 0.0 the 0.25 re-arms: two events
    h = make_history(straight(3), participants=far_participant(3), clearance=np.array(c)[:, None])
    assert episode_metrics(h, Metrics(near_miss_rearm_m=0.0))["near_misses"] == 2
    assert episode_metrics(h, Metrics())["near_misses"] == 1


# ------------------------------------------------------------------------------- hard brakes
def _speed_profile(speeds) -> EpisodeHistory:
    v = np.column_stack([np.asarray(speeds, float), np.zeros(len(speeds))])
    p = np.concatenate([[[0.0, 0.0]], np.cumsum(v[:-1] * DT, axis=0)])
    return make_history(p, robot_velocities=v)


def test_one_long_braking_is_one_hard_brake():
    # -1.6 m/s^2 for four cycles (0.2 m/s per 0.125 s); threshold 0.7 x 1.5 = 1.05 m/s^2
    h = _speed_profile([1.0, 1.0, 0.8, 0.6, 0.4, 0.2, 0.2, 0.2])
    assert episode_metrics(h)["hard_brakes"] == 1


def test_two_separated_brakings_are_two_hard_brakes():
    h = _speed_profile([1.0, 0.8, 0.8, 0.8, 0.6, 0.6])
    assert episode_metrics(h)["hard_brakes"] == 2


def test_gentle_braking_and_acceleration_are_not_hard_brakes():
    # -0.8 m/s^2 (0.1 per cycle) is below 1.05; accelerating at 1.6 m/s^2 is not braking
    h = _speed_profile([1.0, 0.9, 0.8, 0.7, 0.6, 0.8, 1.0])
    assert episode_metrics(h)["hard_brakes"] == 0
    # an explicit threshold overrides 0.7 x max_accel
    assert episode_metrics(h, Metrics(hard_brake_mps2=0.5))["hard_brakes"] == 1


# ---------------------------------------------------------------------------------- blockage
def _blockage_case(twin_slow: bool, with_twin: bool = True) -> EpisodeHistory:
    steps = 10
    # robot moves at 1 m/s along y = 0 except for rows 5..7 (cycles 4, 5, 6 end at rest)
    speeds = np.ones(steps + 1)
    speeds[5:8] = 0.0
    rv = np.column_stack([speeds, np.zeros(steps + 1)])
    rp = np.concatenate([[[0.0, 0.0]], np.cumsum(rv[:-1] * DT, axis=0)])
    # participant 0 stays 0.55 m clear (within 1.5 m) and is slow (0.25 < 0.3 x 1.0) in rows 3..6
    # (cycles 2..5); participant 1 is as slow in every row but 5 m away
    pos = np.zeros((steps + 1, 2, 2))
    pos[:, 0] = np.column_stack([rp[:, 0], np.full(steps + 1, 1.0)])
    pos[:, 1] = [0.0, 6.0]
    vel = np.zeros_like(pos)
    vel[:, 0, 0] = 1.0
    vel[3:7, 0, 0] = 0.25
    vel[:, 1, 0] = 0.25
    twin_vel = np.zeros_like(pos)
    twin_vel[:, :, 0] = 0.25 if twin_slow else 1.0
    twin = trace(pos, twin_vel) if with_twin else None
    return make_history(rp, robot_velocities=rv, goal=np.array([20.0, 0.0]),
                        participants=trace(pos, vel), twin=twin)


def test_blockage_with_a_twin_difference_is_the_union_with_the_stall():
    # stall cycles {4, 5, 6} u slowed-participant cycles {2, 3, 4, 5} = 5 cycles of 0.125 s
    assert episode_metrics(_blockage_case(twin_slow=False))["blockage_s"] == 0.625


def test_blockage_without_a_twin_difference_is_the_stall_only():
    assert episode_metrics(_blockage_case(twin_slow=True))["blockage_s"] == 0.375
    m = episode_metrics(_blockage_case(twin_slow=False, with_twin=False))
    assert m["blockage_s"] == 0.375  # no twin: the stall part only
    assert m["induced_deviation_m"] is None and m["induced_deviation_count"] is None


def test_stall_at_the_goal_is_not_blockage():
    rp = np.tile([[3.0, 0.0]], (5, 1))
    h = make_history(rp, goal=np.array([3.2, 0.0]))  # 0.2 m from the goal, tolerance 0.25
    assert episode_metrics(h)["blockage_s"] == 0.0
    far = make_history(rp, goal=np.array([5.0, 0.0]))
    assert episode_metrics(far)["blockage_s"] == 0.5


# ------------------------------------------------------------------------- induced deviation
def _deviation_case(include_close: bool = True) -> EpisodeHistory:
    steps = 16
    x = np.arange(steps + 1) * DT * 4.0  # 4 m/s along y = 2 in the twin, x from 0 to 8
    twin_pos = np.zeros((steps + 1, 3, 2))
    twin_pos[:, 0] = np.column_stack([x, np.full(steps + 1, 2.0)])
    twin_pos[:, 1] = np.column_stack([x, np.full(steps + 1, 2.5)])
    twin_pos[:, 2] = [0.0, 10.0]
    real = twin_pos.copy()
    # participant 0 bulges out to y = 2.5 (0.5 m off the twin's path) in the middle of the run
    real[6:11, 0, 1] = [2.25, 2.5, 2.5, 2.375, 2.125]
    # participant 1 follows the same path, half as fast: far from the same-time point, on the path
    real[:, 1, 0] = x / 2
    if not include_close:
        real[:, :2] = twin_pos[:, :2] = [0.0, 20.0]
    return make_history(np.tile([[0.0, 0.0]], (steps + 1, 1)), participants=trace(real),
                        twin=trace(twin_pos), radii=[0.25, 0.25, 0.25])


def test_induced_deviation_against_the_twin_path():
    m = episode_metrics(_deviation_case())
    # participants 0 (0.5 m) and 1 (0.0 m: delayed, not deviated) came within 3 m; 2 did not
    assert m["induced_deviation_count"] == 2
    assert m["induced_deviation_m"] == 0.25


def test_participant_never_within_3_m_gives_none():
    m = episode_metrics(_deviation_case(include_close=False))
    assert m["induced_deviation_m"] is None
    assert m["induced_deviation_count"] == 0
    assert_json_clean(m)


# ---------------------------------------------------------------------------- safety filter
def test_filter_interventions_infeasible_brakes_and_fallbacks():
    steps = 6
    nominal = np.zeros((steps, 3))
    nominal[:, 0] = 1.0
    executed = nominal.copy()
    executed[1, 0] = 0.5  # corrected
    executed[2, 0] = 1.0005  # corrected by less than 1e-3: not an intervention
    executed[3, 0] = 0.0  # brake
    executed[4, 0] = 0.9  # "pass" but the actuator limited it: not the filter's doing
    nominal[5, 0] = np.nan  # non-finite nominal replaced by the fallback: changed
    status = ["pass", "corrected", "corrected", "brake", "pass", "released"]
    h = make_history(straight(steps), nominal=nominal, executed=executed, status=status,
                     fallbacks={"planner_failure": 2, "non_finite": 1})
    m = episode_metrics(h)
    assert m["filter_interventions"] == 3
    assert m["filter_infeasible"] == 1 and m["filter_brakes"] == 1
    assert m["fallbacks"] == {"non_finite": 1, "planner_failure": 2} and m["fallbacks_total"] == 3
    # with the filter's own output recorded, it is compared directly (cycle 4 is then the filter's)
    filtered = executed.copy()
    h2 = make_history(straight(steps), nominal=nominal, executed=executed, status=status, filtered=filtered)
    assert episode_metrics(h2)["filter_interventions"] == 4
    assert_json_clean(m)


# ------------------------------------------------------------------------------ predictions
def test_prediction_ade_fde_against_a_known_offset():
    steps, k = 8, 3
    x = np.arange(steps + 1) * DT
    pos = np.zeros((steps + 1, 2, 2))
    pos[:, 0] = np.column_stack([x, np.full(steps + 1, 5.0)])
    pos[:, 1] = [0.0, 8.0]
    active = np.ones((steps + 1, 2), bool)
    active[4, 1] = False  # participant 1 drops out inside the first forecast's horizon
    parts = trace(pos, active=active)
    truth = pos[3:3 + k]  # rows s + 1 .. s + K for s = 2, (K, N, 2)
    ramp = np.arange(1, k + 1)[:, None] * np.array([0.0, 1.0])  # (K, 2) growing lateral offset
    traj = np.stack([truth + 0.125 * ramp[:, None], truth + 0.25 * ramp[:, None]]).transpose(0, 2, 1, 3)
    rec = PredictionRecord(step=2, ids=np.array([0, 1]), trajectories=traj, weights=np.array([0.5, 0.5]))
    late = PredictionRecord(step=6, ids=np.array([0]), trajectories=traj[:, :1], weights=np.array([0.5, 0.5]))
    h = make_history(straight(steps), participants=parts, predictions=[rec, late])
    m = episode_metrics(h)
    # sample 0 errors 0.125, 0.25, 0.375; sample 1 twice that; the mean 0.1875 k
    assert m["pred_min_ade_m"] == pytest.approx(0.25, abs=1e-12)
    assert m["pred_min_fde_m"] == pytest.approx(0.375, abs=1e-12)
    assert m["pred_mean_ade_m"] == pytest.approx(0.375, abs=1e-12)
    assert m["pred_mean_fde_m"] == pytest.approx(0.5625, abs=1e-12)


def test_prediction_running_past_the_episode_scores_nothing():
    steps = 4
    pos = np.zeros((steps + 1, 1, 2))
    traj = np.zeros((1, 1, 3, 2))
    rec = PredictionRecord(step=2, ids=np.array([0]), trajectories=traj, weights=np.array([1.0]))
    m = episode_metrics(make_history(straight(steps), participants=trace(pos), predictions=[rec]))
    assert m["pred_min_ade_m"] is None and m["pred_mean_fde_m"] is None


# -------------------------------------------------------------------------------- edge cases
def test_collision_on_the_first_cycle():
    parts = trace(np.array([[[0.4, 0.0]], [[0.3, 0.0]]]))
    h = make_history(straight(1), participants=parts, clearance=np.array([[-0.02]]),
                     outcome="collision", collision_with="participant:0")
    m = episode_metrics(h)
    assert m["collision"] is True and m["success"] is False
    assert m["steps"] == 1 and m["near_misses"] == 0 and m["min_clearance_m"] == -0.02
    # not recorded by the loop: estimated from the last executed command (1 m/s toward it)
    assert m["robot_at_fault"] is True
    assert m["time_to_goal_s"] is None and m["path_efficiency"] is None
    assert_json_clean(m)


def test_zero_participants_one_step_and_empty_twin():
    h = make_history(straight(1), twin=trace(np.zeros((5, 0, 2))), static_clearance=[np.inf])
    m = episode_metrics(h)
    assert m["min_clearance_m"] is None and m["min_static_clearance_m"] is None
    assert m["near_misses"] == 0 and m["blockage_s"] == 0.0
    assert m["induced_deviation_m"] is None and m["induced_deviation_count"] == 0
    assert m["steps"] == 1 and m["duration_s"] == DT
    assert_json_clean(m)


def test_zero_step_episode():
    m = episode_metrics(make_history(straight(0)))
    assert m["steps"] == 0 and m["travelled_m"] == 0.0 and m["hard_brakes"] == 0
    assert m["min_static_clearance_m"] is None
    assert_json_clean(m)


def test_unknown_outcome_is_refused():
    with pytest.raises(ValueError, match="outcome"):
        episode_metrics(make_history(straight(2), outcome="crash"))


def test_latency_summary():
    lat = {"planner": np.arange(1, 101) * 1e-3, "filter": np.array([np.nan, 2e-3]), "empty": np.zeros(0)}
    s = latency_summary(make_history(straight(3), latencies=lat))
    assert list(s) == ["empty", "filter", "planner"]
    assert s["planner"]["median_ms"] == pytest.approx(50.5) and s["planner"]["p95_ms"] == pytest.approx(95.05)
    assert s["planner"]["n"] == 100
    assert s["filter"] == {"median_ms": 2.0, "p95_ms": 2.0, "n": 1}
    assert s["empty"] == {"median_ms": None, "p95_ms": None, "n": 0}


# ---------------------------------------------------------------------------------- summary
def _episodes() -> list[dict]:
    eps = []
    for i in range(50):
        ok = i < 45
        eps.append({
            "success": ok, "collision": False, "timeout": not ok, "robot_at_fault": None,
            "time_to_goal_s": 10.0 + (i % 2) if ok else None,
            "path_efficiency": 0.9 if ok else None,
            "min_clearance_m": i / 100, "min_static_clearance_m": 0.5,
            "near_misses": 1 if i < 7 else 0, "hard_brakes": 2 if i == 0 else 0,
            "blockage_s": 0.0, "induced_deviation_m": None, "induced_deviation_count": 0,
            "filter_interventions": 3, "filter_infeasible": 0, "filter_brakes": 1,
            "fallbacks": {"planner_failure": 1} if i < 4 else {}, "fallbacks_total": 1 if i < 4 else 0,
            "steps": 100, "duration_s": 10.0, "travelled_m": 9.0,
        })
    return eps


def test_summarize_zero_collisions_gives_the_3_over_n_bound():
    s = summarize(_episodes())
    assert s["n_episodes"] == 50
    assert s["collision_count"] == 0 and s["collision_rate"] == 0.0
    assert s["collision_rate_upper95"] == 6.0  # 3 / 50 in %
    assert s["success_count"] == 45 and s["success_rate"] == 90.0 and s["success_rate_upper95"] is None
    assert s["timeout_rate"] == 10.0
    assert s["time_to_goal_s_mean"] == pytest.approx(10.0 + 22 / 45) and s["time_to_goal_s_n"] == 45
    assert s["induced_deviation_m_mean"] is None and s["induced_deviation_m_n"] == 0
    assert s["near_misses_per_100"] == 14.0 and s["hard_brakes_per_100"] == 4.0
    assert s["p5_min_clearance_m"] == pytest.approx(0.0245)  # linear 5th percentile of 0.00..0.49
    assert s["filter_interventions_total"] == 150 and s["filter_brakes_total"] == 50
    assert s["fallbacks_total"] == 4 and s["fallbacks"] == {"planner_failure": 4}
    json.dumps(s, allow_nan=False)
    table = format_summary_table(s)
    assert "collision rate" in table and "95 % upper bound 6.0 %" in table


def test_summarize_empty_and_tiny_suites():
    s = summarize([])
    assert s["n_episodes"] == 0 and s["collision_rate"] is None and s["p5_min_clearance_m"] is None
    json.dumps(s, allow_nan=False)
    format_summary_table(s)
    two = summarize(_episodes()[:2])
    assert two["collision_rate_upper95"] == 100.0  # 3 / 2 capped at 100 %
    assert two["min_clearance_m_std"] == pytest.approx(np.std([0.0, 0.01], ddof=1))
