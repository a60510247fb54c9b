"""The optional ego features (route direction, rest and no-progress clocks) of ego_context.py."""

from __future__ import annotations

import numpy as np
import pytest

from jppd_joint.ego_context import (CLOCK_CLIP, PROGRESS_STEP, EgoContext, extra_features, point_ahead,
                                    static_route)

# a 10 m x 4 m room split by a wall at x = 5 with an opening at y in [3, 4]
WALLS = np.array([[[0, 0], [10, 0]], [[10, 0], [10, 4]], [[10, 4], [0, 4]], [[0, 4], [0, 0]],
                  [[5, 0], [5, 3]]], float)
NO_DISCS = np.zeros((0, 3))


def test_point_ahead_walks_along_the_route_and_stops_at_its_end():
    route = np.array([[0.0, 0.0], [2.0, 0.0], [2.0, 2.0]])
    np.testing.assert_allclose(point_ahead(route, np.array([0.5, 0.3]), 2.0), [2.0, 0.5], atol=1e-12)
    np.testing.assert_allclose(point_ahead(route, np.array([2.1, 1.5]), 2.0), [2.0, 2.0], atol=1e-12)


def test_the_route_goes_through_the_opening_not_straight_at_the_goal():
    start, goal = np.array([2.0, 1.0]), np.array([8.0, 1.0])
    route = static_route(WALLS, NO_DISCS, start, goal, 0.2)
    assert route is not None and route[:, 1].max() > 3.0  # up through the opening
    ctx = EgoContext(("route",), 0.2, 0.1)
    point, clocks = ctx.update(start, np.zeros(2), goal, lambda: (WALLS, NO_DISCS))
    assert clocks == ()
    direction = extra_features(("route",), point - start, clocks, np.eye(2))
    assert direction[1] > 0.5 and abs(np.linalg.norm(direction) - 1.0) < 1e-6  # mostly up, a unit vector


def test_the_route_is_computed_once_and_again_only_when_the_robot_strays():
    calls = []

    def geometry():
        calls.append(1)
        return WALLS, NO_DISCS

    ctx = EgoContext(("route",), 0.2, 0.1)
    goal = np.array([8.0, 1.0])
    ctx.update(np.array([2.0, 1.0]), np.zeros(2), goal, geometry)
    ctx.update(np.array([2.3, 1.2]), np.zeros(2), goal, geometry)
    assert len(calls) == 1
    ctx.update(np.array([1.0, 3.6]), np.zeros(2), goal, geometry)  # far off the route
    assert len(calls) == 2


def test_the_clocks_count_rest_and_lack_of_progress_and_restart():
    ctx = EgoContext(("rest", "progress"), 0.2, 0.1)
    goal = np.array([10.0, 0.0])
    none = lambda: (WALLS, NO_DISCS)  # noqa: E731
    for _ in range(5):  # at rest: both clocks run
        _, clocks = ctx.update(np.zeros(2), np.zeros(2), goal, none)
    # rest counts from the first cycle (as the data's rest clock does); progress from the next
    assert clocks == pytest.approx((0.5 / CLOCK_CLIP, 0.4 / CLOCK_CLIP))
    # jiggling: moving (rest clock restarts) but getting nowhere (progress clock runs)
    _, clocks = ctx.update(np.array([0.1, 0.0]), np.array([0.5, 0.0]), goal, none)
    assert clocks == pytest.approx((0.0, 0.5 / CLOCK_CLIP))
    _, clocks = ctx.update(np.array([PROGRESS_STEP, 0.0]), np.array([0.5, 0.0]), goal, none)
    assert clocks == pytest.approx((0.0, 0.0))
    for _ in range(200):  # clipped
        _, clocks = ctx.update(np.array([PROGRESS_STEP, 0.0]), np.zeros(2), goal, none)
    assert clocks == (1.0, 1.0)


def test_unknown_extras_are_refused():
    with pytest.raises(ValueError, match="ego_extras"):
        EgoContext(("speedometer",), 0.2, 0.1)


