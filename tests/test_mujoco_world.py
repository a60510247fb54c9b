"""The MuJoCo world engine (issue 24 item 2): wheels, ray-cast LiDAR, contacts, determinism.

Short episodes only (a few simulated seconds); nothing here times anything.
"""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from jppd_core import config
from jppd_core.sim import lidar as lidar_2d

ROOT = Path(__file__).resolve().parents[1]


def _scenario(**over) -> config.Scenario:
    """A small empty 8 m x 6 m MuJoCo arena; ``over`` replaces top-level sections."""
    data = {
        "name": "mj_test", "family": "mj_test",
        "world": {"size": [8, 6], "engine": "mujoco"},
        "robot": {"kinematics": "unicycle", "start": {"fixed": [1.0, 3.0]}, "goal": {"fixed": [7.0, 3.0]},
                  "keep_clear_radius": 0.3},
        "sensors": {"lidar": {"beams": 360, "noise_std": 0.0}},
        "episode": {"time_limit": 3.0, "history_steps": 2},
    }
    data.update(over)
    return config.Scenario.model_validate(data)


def _world(scenario: config.Scenario, seed: int = 0):
    pytest.importorskip("mujoco", reason="needs the [mujoco] extra")
    from jppd_core.sim3d.world import MujocoWorld

    world = MujocoWorld(scenario, seed)
    world.reset()
    while world.cycle < 0:
        world.step(np.zeros(2), 0.0)
    return world


def _drive(world, forward: float, yaw_rate: float, cycles: int) -> list[dict]:
    facts = []
    for _ in range(cycles):
        h = world.robot_heading
        facts.append(world.step(forward * np.array([math.cos(h), math.sin(h)]), yaw_rate))
    return facts


def test_robot_moves_through_wheel_contact_and_slips_on_low_friction() -> None:
    results = {}
    for mu in (0.1, 1.0):
        sc = _scenario(world={"size": [8, 6], "engine": "mujoco", "mujoco": {"wheel_friction": [mu, mu]}})
        world = _world(sc)
        assert world.wheel_friction == pytest.approx(mu)
        start = world.robot_position.copy()
        errors, slips = [], []
        for _ in range(15):  # full speed ahead, then a hard turn: commanded vs achieved
            (f,) = _drive(world, 1.0, 0.0, 1)
            errors.append(float(np.linalg.norm(f["executed"][:2] - world.robot_velocity)))
            slips.append(float(np.max(np.abs(f["slip"]))))
        for _ in range(5):
            (f,) = _drive(world, 0.0, 1.5, 1)
            slips.append(float(np.max(np.abs(f["slip"]))))
        moved = world.robot_position - start
        results[mu] = (moved, max(errors), max(slips))
    for mu, (moved, err, slip) in results.items():
        assert moved[0] > 0.5, (mu, moved)  # toward the goal (+x), driven by the wheels
        assert err > 1e-3, (mu, err)  # the base's velocity is not the command: it tracks it
    assert results[0.1][2] > 5 * results[1.0][2], results  # low friction: the wheels slip
    assert results[0.1][1] > results[1.0][1], results  # ... and the base lags the command more


def test_lidar_hits_the_walls_at_their_ranges() -> None:
    world = _world(_scenario())
    obs = world.observe()
    x, y = world.robot_position
    heading = world.robot_heading
    assert abs(heading) < 1e-3  # facing the goal, +x
    angles = obs.scan.angles + heading
    expected = lidar_2d.cast_rays(np.array([x, y]), angles, 12.0, None, world.static_map.all_segments())
    ok = np.isfinite(expected)
    assert ok.all() and np.isfinite(obs.scan.ranges).all()
    # Walls are 5 mm half-thick boxes on their segments: every return lies on a wall's face.
    hits = np.array([x, y]) + obs.scan.ranges[:, None] * np.column_stack([np.cos(angles), np.sin(angles)])
    a, b = world.static_map.segments[:, 0], world.static_map.segments[:, 1]  # (S, 2)
    u = np.clip(np.einsum("psk,sk->ps", hits[:, None] - a, b - a) / np.einsum("sk,sk->s", b - a, b - a), 0, 1)
    off = np.linalg.norm(hits[:, None] - (a + u[..., None] * (b - a)), axis=-1).min(axis=1)
    assert np.max(np.abs(off - 0.005)) < 1e-3
    assert np.all(obs.scan.ranges < expected) and np.max(expected - obs.scan.ranges) < 0.03
    for bearing, wall in ((0.0, 8.0 - x), (math.pi / 2, 6.0 - y), (-math.pi / 2, y)):
        k = int(np.argmin(np.abs(np.angle(np.exp(1j * (obs.scan.angles - bearing))))))
        assert obs.scan.ranges[k] == pytest.approx(wall, abs=0.01)


def test_lidar_noise_is_the_2d_models() -> None:
    from jppd_core.sim3d.lidar import add_noise

    cfg = config.Lidar(beams=64, noise_std=0.05, dropout=0.2)
    segs = np.array([[[3.0, -5.0], [3.0, 5.0]]])
    angles, ref = lidar_2d.simulate_scan(np.zeros(2), 0.0, cfg, None, segs, np.random.default_rng(7))
    true = lidar_2d.cast_rays(np.zeros(2), angles, cfg.range_max, None, segs)
    mine = add_noise(true, cfg, np.random.default_rng(7))
    np.testing.assert_array_equal(mine, ref)


