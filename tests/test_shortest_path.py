"""Shortest collision-free path of the robot's disc: closed forms, unreachable goals.

Its speed on the 20 x 15 m arena is measured by ``benchmarks/unit_timings.py``.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from jppd_core.shortest_path import path_length, shortest_path_length
from jppd_core.types import StaticMap

R = 0.2  # robot radius [m]
ACCURACY = 0.004  # documented bound: never shorter than exact, at most 0.4 % longer


def _map(segments=(), discs=(), polygons=()) -> StaticMap:
    return StaticMap(
        segments=np.asarray(segments, dtype=float).reshape(-1, 2, 2),
        discs=np.asarray(discs, dtype=float).reshape(-1, 3),
        polygons=tuple(np.asarray(p, dtype=float) for p in polygons),
    )


def _tangent_arc_tangent(s, g, c, rho, wrap_angle) -> float:
    """Closed form: from s tangent to the circle (c, rho), around it, tangent to g.

    ``wrap_angle`` is the angle [rad] at c between s - c and g - c on the side the path passes.
    """
    ds, dg = math.dist(s, c), math.dist(g, c)
    arc = wrap_angle - math.acos(rho / ds) - math.acos(rho / dg)
    return math.sqrt(ds**2 - rho**2) + math.sqrt(dg**2 - rho**2) + rho * arc


def _assert_close_above(length: float, exact: float) -> None:
    assert exact - 1e-9 <= length <= exact * (1 + ACCURACY), (length, exact)


def test_path_length():
    assert path_length(np.array([[0.0, 0.0], [3.0, 4.0], [3.0, 6.0]])) == 7.0
    assert path_length(np.array([[1.0, 1.0]])) == 0.0
    assert path_length(np.zeros((0, 2))) == 0.0


def test_empty_map_is_the_straight_line():
    length = shortest_path_length(_map(), np.array([1.0, 1.0]), np.array([4.0, 5.0]), R, (0, 0, 10, 10))
    assert length == 5.0


def test_start_equals_goal_is_zero():
    assert shortest_path_length(_map(), np.array([2.0, 2.0]), np.array([2.0, 2.0]), R, (0, 0, 5, 5)) == 0.0


def test_disc_prop_detour_matches_closed_form():
    m = _map(discs=[[5.0, 5.0, 1.0]])
    s, g = (1.0, 5.0), (9.0, 5.0)
    length = shortest_path_length(m, np.array(s), np.array(g), R, (0, 0, 10, 10))
    _assert_close_above(length, _tangent_arc_tangent(s, g, (5.0, 5.0), 1.0 + R, math.pi))


def test_wall_with_gap_straight_through_and_detour():
    walls = [[[5, 0], [5, 4]], [[5, 6], [5, 10]]]  # gap y in (4, 6)
    m = _map(segments=walls)
    through = shortest_path_length(m, np.array([2.0, 5.0]), np.array([8.0, 5.0]), R, (0, 0, 10, 10))
    assert through == 6.0
    # both ends above the gap: down around the end of the upper wall (5, 6) and back up
    s, g = (2.0, 9.0), (8.0, 9.0)
    length = shortest_path_length(m, np.array(s), np.array(g), R, (0, 0, 10, 10))
    exact = _tangent_arc_tangent(s, g, (5.0, 6.0), R, 1.5 * math.pi)  # 270 deg below the wall end
    _assert_close_above(length, exact)
    assert length > math.dist(s, g) + 0.5


def test_blind_corner_is_longer_than_the_straight_line():
    # L-shaped corridor: along x in y [0, 2], then up in x [8, 10]; inner corner at (8, 2)
    walls = [[[0, 0], [10, 0]], [[10, 0], [10, 10]], [[0, 2], [8, 2]], [[8, 2], [8, 10]]]
    m = _map(segments=walls)
    s, g = (1.0, 1.0), (9.0, 9.0)
    length = shortest_path_length(m, np.array(s), np.array(g), R, (0, 0, 10, 10))
    wrap = math.atan2(7, 1) - math.atan2(-1, -7)  # around the free side of the corner
    _assert_close_above(length, _tangent_arc_tangent(s, g, (8.0, 2.0), R, wrap))
    assert length > math.dist(s, g) * 1.25


def test_box_prop_detour_matches_closed_form():
    m = _map(polygons=[[[4, 4], [6, 4], [6, 6], [4, 6]]])
    s, g = (1.0, 5.0), (9.0, 5.0)
    length = shortest_path_length(m, np.array(s), np.array(g), R, (0, 0, 10, 10))
    # symmetric: tangent to the rounded corner (4, 6), 2 m along the top at y = 6.2, mirrored
    d = math.dist(s, (4.0, 6.0))
    leave = (math.atan2(s[1] - 6.0, s[0] - 4.0) % (2 * math.pi)) - math.acos(R / d)
    exact = 2 * (math.sqrt(d**2 - R**2) + R * (leave - math.pi / 2)) + 2.0
    _assert_close_above(length, exact)


def test_unreachable_goal_is_inf():
    room = [[[4, 4], [6, 4]], [[6, 4], [6, 6]], [[6, 6], [4, 6]], [[4, 6], [4, 4]]]
    m = _map(segments=room)
    assert shortest_path_length(m, np.array([1.0, 1.0]), np.array([5.0, 5.0]), R, (0, 0, 10, 10)) == math.inf
    # a gap narrower than the robot (0.3 m < 2 r + ...) is closed, a wide one is open
    narrow = _map(segments=[[[5, 0], [5, 4.85]], [[5, 5.15], [5, 10]]])
    assert shortest_path_length(narrow, np.array([2.0, 5.0]), np.array([8.0, 5.0]), R, (0, 0, 10, 10)) == math.inf
    wide = _map(segments=[[[5, 0], [5, 4.7]], [[5, 5.3], [5, 10]]])
    assert shortest_path_length(wide, np.array([2.0, 5.0]), np.array([8.0, 5.0]), R, (0, 0, 10, 10)) == 6.0


def test_start_or_goal_in_collision_is_inf():
    m = _map(discs=[[5.0, 5.0, 1.0]], polygons=[[[1, 1], [3, 1], [3, 3], [1, 3]]])
    bounds = (0, 0, 10, 10)
    assert shortest_path_length(m, np.array([5.0, 6.1]), np.array([9.0, 9.0]), R, bounds) == math.inf
    assert shortest_path_length(m, np.array([9.0, 9.0]), np.array([2.0, 2.0]), R, bounds) == math.inf  # inside box
    assert shortest_path_length(m, np.array([0.1, 9.0]), np.array([9.0, 9.0]), R, bounds) == math.inf  # off bounds


def _arena_20x15() -> StaticMap:
    rng = np.random.default_rng(7)
    discs = np.column_stack([rng.uniform(2, 18, 10), rng.uniform(2, 13, 10), rng.uniform(0.15, 0.45, 10)])
    boxes = [
        [[x, y], [x + w, y], [x + w, y + h], [x, y + h]]
        for x, y, w, h in zip(rng.uniform(2, 17, 10), rng.uniform(2, 12, 10), rng.uniform(0.3, 1.5, 10),
                              rng.uniform(0.3, 1.5, 10))
    ]
    walls = [[[0, 0], [20, 0]], [[20, 0], [20, 15]], [[20, 15], [0, 15]], [[0, 15], [0, 0]],
             [[7, 0], [7, 9]], [[13, 6], [13, 15]]]
    return _map(segments=walls, discs=discs, polygons=boxes)


def test_arena_is_deterministic_and_sane():
    m = _arena_20x15()
    s, g = np.array([1.0, 1.0]), np.array([19.0, 14.0])
    lengths = [shortest_path_length(m, s, g, R, (0, 0, 20, 15)) for _ in range(3)]
    assert lengths[0] == lengths[1] == lengths[2]
    # the two inner walls force a zigzag: well above the straight line, finite
    assert math.dist(s, g) * 1.2 < lengths[0] < math.inf


@pytest.mark.parametrize("bad", [np.array([np.nan, 1.0]), np.array([np.inf, 1.0])])
def test_non_finite_input_is_refused(bad):
    with pytest.raises(ValueError):
        shortest_path_length(_map(), bad, np.array([1.0, 1.0]), R, (0, 0, 5, 5))