def test_training_windows_carry_the_extras_replayed_from_the_first_cycle():
    from jppd_joint.features import EGO_FEATURES, FeatureSpec
    from jppd_joint.synthetic import synthetic_episode
    from jppd_joint.training.dataset import episode_windows, rest_durations

    ep = synthetic_episode(1000, steps=60, participants=2)
    ep["robot_vel"][10:30] = 0.0  # a 2 s rest
    spec = FeatureSpec(ego_extras=("route", "rest", "progress"))
    w = episode_windows(ep, spec)
    plain = episode_windows(ep, FeatureSpec())
    assert w["ego"].shape[1] == EGO_FEATURES + 4
    np.testing.assert_array_equal(w["ego"][:, :EGO_FEATURES], plain["ego"])  # the base features unchanged
    rest = np.minimum(rest_durations(ep["robot_vel"].astype(float), spec.dt), CLOCK_CLIP) / CLOCK_CLIP
    np.testing.assert_allclose(w["ego"][:, EGO_FEATURES + 2], rest[: len(w["ego"])], atol=1e-6)
    route = w["ego"][:, EGO_FEATURES:EGO_FEATURES + 2]
    np.testing.assert_allclose(np.linalg.norm(route, axis=1), 1.0, atol=1e-5)


def test_the_planner_sees_the_extras_that_training_cuts_from_its_episode(tmp_path, monkeypatch):
    """Closed loop with a tiny model that reads the extras, then the recorded episode through the
    training windows: the extras agree cycle by cycle (route, rest, progress)."""
    torch = pytest.importorskip("torch")  # noqa: F841
    from pathlib import Path

    import jppd_joint.planner as planner_mod
    from jppd_core.config import ComponentSpec
    from jppd_core.loop import ClosedLoop, build_stack
    from jppd_core.registry import Registry
    from jppd_core.scenario_loading import load_scenario
    from jppd_joint.datagen.recording import episode_arrays
    from jppd_joint.features import EGO_FEATURES
    from jppd_joint.synthetic import write_synthetic_dataset
    from jppd_joint.training.config import TrainConfig
    from jppd_joint.training.dataset import episode_windows
    from jppd_joint.training.loop import train

    extras = ["route", "rest", "progress"]
    data = write_synthetic_dataset(tmp_path / "data", episodes=2)
    cfg = TrainConfig.model_validate(dict(
        data=str(data), work_dir=str(tmp_path / "work"), output=str(tmp_path / "m.pt"), steps=2, batch=8,
        warmup=1, log_every=1, checkpoint_every=2, val_fraction=0.5, threads=1,
        model={"d_model": 16, "blocks": 1, "heads": 2, "occ_hidden": 16, "ego_extras": extras}))
    out = train(cfg, quiet=True)
    seen: list[np.ndarray] = []
    build = planner_mod.build_condition

    def spy(*args, **kwargs):
        cond, rot = build(*args, **kwargs)
        seen.append(cond.ego.copy())
        return cond, rot

    monkeypatch.setattr(planner_mod, "build_condition", spy)
    scenario = load_scenario(Path(__file__).parents[1] / "scenarios" / "corridor_bottleneck.yaml",
                             ["episode.time_limit=4", "stack.tracker.type=ground_truth",
                              "stack.safety_filter.type=passthrough", "stack.guidance.type=none"])
    spec = ComponentSpec(type="jppd", params={"checkpoint": str(out), "samples": 2, "steps": 2,
                                              "guidance": "none", "trust_checkpoint": True})
    stack = build_stack(scenario, Registry.load(), overrides={"planner": spec})
    loop = ClosedLoop(scenario, stack, compute_twin=False)
    h = loop.run(1000)
    arrays = episode_arrays(h, loop.world.static_map, True)
    w = episode_windows(arrays, stack.planner.cfg.feature_spec())
    n = len(w["ego"])
    assert n > 10 and len(seen) >= n
    np.testing.assert_allclose(np.stack(seen[:n])[:, EGO_FEATURES:], w["ego"][:, EGO_FEATURES:], atol=1e-4)
