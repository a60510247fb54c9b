"""The ``sarl`` planner (plugins/jppd_sarl): its state, lookahead, network, training and planner.

Fast: tiny networks, 2-second episodes, a handful of units; no wall-clock asserts.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("torch")

import torch  # noqa: E402

from jppd_core.cli import main as cli_main  # noqa: E402
from jppd_core.errors import UserError  # noqa: E402
from jppd_core.loop import ClosedLoop, build_stack  # noqa: E402
from jppd_core.registry import Registry  # noqa: E402
from jppd_core.scenario_loading import load_scenario  # noqa: E402
from jppd_core.testing import make_context, make_observation, make_tracks  # noqa: E402
from jppd_core.types import Goal, Observation, RobotLimits, RobotState, StaticMap, Tracks  # noqa: E402
from jppd_sarl.episodes import SarlDriver, training_scenario  # noqa: E402
from jppd_sarl.features import action_set, joint_state, propagate, scene_from, static_points  # noqa: E402
from jppd_sarl.network import SarlValueNetwork  # noqa: E402
from jppd_sarl.planner import SarlPlanner  # noqa: E402
from jppd_sarl.policy import SarlPolicy, pad_entities  # noqa: E402
from jppd_sarl.sarl_config import RewardConfig, SarlConfig, StateConfig  # noqa: E402
from jppd_sarl.testing import TINY  # noqa: E402
from jppd_sarl.train_config import load_train_config  # noqa: E402
from jppd_sarl.training import TrainingRun, imitation_targets  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
TINY_CONFIG = ROOT / "configs" / "train_sarl_tiny.yaml"
LIMITS = RobotLimits("holonomic", 0.2, 1.0, 1.5, 1.5)


def _observation(goal=(3.0, 0.0), velocity=(0.0, 0.0), segments=np.zeros((0, 2, 2)), discs=np.zeros((0, 3)),
                 polygons=()) -> Observation:
    base = make_observation()
    smap = StaticMap(segments, discs, polygons)
    return Observation(0.0, base.frame, RobotState(0.0, np.zeros(2), np.array(velocity), 0.0, 0.0),
                       Goal(np.array(goal), 0.3), None, base.odometry, base.detections, smap)


def _tracks(positions, velocities, radii) -> Tracks:
    n = len(radii)
    return Tracks(0.0, np.arange(n), np.array(positions, float).reshape(n, 2), np.array(velocities, float).reshape(n, 2),
                  np.array(radii, float), np.tile(np.eye(4), (n, 1, 1)), np.zeros((n, 2, 2)), np.ones((n, 2), bool), 0.1)


# ------------------------------------------------------------------ the state
def test_the_rotated_joint_state_puts_the_goal_on_x():
    # goal straight up (+y): the rotated frame turns by 90 degrees
    obs = _observation(goal=(0.0, 3.0), velocity=(0.0, 0.5))
    tracks = _tracks([[-1.0, 1.0], [0.0, 9.0]], [[1.0, 0.0], [0.0, 0.0]], [0.3, 0.3])  # the second is out of range
    scene = scene_from(obs, tracks, LIMITS, StateConfig())
    own, ent = joint_state(scene)
    np.testing.assert_allclose(own, [3.0, 1.0, 0.5, 0.0, 0.2, math.cos(-math.pi / 2), math.sin(-math.pi / 2)], atol=1e-6)
    assert scene.humans == 1 and ent.shape == (1, 7)
    np.testing.assert_allclose(ent[0], [1.0, 1.0, 0.0, -1.0, 0.3, math.sqrt(2), 0.5], atol=1e-6)


def test_static_points_are_the_nearest_points_of_walls_and_props():
    walls = np.array([[[-5.0, 1.0], [5.0, 1.0]], [[-5.0, -4.0], [5.0, -4.0]]])
    box = (np.array([[1.0, -1.0], [2.0, -1.0], [2.0, -2.0], [1.0, -2.0]]),)
    smap = StaticMap(walls, np.array([[-1.5, 0.0, 0.5]]), box)
    pts = static_points(smap, np.zeros(2), 2.0, 4)
    # the wall's foot (1 m), the disc's rim (1 m), the box corner once (1.41 m); the far wall is out of range
    assert len(pts) == 3
    np.testing.assert_allclose(sorted(map(tuple, pts.round(6))), sorted([(0.0, 1.0), (-1.0, 0.0), (1.0, -1.0)]), atol=1e-9)
    assert len(static_points(smap, np.zeros(2), 2.0, 1)) == 1
    scene = scene_from(_observation(segments=walls, discs=smap.discs, polygons=box), _tracks([], [], []), LIMITS,
                       StateConfig(max_static=4, static_radius=2.0))
    _, ent = joint_state(scene)
    assert scene.humans == 0 and ent.shape == (3, 7) and np.all(ent[:, 2:5] == 0.0)  # zero velocity, radius 0


def test_the_action_set_is_the_papers_holonomic_set():
    a = action_set(1.2, StateConfig())
    assert a.shape == (81, 2) and np.all(a[0] == 0.0)
    speeds = np.linalg.norm(a[1:], axis=1).reshape(16, 5)
    np.testing.assert_allclose(speeds[0], (np.exp(np.arange(1, 6) / 5) - 1) / (math.e - 1) * 1.2)
    np.testing.assert_allclose(a[5], [1.2, 0.0])  # heading 0, full speed: at the goal


def test_the_lookahead_limits_acceleration_and_sees_collisions():
    cfg = RewardConfig()
    tracks = _tracks([[0.55, 0.0]], [[0.0, 0.0]], [0.3])  # 0.05 m gap ahead
    scene = scene_from(_observation(velocity=(0.5, 0.0)), tracks, LIMITS, StateConfig(max_static=0))
    actions = np.array([[1.0, 0.0], [-1.0, 0.0]])
    look = propagate(scene, actions, 0.1, cfg)
    np.testing.assert_allclose(look.velocity, [[0.65, 0.0], [0.35, 0.0]])  # 1.5 m/s^2 x 0.1 s either way
    assert look.terminal[0] and look.reward[0] == cfg.collision  # 0.065 m forward closes the gap
    assert not look.terminal[1] and -0.04 < look.reward[1] < 0.0  # 0.015 m left: discomfort, x 0.1 / 0.25
    # the human relative to the moved robot, on the new goal axis
    np.testing.assert_allclose(look.entities[1, 0, :2], [0.55 - 0.035, 0.0], atol=1e-6)
    np.testing.assert_allclose(look.own[1, 0], 3.0 - 0.035, atol=1e-6)


def test_imitation_targets_are_discounted_returns():
    np.testing.assert_allclose(imitation_targets(np.array([0.0, -0.1, 1.0]), 0.5), [0.0 - 0.05 + 0.25, -0.1 + 0.5, 1.0])


# ------------------------------------------------------------------ the network
def test_padding_and_empty_scenes_do_not_change_values():
    torch.manual_seed(0)
    net = SarlValueNetwork(TINY.network)
    own = torch.randn(4, 7)
    ent = [np.random.default_rng(0).normal(size=(n, 7)).astype(np.float32) for n in (0, 1, 2, 3)]
    e3, m3 = pad_entities(ent)
    e5, m5 = pad_entities(ent, width=5)
    with torch.no_grad():
        v3, v5 = net(own, e3, m3), net(own, e5, m5)
        alone = torch.stack([net(own[i:i + 1], *pad_entities(ent[i:i + 1])) [0] for i in range(4)])
    assert torch.isfinite(v3).all()
    torch.testing.assert_close(v3, v5)
    torch.testing.assert_close(v3, alone)
    w = net.attention_weights(own, e3, m3)
    torch.testing.assert_close(w.sum(dim=1), torch.tensor([0.0, 1.0, 1.0, 1.0]))


# ------------------------------------------------------------------ training
@pytest.fixture(scope="module")
def trained(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The tiny run, uninterrupted; returns its checkpoint."""
    work = tmp_path_factory.mktemp("sarl_uninterrupted")
    cfg = load_train_config(TINY_CONFIG, {"work_dir": str(work), "output": str(work / "sarl.pt")})
    out = TrainingRun(cfg, quiet=True).run()
    assert out is not None and (work / "curves.png").is_file() and (work / "log.jsonl").is_file()
    return out


