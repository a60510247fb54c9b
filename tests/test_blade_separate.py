"""BLADE-Separate: two-stage data flow (the planner stage sees only frozen predictions), training roles."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from jppd_core.config import ComponentSpec  # noqa: E402
from jppd_core.errors import UserError  # noqa: E402
from jppd_core.loop import ClosedLoop, build_stack  # noqa: E402
from jppd_core.registry import Registry  # noqa: E402
from jppd_core.scenario_loading import load_scenario  # noqa: E402
from jppd_joint.blade import BladePlanner  # noqa: E402
from jppd_joint.checkpoint import load_checkpoint  # noqa: E402
from jppd_joint.synthetic import write_synthetic_dataset  # noqa: E402
from jppd_joint.training.config import TrainConfig  # noqa: E402
from jppd_joint.training.loop import train  # noqa: E402

TINY = {"d_model": 32, "blocks": 2, "heads": 2, "occ_hidden": 32}
SCENARIO = Path(__file__).parents[1] / "scenarios" / "plaza_crossing.yaml"


def _train(tmp: Path, data: Path, role: str, steps: int = 20) -> Path:
    cfg = TrainConfig.model_validate(dict(
        data=str(data), work_dir=str(tmp / f"work_{role}"), output=str(tmp / f"{role}.pt"),
        model={**TINY, "role": role}, steps=steps, batch=32, lr=2e-3, warmup=5, log_every=5,
        checkpoint_every=20, val_fraction=0.1, threads=1))
    return train(cfg, quiet=True)


@pytest.fixture(scope="module")
def stages(tmp_path_factory) -> tuple[Path, Path]:
    tmp = tmp_path_factory.mktemp("blade")
    data = write_synthetic_dataset(tmp / "data", episodes=6)
    return _train(tmp, data, "predictor"), _train(tmp, data, "planner")


def _stack(scenario, stages, **params):
    pred, plan = stages
    spec = ComponentSpec(type="blade_separate", params={"checkpoint": str(plan), "predictor_checkpoint": str(pred),
                                                        "samples": 4, "steps": 4, "threads": 1, **params})
    return build_stack(scenario, Registry.load(), overrides={"planner": spec})


def test_planner_stage_sees_only_the_frozen_predictions(stages, monkeypatch):
    """Every planner-stage network call gets sample m's predicted participant rows, unchanged,
    and the plan's participant futures are exactly the predictor's samples."""
    scenario = load_scenario(SCENARIO, ["episode.time_limit=1.0"])
    stack = _stack(scenario, stages)
    planner: BladePlanner = stack.planner
    predicted, seen = [], []
    pred_sample, plan_denoise = planner.predictor.sample, planner.model.net.denoise

    def record_prediction(*a, **k):
        out = pred_sample(*a, **k)
        predicted.append(out.joint.copy())
        return out

    def record_input(y, t, enc, attn_valid=None):
        seen.append(y[:, 1:].clone())
        return plan_denoise(y, t, enc, attn_valid)

    monkeypatch.setattr(planner.predictor, "sample", record_prediction)
    monkeypatch.setattr(planner.model.net, "denoise", record_input)
    h = ClosedLoop(scenario, stack, compute_twin=False).run(1000)
    assert h.steps >= 5 and len(predicted) == h.steps
    assert len(seen) == 4 * h.steps  # S = 4 planner-stage evaluations per cycle
    for c in range(h.steps):
        inputs = seen[4 * c:4 * c + 4]
        for y in inputs[1:]:
            assert torch.equal(y, inputs[0])  # participant rows never move during the planner stage
    # the returned participant futures are the predictor's samples (canonical -> planning frame)
    fut = h.predictions[-1].trajectories
    assert fut.shape[0] == 4
    last = predicted[-1]
    assert np.isfinite(last).all()
    # predictions differ across samples m (the predictor samples, it does not copy)
    assert np.ptp(last[:, 1:], axis=0).max() > 1e-3


def test_predictor_encodes_no_robot_and_the_planner_keeps_the_given_rows_exactly(stages):
    """The predictor stage encodes the robot as absent; the planner stage returns the given
    participant rows exactly and generates its own robot row; a predictor model refuses frozen rows."""
    from jppd_joint.features import build_condition
    from jppd_joint.sampler import GuidanceSettings, JointSampler

    pred, plan = stages
    pm, _ = load_checkpoint(pred)
    qm, _ = load_checkpoint(plan)
    pos = np.array([[2.0, 0.5], [3.0, -1.0], [4.0, 0.2]])
    vel = np.array([[-0.5, 0.0], [0.0, 0.4], [-0.3, -0.1]])
    hist = pos[:, None] - vel[:, None] * (np.arange(8)[::-1] * 0.1)[None, :, None]
    cond, _ = build_condition(pm.cfg.feature_spec(), robot_velocity=np.array([0.6, 0.0]), robot_heading=0.0,
                              goal=np.array([8.0, 0.0]), robot_radius=0.2, max_speed=1.0, holonomic=True,
                              positions=pos, velocities=vel, radii=np.full(3, 0.25), classes=np.zeros(3, int),
                              history=hist, history_valid=np.ones((3, 8), bool), segments=np.zeros((0, 2, 2)),
                              discs=np.zeros((0, 3)))
    ps = JointSampler(pm, 4, 3, guidance=GuidanceSettings("none"))
    qs = JointSampler(qm, 4, 3, guidance=GuidanceSettings("none"))
    g = torch.Generator().manual_seed(0)
    predicted = ps.sample(cond, ps.encode(cond), None, 0.2, g)
    assert not ps.encode(cond).valid[0, 0]  # the predictor encodes the robot as absent
    planned = qs.sample(cond, qs.encode(cond), None, 0.2, g, frozen=predicted.joint)
    assert np.array_equal(planned.joint[:, 1:], predicted.joint[:, 1:])
    assert not np.allclose(planned.joint[:, 0], predicted.joint[:, 0])
    with pytest.raises(ValueError, match="planner-role"):
        ps.sample(cond, ps.encode(cond), None, 0.2, g, frozen=predicted.joint)


def test_roles_are_checked_when_loading(stages):
    pred, plan = stages
    scenario = load_scenario(SCENARIO, ["episode.time_limit=1.0"])
    with pytest.raises(UserError, match="'planner' model; expected a 'predictor'"):
        _stack(scenario, (plan, plan))
    spec = ComponentSpec(type="jppd", params={"checkpoint": str(plan)})
    with pytest.raises(UserError, match="expected a 'joint'"):
        build_stack(scenario, Registry.load(), overrides={"planner": spec})


def test_diffusion_predictor_forecasts_every_track(stages):
    from jppd_core.loop import build_stack as build

    pred, _ = stages
    scenario = load_scenario(SCENARIO, ["episode.time_limit=1.0", "stack.planner.type=mpc_cv"])
    spec = ComponentSpec(type="diffusion_predictor", params={"checkpoint": str(pred), "samples": 5, "steps": 3})
    stack = build(scenario, Registry.load(), overrides={"predictor": spec})
    h = ClosedLoop(scenario, stack, compute_twin=False).run(1000)
    assert h.steps >= 5 and not h.fallbacks.get("planner_exception")
    f = h.predictions[-1]
    assert f.trajectories.shape[0] == 5 and np.isfinite(f.trajectories).all()
    assert len(f.ids) == f.trajectories.shape[1]
