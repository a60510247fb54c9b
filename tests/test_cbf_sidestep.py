"""``cbf_qp`` steps out of the path of someone closing in from behind (``jppd_cbf.sidestep``).

Why it exists: a follower a little faster than the robot runs into its back when the robot has to
brake (safety campaign v7, SAFETY.md figure 5). The unit tests pin who qualifies and how large the
sidestep is; the scripted scene shows a straight-walking overtaker passing a robot that steps
aside, and running into the one that does not.
"""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("osqp", reason="needs the [cbf] extra (osqp)")
from jppd_cbf import scenes
from jppd_cbf.cbf_qp import CbfQpFilter
from jppd_cbf.sidestep import sidestep

from jppd_core.testing import make_context
from jppd_core.types import Command, RobotLimits

DT = 0.1
LIMITS = RobotLimits("holonomic", 0.2, 1.0, 1.5, 1.5)
R_P = 0.25
ARGS = {"horizon": 3.0, "clearance": 0.3, "gain": 1.0, "max_speed": 0.4, "min_closing": 0.1}


def _step(q: list[float], w: list[float], v: list[float] = (0.6, 0.0), target: list[float] = (0.6, 0.0),
          **kw: float) -> np.ndarray:
    return sidestep(np.array([q], float), np.array([w], float), np.array([R_P]), LIMITS.radius, np.array(v, float),
                    np.array(target, float), **{**ARGS, **kw})


def test_a_follower_right_behind_gets_a_sidestep_to_its_right_capped() -> None:
    shift = _step([-1.0, 0.0], [1.2, 0.0])  # 1 m behind, closing at 0.6 m/s: 0.92 s away
    assert shift == pytest.approx([0.0, -0.4])  # deficit 0.75 m x 1/s, capped at 0.4 m/s; the follower's right


def test_the_sidestep_keeps_the_side_the_robot_leans_to_and_shrinks_with_the_deficit() -> None:
    shift = _step([-1.0, -0.5], [1.2, 0.0])  # the robot is 0.5 m left of the follower's path
    assert shift == pytest.approx([0.0, 0.25])  # (0.75 - 0.5) m x 1/s, to the left


def test_the_nominal_s_own_sideways_speed_counts() -> None:
    assert _step([-1.0, -0.5], [1.2, 0.0], target=[0.6, 0.1]) == pytest.approx([0.0, 0.15])
    assert np.all(_step([-1.0, -0.5], [1.2, 0.0], target=[0.6, 0.3]) == 0.0)


@pytest.mark.parametrize(("q", "w", "v", "why"), [
    ([-1.0, 0.0], [1.2, 0.0], [-0.6, 0.0], "head-on: the robot walks toward them (the barriers' case)"),
    ([1.0, 0.0], [1.2, 0.0], [0.6, 0.0], "they walk away ahead of the robot"),
    ([-1.0, 0.0], [0.65, 0.0], [0.6, 0.0], "closing at 0.05 m/s, below min_closing"),
    ([-3.0, 0.0], [1.2, 0.0], [0.6, 0.0], "4.25 s away, beyond the horizon"),
    ([-1.0, 0.8], [1.2, 0.0], [0.6, 0.0], "the robot is already 0.8 m out of their path"),
    ([-1.0, 0.0], [0.1, 0.0], [0.05, 0.0], "too slow to be overtaking anyone"),
])
def test_nobody_else_qualifies(q: list[float], w: list[float], v: list[float], why: str) -> None:
    assert np.all(_step(q, w, v, target=v) == 0.0), why


def test_a_zero_horizon_turns_it_off() -> None:
    assert np.all(_step([-1.0, 0.0], [1.2, 0.0], horizon=0.0) == 0.0)


def test_the_most_urgent_follower_decides() -> None:
    q = np.array([[-2.0, -0.3], [-0.9, 0.3]])  # the second is 0.75 s away, the first 2.6 s
    shift = sidestep(q, np.array([[1.2, 0.0], [1.2, 0.0]]), np.full(2, R_P), LIMITS.radius, np.array([0.6, 0.0]),
                     np.array([0.6, 0.0]), **ARGS)
    assert shift == pytest.approx([0.0, -0.4])  # away from the second one's path