def test_an_interrupted_run_resumes_to_the_same_parameters(trained: Path, tmp_path: Path):
    cfg = load_train_config(TINY_CONFIG, {"work_dir": str(tmp_path), "output": str(tmp_path / "sarl.pt")})
    for stop in (1, 3, 5):  # inside the demonstrations, inside the fitting, inside RL
        assert TrainingRun(cfg, quiet=True).run(stop_after=stop) is None
    assert TrainingRun(cfg, quiet=True).run() is not None
    a = torch.load(trained, weights_only=True)
    b = torch.load(tmp_path / "sarl.pt", weights_only=True)
    assert a["state_dict"].keys() == b["state_dict"].keys()
    assert all(torch.equal(a["state_dict"][k], b["state_dict"][k]) for k in a["state_dict"])
    assert a["meta"]["counters"] == b["meta"]["counters"] == {"unit": 7, "il_episodes": 2, "il_epochs": 2, "rl_episodes": 3}


def test_a_resumed_run_of_another_config_is_refused(trained: Path, tmp_path: Path):
    cfg = load_train_config(TINY_CONFIG, {"work_dir": str(tmp_path), "output": str(tmp_path / "a.pt")})
    TrainingRun(cfg, quiet=True).run(stop_after=1)
    other = load_train_config(TINY_CONFIG, {"work_dir": str(tmp_path), "rl.lr": 0.5})
    with pytest.raises(UserError, match="another config .*rl"):
        TrainingRun(other, quiet=True).run()