def test_participant_contact_is_a_collision() -> None:
    standing = {"populations": [{"class": "pedestrian", "count": 1, "speed": [0.0, 0.0], "radius": [0.25, 0.25],
                                 "inattentive_share": 1.0, "start": {"min": [2.5, 2.95], "max": [2.55, 3.05]},
                                 "goal": {"min": [2.5, 2.95], "max": [2.55, 3.05]}}]}
    world = _world(_scenario(participants=standing))
    assert world.active[0]
    touched = None
    for _ in range(30):
        (f,) = _drive(world, 0.6, 0.0, 1)
        if f["contacts"]:
            touched = f
            break
    assert touched is not None, world.robot_position
    assert touched["contacts"][0][0] == "participant:0"
    assert touched["min_clearance"][0] < 0.0  # what ClosedLoop reads as a collision
    gap = np.linalg.norm(world.robot_position - world.participant_positions()[0]) - 0.2 - 0.25
    assert gap < 0.02  # the contact is where the discs meet


def test_same_seed_same_episode() -> None:
    pytest.importorskip("mujoco", reason="needs the [mujoco] extra")
    from jppd_core.loop import ClosedLoop, build_stack
    from jppd_core.registry import Registry

    sc = _scenario(participants={"populations": [{
        "class": "pedestrian", "count": 3, "speed": [0.1, 0.6], "motion_model": "mixed",
        "start": {"min": [3.0, 0.5], "max": [5.0, 1.5]}, "goal": {"min": [3.0, 4.5], "max": [5.0, 5.5]}}],
        "scripted": {"count": 2, "speed": [0.1, 0.6], "radius": [0.15, 0.45],
                     "region": {"min": [2.0, 0.5], "max": [7.5, 5.5]}}},
        stack={"planner": {"type": "orca"}})
    runs = []
    for _ in range(2):
        loop = ClosedLoop(sc, build_stack(sc, Registry.load()), compute_twin=True)
        runs.append(loop.run(11))
    a, b = runs
    assert a.times[-1] > 1.0 and np.linalg.norm(a.robot_positions[-1] - a.robot_positions[0]) > 0.3
    for name in ("robot_positions", "robot_velocities", "robot_headings", "executed_commands",
                 "min_clearance_per_cycle", "min_static_clearance_per_cycle"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
    np.testing.assert_array_equal(a.participants.positions, b.participants.positions)
    np.testing.assert_array_equal(a.twin.positions, b.twin.positions)
    assert a.outcome == b.outcome


def test_mujoco_engine_needs_a_unicycle_robot(tmp_path: Path) -> None:
    path = tmp_path / "holo.yaml"
    path.write_text((ROOT / "scenarios" / "mujoco_arena.yaml").read_text().replace("kinematics: unicycle",
                                                                                 "kinematics: holonomic"))
    bad = subprocess.run([sys.executable, "-m", "jppd_core.cli", "validate", str(path)],
                         capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert bad.returncode == 2 and "Traceback" not in bad.stderr
    (line,) = bad.stderr.strip().splitlines()
    assert line.startswith(f"{path}: robot.kinematics: found 'holonomic'") and "unicycle" in line


MISSING = r"""
import sys
sys.modules["mujoco"] = None  # as if the [mujoco] extra were not installed
from jppd_core.cli import main
sys.exit(main(["run", "scenarios/mujoco_arena.yaml", "--planner", "orca", "--episodes", "1",
               "--out", sys.argv[1]]))
"""


def test_missing_mujoco_is_one_line_naming_the_extra(tmp_path: Path) -> None:
    proc = subprocess.run([sys.executable, "-c", MISSING, str(tmp_path / "out")], capture_output=True,
                          text=True, cwd=ROOT, timeout=300)
    assert proc.returncode == 2, proc.stderr
    (line,) = proc.stderr.strip().splitlines()
    assert "pip install 'jppd[mujoco]'" in line and "Traceback" not in proc.stderr


def test_snapshot_restore_replays_the_same_cycles() -> None:
    """World.snapshot / restore (the privileged experts' roll-outs): the same cycles again, bit for bit."""
    walkers = {"populations": [{"class": "pedestrian", "count": 2, "speed": [0.3, 0.6],
                                "start": {"min": [3.0, 0.5], "max": [5.0, 1.5]},
                                "goal": {"min": [3.0, 4.5], "max": [5.0, 5.5]}}]}
    world = _world(_scenario(participants=walkers), seed=3)
    _drive(world, 0.5, 0.2, 5)
    snap = world.snapshot()
    at_snapshot = world.robot_position.copy()
    _drive(world, 0.8, -0.3, 6)
    after = (world.robot_position.copy(), world.participant_positions(), world.odometry_pose.copy())
    world.restore(snap)
    np.testing.assert_array_equal(world.robot_position, at_snapshot)
    _drive(world, 0.8, -0.3, 6)
    again = (world.robot_position.copy(), world.participant_positions(), world.odometry_pose.copy())
    for x, y in zip(after, again):
        np.testing.assert_array_equal(x, y)