def _overtaken(params: dict, cycles: int = 40) -> tuple[float, float, int]:
    """Robot cruising +x at 0.6 m/s, a person 1.2 m behind walking straight at 1.2 m/s (they do not
    swerve). Returns (smallest gap [m], the robot's final lateral offset [m], filter sidesteps)."""
    f = CbfQpFilter(make_context("holonomic", limits=LIMITS, control_period=DT), params)
    f.reset(0)
    robot, v_robot = np.zeros(2), np.array([0.6, 0.0])
    person, v_person = np.array([-(LIMITS.radius + R_P + 1.2), 0.02]), np.array([1.2, 0.0])
    min_gap = np.inf
    for k in range(cycles):
        scene = scenes.Scene(LIMITS, DT, v_robot, (person - robot)[None], v_person[None], np.array([R_P]),
                             np.zeros((0, 2, 2)), np.zeros((0, 3)), Command(0.6, 0.0, 0.0), 1.5, 0.05, 0.15,
                             stamp=k * DT)
        res = f.filter(scene.request())
        v_robot = np.array([res.command.vx, res.command.vy])
        robot, person = robot + v_robot * DT, person + v_person * DT
        min_gap = min(min_gap, float(np.linalg.norm(person - robot)) - LIMITS.radius - R_P)
    return min_gap, float(robot[1]), f.counters["sidesteps"]


def test_a_robot_that_steps_aside_lets_a_straight_walking_overtaker_pass() -> None:
    gap_on, lateral_on, steps_on = _overtaken({})
    gap_off, _, steps_off = _overtaken({"sidestep_horizon": 0.0})
    assert gap_off <= 0.0 and steps_off == 0  # the barrier alone cannot keep a faster follower off
    assert gap_on > 0.1 and steps_on > 0
    assert lateral_on < -0.3  # it stepped to the follower's right (the follower was 2 cm left of centre)


def test_the_sidestep_never_pushes_into_a_wall() -> None:
    """A wall 0.3 m to the robot's right: the sidestep asks for the right, the barrier refuses."""
    f = CbfQpFilter(make_context("holonomic", limits=LIMITS, control_period=DT), {})
    f.reset(0)
    wall = np.array([[[-5.0, -0.3], [5.0, -0.3]]])
    scene = scenes.Scene(LIMITS, DT, np.array([0.6, 0.0]), np.array([[-1.0, 0.0]]), np.array([[1.2, 0.0]]),
                         np.array([R_P]), wall, np.zeros((0, 3)), Command(0.6, 0.0, 0.0), 1.5, 0.05, 0.15)
    res = f.filter(scene.request())
    assert res.status == "corrected" and res.slack == 0.0
    # the wall's row: the robot may approach it at most alpha h / (2 d), h = d^2 - r^2
    d, r = 0.3, LIMITS.radius + 0.05
    assert -res.command.vy <= 1.5 * (d * d - r * r) / (2 * d) + 1e-6


def test_a_unicycle_steps_aside_by_turning() -> None:
    """A unicycle's reference point is its look-ahead point: the sidestep is a turn (yaw rate)."""
    limits = RobotLimits("unicycle", 0.2, 1.0, 1.5, 1.5)
    f = CbfQpFilter(make_context("unicycle", limits=limits, control_period=DT), {})
    f.reset(0)
    scene = scenes.Scene(limits, DT, np.array([0.6, 0.0]), np.array([[-1.0, 0.0]]), np.array([[1.2, 0.0]]),
                         np.array([R_P]), np.zeros((0, 2, 2)), np.zeros((0, 3)), Command(0.6, 0.0, 0.0), 1.5, 0.05,
                         0.15)
    res = f.filter(scene.request())
    assert res.status == "corrected" and res.slack == 0.0 and res.command.vy == 0.0
    assert -limits.max_yaw_rate - 1e-9 <= res.command.yaw_rate < -0.5  # to the follower's right, within the limit
    assert f.counters["sidesteps"] == 1
