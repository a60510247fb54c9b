"""Comfortable braking (jppd_joint/comfort.py): a brake is softened only where that costs no clearance."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from jppd_joint.comfort import comfortable_velocity, min_clearance, rollout

DT, AMAX, COMFORT = 0.1, 1.5, 0.5
NO_WALLS = lambda path: np.full(len(path), 100.0)  # noqa: E731


def _clearance(track_pos, track_vel=None, radii=None):
    track_pos = np.asarray(track_pos, float).reshape(-1, 2)
    track_vel = np.zeros_like(track_pos) if track_vel is None else np.asarray(track_vel, float).reshape(-1, 2)
    radii = np.full(len(track_pos), 0.25) if radii is None else np.asarray(radii, float)
    return lambda path: min_clearance(path, track_pos, track_vel, radii, 0.3, DT, NO_WALLS)


def test_rollout_moves_the_velocity_by_at_most_the_rate_per_step():
    path = rollout(np.array([1.0, 0.0]), np.zeros(2), 1.0, DT, 15)
    speeds = np.linalg.norm(np.diff(np.vstack([[0, 0], path]), axis=0), axis=1) / DT
    np.testing.assert_allclose(speeds[:10], 1.0 - 0.1 * np.arange(1, 11), atol=1e-12)
    assert np.all(speeds[10:] == 0)


def test_a_gentle_change_is_left_alone():
    v0, cmd = np.array([1.0, 0.0]), np.array([0.95, 0.2])  # 0.05 m/s slower: under the 0.075 cap
    v, capped = comfortable_velocity(v0, cmd, AMAX, COMFORT, DT, 15, 0.3, _clearance(np.zeros((0, 2))))
    assert not capped and v is cmd


def test_a_hard_brake_with_nobody_near_is_capped_along_the_motion_only():
    v0, cmd = np.array([1.0, 0.0]), np.array([0.2, 0.3])
    v, capped = comfortable_velocity(v0, cmd, AMAX, COMFORT, DT, 15, 0.3, _clearance([[20.0, 20.0]]))
    assert capped
    np.testing.assert_allclose(v, [1.0 - COMFORT * AMAX * DT, 0.3])  # the drop is the cap; the lateral change stays


def test_a_brake_that_buys_clearance_is_kept():
    # someone standing 1.6 m ahead: braking hard stops short of them, the gentle rate does not
    v0, cmd = np.array([1.2, 0.0]), np.zeros(2)
    clearance = _clearance([[1.6, 0.0]])
    hard = clearance(rollout(v0, cmd, AMAX, DT, 15))
    soft = clearance(rollout(v0, cmd, COMFORT * AMAX, DT, 15))
    assert soft < 0.3 and soft < hard  # the premise
    v, capped = comfortable_velocity(v0, cmd, AMAX, COMFORT, DT, 15, 0.3, clearance)
    assert not capped and np.array_equal(v, cmd)


def test_a_brake_that_buys_nothing_is_softened_even_near_people():
    # someone standing just beside the robot, 0.2 m from its surface: closest now, whatever it does
    v0, cmd = np.array([1.0, 0.0]), np.zeros(2)
    clearance = _clearance([[0.0, 0.75]])
    hard = clearance(rollout(v0, cmd, AMAX, DT, 15))
    soft = clearance(rollout(v0, cmd, COMFORT * AMAX, DT, 15))
    assert soft < 0.3 and soft >= hard  # the premise
    _, capped = comfortable_velocity(v0, cmd, AMAX, COMFORT, DT, 15, 0.3, clearance)
    assert capped


def test_at_rest_nothing_to_soften():
    v, capped = comfortable_velocity(np.zeros(2), np.array([0.5, 0.0]), AMAX, COMFORT, DT, 15, 0.3,
                                     _clearance(np.zeros((0, 2))))
    assert not capped and np.array_equal(v, [0.5, 0.0])


def test_static_geometry_counts_in_the_clearance():
    wall_ahead = lambda path: 1.5 - path[:, 0]  # noqa: E731 - a wall across x = 1.5
    c = min_clearance(np.array([[0.5, 0.0], [1.0, 0.0]]), np.zeros((0, 2)), np.zeros((0, 2)), np.zeros(0), 0.3,
                      DT, wall_ahead)
    assert c == pytest.approx(0.5 - 0.3)


torch = pytest.importorskip("torch")
from jppd_core.errors import UserError  # noqa: E402
from jppd_core.loop import ClosedLoop, build_stack  # noqa: E402
from jppd_core.registry import Registry  # noqa: E402
from jppd_core.scenario_loading import load_scenario  # noqa: E402

PLAZA = Path(__file__).resolve().parents[1] / "scenarios" / "plaza_crossing.yaml"


def _loop(params: dict, cycles: int):
    items = [f'stack.planner={{"type": "jppd", "params": {params!r}}}'.replace("'", '"'),
             f"episode.time_limit={cycles * 0.1}"]
    sc = load_scenario(PLAZA, items)
    stack = build_stack(sc, Registry.load())
    return ClosedLoop(sc, stack, compute_twin=False), stack.planner, sc


def test_the_planner_softens_a_stop_with_nobody_near():
    from jppd_core.types import Command
    from jppd_joint.planner import prepare_cycle

    loop, planner, sc = _loop({"brake_comfort": 0.3, "brake_margin": 0.0}, 30)
    loop.reset(1200)
    for _ in range(15):  # under way, people still metres away
        r = loop.step()
    obs, tracks = r.observation, r.tracks
    v0 = np.asarray(obs.robot.velocity, float)
    assert np.linalg.norm(v0) > 0.2
    _, rot, static = prepare_cycle(planner.cfg, planner.context, obs, tracks, None)
    before = planner.counts.get("brake_capped", 0)
    out = planner._comfortable(Command.stop(), obs, tracks, static, rot)
    v = np.array([out.vx, out.vy])
    drop = np.linalg.norm(v0) - v @ v0 / np.linalg.norm(v0)
    assert drop == pytest.approx(0.3 * sc.robot.max_accel * planner.cfg.dt)
    assert planner.counts["brake_capped"] == before + 1


def test_off_by_default():
    loop, planner, _ = _loop({}, 20)
    loop.run(1200)
    assert planner.params.brake_comfort is None and "brake_capped" not in planner.counts


@pytest.mark.parametrize("bad", [0.0, 1.5, -0.2])
def test_brake_comfort_out_of_range_is_refused(bad):
    with pytest.raises(UserError, match="brake_comfort"):
        _loop({"brake_comfort": bad}, 1)