def test_the_trained_planner_drives_a_closed_loop_episode(trained: Path):
    sc = load_scenario(ROOT / "scenarios" / "random_dynamic.yaml",
                       ["stack.planner.type=sarl", f"stack.planner.params={{checkpoint: {trained}}}",
                        "episode.time_limit=1.5"])
    loop = ClosedLoop(sc, build_stack(sc, Registry.load()), compute_twin=False, keep_predictions=False)
    history = loop.run(1000)
    assert history.outcome in ("success", "collision", "timeout") and len(history.times) > 2
    assert history.planner == "sarl" and not history.fallbacks


def test_training_and_the_planner_take_the_same_decision(trained: Path):
    context = make_context("holonomic")
    planner = SarlPlanner(context, {"checkpoint": str(trained)})
    obs = make_observation(n_participants=3)
    tracks = make_tracks(obs)
    scene = scene_from(obs, tracks, context.robot, planner.policy.config.state)
    driver = SarlDriver(planner.policy, training_scenario(ROOT / "scenarios" / "random_dynamic.yaml", 2.0), 0.0,
                        np.random.default_rng(0))
    driver.limits = context.robot
    assert planner.plan(obs, tracks, None).command == driver(obs, tracks, scene)


# ------------------------------------------------------------------ bad input: exit 2, one line
def test_evaluation_seeds_are_refused(tmp_path: Path, capsys: pytest.CaptureFixture[str]):
    assert cli_main(["sarl-train", str(TINY_CONFIG), "--work", str(tmp_path), "--seed-base", "999"]) == 2
    (line,) = capsys.readouterr().err.strip().splitlines()
    assert "seed_base: 999 is below 1000" in line and str(TINY_CONFIG) in line
    assert not (tmp_path / "state.pt").exists()


def test_bad_config_keys_are_one_line_each(tmp_path: Path, capsys: pytest.CaptureFixture[str]):
    bad = tmp_path / "bad.yaml"
    bad.write_text("rl: {episodes: -1, epsilon: 0.3}\nfamilies: {no_such_family: 1.0}\nwork_dir: " + str(tmp_path) + "\n")
    assert cli_main(["sarl-train", str(bad)]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert any(f"{bad}: rl.episodes:" in x for x in lines) and any(f"{bad}: rl.epsilon:" in x for x in lines)
    inside = cli_main(["sarl-train", str(TINY_CONFIG), "--work", str(ROOT / "tmp_sarl")])
    assert inside == 2 and "inside the repository" in capsys.readouterr().err


def test_a_missing_checkpoint_is_one_line_naming_the_training_command(capsys: pytest.CaptureFixture[str]):
    with pytest.raises(UserError) as info:
        SarlPlanner(make_context("holonomic"), {"checkpoint": "no_such_sarl.pt"})
    (line,) = info.value.lines
    assert line.startswith("planner.params.checkpoint: checkpoint no_such_sarl.pt not found")
    assert "jppd sarl-train configs/train_sarl.yaml" in line


def test_a_checkpoint_of_another_control_period_is_refused(trained: Path):
    with pytest.raises(UserError, match="decides every 0.1 s; the scenario's episode.control_period is 0.2 s"):
        SarlPlanner(make_context("holonomic", control_period=0.2), {"checkpoint": str(trained)})


def test_the_tiny_config_is_what_the_tests_name():
    cfg = load_train_config(TINY_CONFIG, {"work_dir": "/tmp/x"})
    assert SarlConfig(dt=0.1, **cfg.model.model_dump()) == TINY
    assert isinstance(SarlPolicy(SarlValueNetwork(TINY.network), TINY).actions(1.0), np.ndarray)
