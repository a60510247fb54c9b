"""The ``cbf_qp`` filter against participants who speed up or turn (robust rows), and its bounded solver.

Robustness: a scripted head-on case, a person who waits, then accelerates toward the robot at the
bound: with the robust rows the robot is not moving toward the person when contact happens. Solver: the exact enumeration matches OSQP, an early-stopped
OSQP (iteration cap) is either verified within 1e-6 or brakes, and a wrong exact answer is caught
by the re-check.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

pytest.importorskip("osqp", reason="needs the [cbf] extra (osqp)")

from jppd_cbf import barriers as bar
from jppd_cbf import exact2d, scenes
from jppd_cbf.cbf_qp import CbfQpFilter
from jppd_cbf.osqp_backend import SOLVED, Solution
from jppd_cbf.params import ROBUST_OFF
from jppd_core.testing import make_context
from jppd_core.types import Command, RobotLimits

TOL = 1e-6
DT = 0.1
LIMITS = RobotLimits("holonomic", 0.2, 1.0, 1.5, 1.5)


def _head_on(params: dict, a_p: float, v_p_max: float, start_gap: float, trigger_gap: float = math.inf,
             sub: int = 20) -> tuple[bool, float, float]:
    """Robot drives +x at full speed toward a person standing ahead, who, once the gap is below
    ``trigger_gap`` [m], accelerates toward the robot at ``a_p`` up to ``v_p_max``.

    The filter sees the true position and velocity each cycle (tracked velocity exact, held constant
    over the cycle by the barrier). Returns (contact, robot speed toward the person at contact [m/s],
    smallest gap [m]).
    """
    f = CbfQpFilter(make_context("holonomic", limits=LIMITS, control_period=DT), params)
    f.reset(0)
    r_p = 0.25
    robot, v_robot = np.zeros(2), np.array([1.0, 0.0])
    person, v_person = np.array([LIMITS.radius + r_p + start_gap, 0.0]), np.zeros(2)
    min_gap, moving = math.inf, False
    for k in range(80):
        scene = scenes.Scene(LIMITS, DT, v_robot, (person - robot)[None], v_person[None], np.array([r_p]),
                             np.zeros((0, 2, 2)), np.zeros((0, 3)), Command(1.0, 0.0, 0.0), 1.5, 0.05, 0.15,
                             stamp=k * DT)
        res = f.filter(scene.request())
        assert res.status != "brake", res.diagnostics
        v_robot = np.array([res.command.vx, res.command.vy])
        for _ in range(sub):  # the person speeds up within the cycle; the robot holds its command
            h = DT / sub
            moving = moving or min_gap <= trigger_gap
            speed = min(np.linalg.norm(v_person) + a_p * h, v_p_max) if moving else 0.0
            v_person = np.array([-speed, 0.0])
            person = person + v_person * h
            robot = robot + v_robot * h
            d = person - robot
            gap = float(np.linalg.norm(d)) - LIMITS.radius - r_p
            min_gap = min(min_gap, gap)
            if gap <= 0.0:
                toward = float(v_robot @ d / np.linalg.norm(d))
                return True, toward, min_gap
    return False, 0.0, min_gap


@pytest.mark.parametrize(("a_p", "trigger_gap"), [(1.5, 0.15), (1.5, 0.5), (1.5, 1.2), (2.0, 0.3), (2.0, 0.8)])
def test_person_accelerating_toward_the_robot_meets_a_stopped_robot(a_p: float, trigger_gap: float) -> None:
    """Within the acceleration bound (here set to ``a_p``), the person may walk into the robot (nothing
    keeps a faster person off), but the robot is not moving toward them then: not robot-at-fault."""
    contact, toward, _ = _head_on({"participant_accel": a_p, "class_accel": {}}, a_p=a_p, v_p_max=1.5,
                                  start_gap=3.0, trigger_gap=trigger_gap)
    assert contact  # the scripted person does reach the robot
    assert toward <= 1e-6, toward


def test_a_slow_person_is_not_avoided_needlessly() -> None:
    """Least restrictive: a person standing 3 m ahead does not slow the robot on the first cycle."""
    f = CbfQpFilter(make_context("holonomic", limits=LIMITS, control_period=DT), {})
    f.reset(0)
    scene = scenes.Scene(LIMITS, DT, np.array([1.0, 0.0]), np.array([[3.5, 0.0]]), np.zeros((1, 2)),
                         np.array([0.25]), np.zeros((0, 2, 2)), np.zeros((0, 3)), Command(1.0, 0.0, 0.0), 1.5,
                         0.05, 0.15)
    res = f.filter(scene.request())
    assert res.status == "pass"


def test_brake_bound_is_the_stopping_condition() -> None:
    """At ``c_max`` the worst-case gap closure equals the gap; the bound grows with the gap."""
    gap = np.array([0.0, 0.3, 1.0, 3.0])
    c_p, a_p, decel = np.full(4, 0.4), np.full(4, 1.5), 1.35
    c = bar.brake_bound(gap, c_p, a_p, DT, decel)
    assert c[0] == 0.0 and np.all(np.diff(c) > 0)
    tau = DT + c / decel
    travel = c * DT + c**2 / (2 * decel) + c_p * tau + 0.5 * a_p * tau**2
    assert np.allclose(travel[1:], gap[1:], atol=1e-12)
    # the tracked velocity's uncertainty enters through the covariance along the normal
    obs = bar.Obstacles(np.array([[2.0, 0.0]]), np.zeros((1, 2)), np.array([0.25]), ("track:0",),
                        np.array([1.5]), np.diag([0.04, 1e6])[None])  # 0.2 m/s along x, huge across
    rows = bar.barrier_rows(np.zeros(2), np.eye(2), obs, 0.2, 0.05, 1.5, DT, decel, 2.0)
    gap0 = 2.0 - 0.5
    expected = -bar.brake_bound(np.array([gap0]), np.array([0.4]), np.array([1.5]), DT, decel)
    assert rows.g[0] == pytest.approx(float(expected[0]), abs=1e-12)


# ---------------------------------------------------------------------- bounded solver
@pytest.mark.parametrize("kinematics", ("holonomic", "unicycle"))
def test_exact_enumeration_matches_osqp(kinematics: str) -> None:
    rng = np.random.default_rng(910 + len(kinematics))
    limits = scenes.draw_limits(rng, kinematics)
    ex = CbfQpFilter(make_context(kinematics, limits=limits),
                     {**ROBUST_OFF, "solver": "exact", "release_no_approach_factor": 0.0})
    os_ = CbfQpFilter(make_context(kinematics, limits=limits), {**ROBUST_OFF, "solver": "osqp"})
    worst, worst_rel = 0.0, 0.0
    for k in range(300):
        scene = scenes.feasible_scene(rng, limits) if k % 3 else scenes.conflict_scene(rng, limits)
        a, b = ex.filter(scene.request()), os_.filter(scene.request())
        assert a.status == b.status
        ua = np.array([a.command.vx, a.command.vy, a.command.yaw_rate])
        ub = np.array([b.command.vx, b.command.vy, b.command.yaw_rate])
        if a.status == "released":
            # OSQP's soft stage stops at its tolerance: the exact optimum may only be better
            qp = ex.last_qp
            pick = [0, 2] if kinematics == "unicycle" else [0, 1]
            fa, fb = exact2d.soft_objective(qp, np.stack([ua[pick], ub[pick]]))
            assert fa <= fb + 1e-9 * max(1.0, abs(fb)), (fa, fb)
            worst_rel = max(worst_rel, float((fb - fa) / max(1.0, abs(fb))))
        else:
            worst = max(worst, float(np.max(np.abs(ua - ub))))
    assert worst <= 1e-4, worst
    assert worst_rel <= 1e-4, worst_rel
    assert ex.counters["exact_fallbacks"] == 0


def test_early_stopped_osqp_is_verified_or_brakes() -> None:
    """An iteration cap far too small: every command is verified within 1e-6, or the filter brakes."""
    rng = np.random.default_rng(920)
    limits = scenes.draw_limits(rng, "holonomic")
    f = CbfQpFilter(make_context("holonomic", limits=limits),
                    {**ROBUST_OFF, "solver": "osqp", "max_iter": 10, "polish": False})
    statuses: dict[str, int] = {}
    for _ in range(200):
        scene = scenes.feasible_scene(rng, limits)
        res = f.filter(scene.request())
        statuses[res.status] = statuses.get(res.status, 0) + 1
        if res.status == "brake":
            assert res.command == scenes_brake(scene)
        else:
            assert max(scenes.reference_violations(scene, res.command).values()) <= TOL
    assert statuses.get("brake", 0) > 0  # the cap really bit


def scenes_brake(scene: scenes.Scene) -> Command:
    from jppd_core.adapters import brake_command

    return brake_command(scene.v_now, scene.limits, scene.dt)


def test_a_wrong_exact_answer_is_caught_and_osqp_solves_the_cycle(monkeypatch: pytest.MonkeyPatch) -> None:
    rng = np.random.default_rng(930)
    limits = scenes.draw_limits(rng, "holonomic")
    f = CbfQpFilter(make_context("holonomic", limits=limits), dict(ROBUST_OFF))

    def bogus(qp, lo, hi):  # type: ignore[no-untyped-def] - "solved", but far outside the speed limit
        return Solution(SOLVED, np.array([5.0, 5.0]), np.zeros(qp.barriers), 0, False)

    monkeypatch.setattr(exact2d, "solve_hard", bogus)
    n = 0
    for _ in range(40):
        scene = scenes.feasible_scene(rng, limits)
        res = f.filter(scene.request())
        assert res.status in ("pass", "corrected")
        assert max(scenes.reference_violations(scene, res.command).values()) <= TOL
        n += res.status == "corrected"
    assert n > 0 and f.counters["exact_fallbacks"] == n


@pytest.mark.parametrize(("start_gap", "t_accel"), [(1.5, 0.5), (1.5, 1.0), (2.0, 1.0), (3.0, 0.5)])
def test_person_who_speeds_up_toward_the_robot_then_stops_is_never_touched(start_gap: float, t_accel: float) -> None:
    """A person accelerates toward the robot at 1.5 m/s^2 (the pedestrian bound) for ``t_accel`` s,
    then decelerates at the same rate to a stop: the filtered robot stops without contact."""
    f = CbfQpFilter(make_context("holonomic", limits=LIMITS, control_period=DT), {})
    f.reset(0)
    r_p, a_p, sub = 0.25, 1.5, 20
    robot, v_robot = np.zeros(2), np.array([1.0, 0.0])
    person, speed, t, min_gap = np.array([LIMITS.radius + r_p + start_gap, 0.0]), 0.0, 0.0, math.inf
    for k in range(60):
        scene = scenes.Scene(LIMITS, DT, v_robot, (person - robot)[None], np.array([[-speed, 0.0]]),
                             np.array([r_p]), np.zeros((0, 2, 2)), np.zeros((0, 3)), Command(1.0, 0.0, 0.0), 1.5,
                             0.05, 0.15, stamp=k * DT)
        res = f.filter(scene.request())
        v_robot = np.array([res.command.vx, res.command.vy])
        for _ in range(sub):
            h = DT / sub
            t += h
            speed = speed + a_p * h if t < t_accel else max(speed - a_p * h, 0.0)
            person[0] -= speed * h
            robot = robot + v_robot * h
            min_gap = min(min_gap, float(np.linalg.norm(person - robot)) - LIMITS.radius - r_p)
    assert min_gap > 0.0, min_gap
    assert float(np.linalg.norm(v_robot)) <= 0.01  # (creeping up to the barrier) while the nominal is 1 m/s


def test_scan_points_the_map_or_a_track_explains_get_no_barrier() -> None:
    """Of five LiDAR returns: one on a wall, one on a tracked person's disc, a pair on an untracked
    object (0.1 m apart) and one out of range: one barrier, at the nearer point of the pair."""
    wall = np.array([[[-2.0, 1.0], [2.0, 1.0]]])
    track_pos, track_r = np.array([[0.0, -1.0]]), np.array([0.25])
    pts = np.array([[0.3, 1.0], [0.0, -0.75], [0.8, 0.0], [0.9, 0.0], [3.0, 0.0]])
    ob = bar.select_scan(np.zeros(2), pts, wall, np.zeros((0, 3)), track_pos, track_r, 0.2, 1.5, 8, 0.15, 1.5, 0.3)
    assert ob.labels == ("scan:0",)
    assert np.allclose(ob.centres, [[0.8, 0.0]]) and ob.radii[0] == 0.0 and ob.accel[0] == 1.5
    none = bar.select_scan(np.zeros(2), pts, wall, np.zeros((0, 3)), track_pos, track_r, 0.2, 1.5, 0, 0.15, 1.5, 0.3)
    assert none.count == 0


def test_an_untracked_object_in_the_scan_slows_the_robot() -> None:
    """No track, nothing on the map, returns from an object 1.2 m ahead: with the scan barriers the
    full-speed nominal is slowed (the object may start toward the robot at 1.5 m/s^2); without them
    it passes untouched (what the tracker alone gives)."""
    from jppd_core.types import LidarScan

    scene = scenes.Scene(LIMITS, DT, np.array([1.0, 0.0]), np.zeros((0, 2)), np.zeros((0, 2)), np.zeros(0),
                         np.zeros((0, 2, 2)), np.zeros((0, 3)), Command(1.0, 0.0, 0.0), 1.5, 0.05, 0.15)
    req = scene.request()
    angles = np.linspace(-0.3, 0.3, 7)
    scan = LidarScan(0.0, angles, np.full(7, 1.2) / np.cos(angles), 0.03, 12.0)
    req = dataclasses.replace(req, observation=dataclasses.replace(req.observation, scan=scan))
    out = {}
    for n in (8, 0):
        f = CbfQpFilter(make_context("holonomic", limits=LIMITS, control_period=DT), {"scan_obstacles": n})
        f.reset(0)
        out[n] = f.filter(req)
    assert out[0].status == "pass" and out[0].command.vx == pytest.approx(1.0)
    assert out[8].status in ("corrected", "released") and out[8].command.vx < 0.95
    assert any(lab.startswith("scan:") for lab in out[8].diagnostics["active_barriers"])


def test_an_unexplained_point_may_already_be_walking_at_the_robot() -> None:
    """A scan point's unknown closing speed enters its time-to-brake bound like a tracked
    participant's: the row equals the bound of an obstacle closing at ``scan_speed``, and the
    approach it allows shrinks as ``scan_speed`` grows (to 0 within reach of a walker)."""
    pts = np.array([[1.2, 0.0]])
    none = np.zeros((0, 2))
    decel = 0.9 * LIMITS.max_accel
    allowed = []
    for speed in (0.0, 0.5, 1.0, 1.5):
        ob = bar.select_scan(np.zeros(2), pts, np.zeros((0, 2, 2)), np.zeros((0, 3)), none, np.zeros(0), 0.2, 1.5,
                             8, 0.15, 1.5, 0.3, speed)
        assert ob.unknown_speed is not None and ob.unknown_speed[0] == speed
        rows = bar.barrier_rows(np.zeros(2), np.eye(2), ob, 0.2, 0.05, 1.5, DT, decel, 2.0)
        expected = -bar.brake_bound(np.array([1.2 - 0.25]), np.array([speed]), np.array([1.5]), DT, decel)
        assert rows.g[0] == pytest.approx(float(max(expected[0], -1.5 * rows.h[0] / 2.4)), abs=1e-12)
        allowed.append(-rows.g[0])  # closing speed toward the point the row allows [m/s]
    assert all(a > b for a, b in zip(allowed, allowed[1:])), allowed


def test_scan_closing_speed_is_the_nearest_previous_points_approach() -> None:
    """An object's returns 0.16 m nearer the robot than a scan 0.1 s earlier close at 1.6 m/s;
    returns that moved away or sideways close at 0; with no previous scan nothing is estimated."""
    before = np.array([[1.36, 0.0], [1.36, 0.1], [0.0, 1.0]])
    now = np.array([[1.2, 0.0], [1.2, 0.1], [0.0, 1.1], [0.1, 1.0]])  # the third moved away, the fourth sideways
    c = bar.scan_closing_speeds(np.zeros(2), now, before, 0.1)
    assert c[0] == pytest.approx(1.6) and c[1] == pytest.approx(1.6 * 1.2 / np.hypot(1.2, 0.1), rel=1e-9)
    assert c[2] == 0.0 and c[3] == pytest.approx(0.0, abs=1e-9)
    assert not bar.scan_closing_speeds(np.zeros(2), now, np.zeros((0, 2)), 0.1).any()
    ob = bar.pick_scan(now[:1], np.array([1.0]), 8, 1.5, 0.3, 1.0, c[:1])
    assert ob.unknown_speed[0] == pytest.approx(1.6)  # faster than the floor: the estimate counts
    slow = bar.pick_scan(now[:1], np.array([1.0]), 8, 1.5, 0.3, 1.0, np.array([0.4]))
    assert slow.unknown_speed[0] == 1.0  # slower: the floor holds


def _scan_request(stamp: float, distance: float):
    from jppd_core.types import LidarScan

    scene = scenes.Scene(LIMITS, DT, np.array([0.5, 0.0]), np.zeros((0, 2)), np.zeros((0, 2)), np.zeros(0),
                         np.zeros((0, 2, 2)), np.zeros((0, 3)), Command(0.5, 0.0, 0.0), 1.5, 0.05, 0.15)
    req = scene.request()
    angles = np.linspace(-0.2, 0.2, 5)
    scan = LidarScan(stamp, angles, np.full(5, distance) / np.cos(angles), 0.03, 12.0)
    obs = dataclasses.replace(req.observation, scan=scan, stamp=stamp)
    return dataclasses.replace(req, observation=obs)


def test_scan_velocity_brakes_harder_for_an_untracked_fast_walker() -> None:
    """An untracked object 1.36 m then 1.20 m ahead (1.6 m/s toward the robot): with
    ``scan_velocity`` the second cycle allows a smaller forward speed than the constant
    ``scan_speed`` floor does; on the first cycle (no previous scan) the two agree."""
    out = {}
    for on in (False, True):
        f = CbfQpFilter(make_context("holonomic", limits=LIMITS, control_period=DT), {"scan_velocity": on})
        f.reset(0)
        out[on] = (f.filter(_scan_request(0.0, 1.36)), f.filter(_scan_request(0.1, 1.20)))
    assert out[True][0].command.vx == pytest.approx(out[False][0].command.vx, abs=1e-12)
    assert out[False][1].status == "pass" and out[True][1].status == "corrected"  # 0.5 m/s is fine at 1 m/s, not 1.6
    assert out[True][1].command.vx < out[False][1].command.vx - 0.03


OVERTAKER = (np.array([[0.15, -0.6]]), np.array([[-1.5, 0.3]]))  # position [m], velocity [m/s], planning frame


def test_contact_direction_sees_an_overtaker_ahead() -> None:
    """Someone 0.15 m behind and 0.6 m beside the robot, walking 1.5 m/s the robot's way (it drives
    at 1 m/s) and drifting toward it: now moving on is a retreat (G), toward where they reach it
    it is closing in (G_contact); with ``contact_horizon`` 0, or for someone not closing in, the
    two agree."""
    ob = bar.Obstacles(OVERTAKER[0], OVERTAKER[1], np.array([0.25]), ("track:0",))
    on = np.array([-1.0, 0.0])  # the robot moving on, -x
    rows = bar.barrier_rows(np.zeros(2), np.eye(2), ob, 0.2, 0.05, 1.5, contact_horizon=1.0)
    assert rows.G[0] @ on > 0.0  # retreat under the direction of now
    assert rows.G_contact[0] @ on < 0.0  # closing in on where they will be
    flat = bar.barrier_rows(np.zeros(2), np.eye(2), ob, 0.2, 0.05, 1.5, contact_horizon=0.0)
    assert np.array_equal(flat.G_contact, flat.G)
    away = bar.Obstacles(OVERTAKER[0], -OVERTAKER[1], np.array([0.25]), ("track:0",))
    leaving = bar.barrier_rows(np.zeros(2), np.eye(2), away, 0.2, 0.05, 1.5, contact_horizon=1.0)
    assert np.array_equal(leaving.G_contact, leaving.G)


def test_released_command_does_not_race_an_overtaker() -> None:
    """Robot along a wall (0.05 m off it) at 1 m/s, a faster person drawing level on its open side
    and drifting toward it: no command keeps every barrier. Judged toward where they are now the
    least-violating command races ahead at full speed; with ``contact_horizon`` it slows down
    as hard as it can (the person passes ahead)."""
    wall = np.array([[[-5.0, 0.25], [5.0, 0.25]]])  # 0.05 m from the robot's edge
    scene = scenes.Scene(LIMITS, DT, np.array([-1.0, 0.0]), OVERTAKER[0], OVERTAKER[1], np.array([0.25]), wall,
                         np.zeros((0, 3)), Command(-0.5, 0.0, 0.0), 1.5, 0.05, 0.15)
    out = {}
    for horizon in (0.0, 1.0):
        f = CbfQpFilter(make_context("holonomic", limits=LIMITS, control_period=DT), {"contact_horizon": horizon})
        f.reset(0)
        out[horizon] = f.filter(scene.request())
        assert out[horizon].status == "released", out[horizon].diagnostics
    race, slow = out[0.0].command, out[1.0].command
    assert race.vx < -0.9  # full speed on, as far as the acceleration limit allows
    assert slow.vx > race.vx + 0.1
    assert slow.vx >= -1.0 + LIMITS.max_accel * DT - 1e-6  # slows as fast as the acceleration limit allows
    assert abs(slow.vy) <= 1e-6 or slow.vy < 0.0  # and not into the wall


def test_without_credit_for_opening_the_robot_keeps_its_stopping_distance_behind_a_leader() -> None:
    """Someone 0.5 m ahead (gap) walking away at 0.9 m/s: credited with the opening speed the
    robot may follow at full speed; without the credit it may approach only as fast as it can
    stop within the gap, as if the leader stood still (the CBF row itself still uses the tracked
    velocity)."""
    ob = bar.Obstacles(np.array([[0.95, 0.0]]), np.array([[0.9, 0.0]]), np.array([0.25]), ("track:0",),
                       np.array([1.5]), np.zeros((1, 2, 2)))
    decel = 0.9 * LIMITS.max_accel
    credited = bar.barrier_rows(np.zeros(2), np.eye(2), ob, 0.2, 0.0, 1.5, DT, decel, 2.0, credit_opening=True)
    strict = bar.barrier_rows(np.zeros(2), np.eye(2), ob, 0.2, 0.0, 1.5, DT, decel, 2.0)
    as_if_standing = -bar.brake_bound(np.array([0.5]), np.zeros(1), np.array([1.5]), DT, decel)[0]
    assert -credited.g[0] > 1.0  # following at 1 m/s is allowed
    assert strict.g[0] == pytest.approx(as_if_standing, abs=1e-12)  # the time-to-brake bound of a standing leader
    assert -strict.g[0] < 1.0
