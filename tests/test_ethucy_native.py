"""The closed-loop JPPD planner's training regimes on real tracks (jppd_ethucy.native_regimes)."""

from __future__ import annotations

import copy
from pathlib import Path

import numpy as np
import pytest

torch = pytest.importorskip("torch", reason="needs the [ethucy] extra (torch)")

from ethucy_scenes import write_walkers
from jppd_core.errors import UserError
from jppd_core.sim.recorded import RecordedStreams, load_recording
from jppd_ethucy import native_regimes as nr
from jppd_ethucy import regimes as rg
from jppd_ethucy.replay_eval import planner_spec
from jppd_joint.checkpoint import JointModel
from jppd_joint.features import FeatureSpec
from jppd_joint.model_config import ModelConfig
from jppd_joint.safety_cost import CostWeights
from jppd_joint.training.losses import LossWeights, joint_loss

SPEC = FeatureSpec(n_max=4, history=8, horizon=8, dt=0.1)
SMALL = dict(d_model=32, blocks=2, heads=2, occ_hidden=32, n_max=4, horizon=8)


def _walkers(tmp_path: Path, name: str = "scene", peds: int = 3, rows: int = 16, seed: int = 0):
    return load_recording(write_walkers(tmp_path, name, peds, rows, seed), 0.4)


def test_resample_matches_the_replayed_streams(tmp_path: Path) -> None:
    rec = _walkers(tmp_path)
    pos, vel, act = nr.resample(rec, 0.1)
    streams = RecordedStreams(rec.tracks, rec.seconds_per_frame, start_time=0.0)
    assert pos.shape == (61, 3, 2)  # 15 annotation periods of 0.4 s at 0.1 s, both ends included
    for c in (0, 1, 7, 30, 59, 60):
        p, v, a = streams.state(0.1 * c)
        np.testing.assert_allclose(pos[c], p, atol=1e-9)
        np.testing.assert_allclose(vel[c], v, atol=1e-9)
        np.testing.assert_array_equal(act[c], a)


def test_real_windows_put_each_person_in_the_robot_seat_without_imitating_it(tmp_path: Path) -> None:
    rec = _walkers(tmp_path, peds=2)
    w = nr.real_windows([rec], SPEC, stride=4)
    # per ego: cycles 0..60, windows at t = 0, 4, ..., 52 (t + K <= 60), the two before H - 1 dropped
    assert len(w["ego"]) == 2 * (len(range(0, 53, 4)) - 2)
    assert not w["loss_mask"][:, 0].any()  # a pedestrian is not the robot
    assert w["valid"][:, 0].all() and not w["valid"][:, 1:].any()  # the other walker is the participant
    assert w["loss_mask"][:, 1].all()
    # the participant's target: its recorded displacement over the next K cycles, canonical frame
    pos, _, _ = nr.resample(rec, 0.1)
    t, ego, other = 8, 0, 1
    goal = pos[-1, ego] - pos[t, ego]
    c, s = goal / np.linalg.norm(goal)
    rot = np.array([[c, s], [-s, c]])
    expected = (pos[t + 1:t + 9, other] - pos[t, other]) @ rot.T
    np.testing.assert_allclose(w["y0"][0, 1], expected, atol=1e-5)
    np.testing.assert_allclose(w["agent_hist"][0, 0, -1], rot @ (pos[t, other] - pos[t, ego]), atol=1e-5)


def test_a_recording_with_no_long_enough_track_is_a_clear_error(tmp_path: Path) -> None:
    with pytest.raises(UserError, match="no track long enough"):
        nr.real_windows([_walkers(tmp_path, rows=4)], SPEC)


def _net() -> JointModel:
    torch.manual_seed(0)
    return JointModel(ModelConfig(**SMALL, sigma_data=0.5))


def _fields(tmp_path: Path, imitate_robot: bool) -> dict[str, np.ndarray]:
    w = nr.real_windows([_walkers(tmp_path, peds=3, rows=20)], SPEC, stride=4)
    w["loss_mask"][:, 0] = imitate_robot
    return w


def test_samples_without_an_imitated_robot_row_get_no_safety_or_clf_term(tmp_path: Path) -> None:
    net = _net()
    real = _fields(tmp_path, imitate_robot=False)
    batch = {k: torch.from_numpy(v[:8]) for k, v in real.items()}
    extras: dict[str, torch.Tensor] = {}
    _, parts = joint_loss(net, batch, 0.5, LossWeights(robot_mask_rate=0.0), CostWeights(),
                          torch.Generator().manual_seed(0), extras)
    assert parts["safe"] == 0.0 and parts["clf"] == 0.0
    assert extras["y0_hat"].shape == batch["y0"].shape and extras["y0_hat"].requires_grad
    batch["loss_mask"][:, 0] = True  # the same windows with the row imitated do get them
    _, parts = joint_loss(net, batch, 0.5, LossWeights(robot_mask_rate=0.0), CostWeights(),
                          torch.Generator().manual_seed(0))
    assert parts["clf"] > 0.0


def _straight(speed: float, n: int = 64, seed: int = 1) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    """y0_hat (n, 2, 8, 2): participant 1 walks +x at ``speed`` (+- 0.1) m/s, 0.1 s steps (units of sigma 1)."""
    v = speed + 0.1 * torch.randn(n, generator=torch.Generator().manual_seed(seed))
    y0 = torch.zeros(n, 2, 8, 2)
    y0[:, 1, :, 0] = v[:, None] * 0.1 * torch.arange(1, 9, dtype=torch.float32)
    batch = {"valid": torch.ones(n, 1, dtype=torch.bool), "agent_hist": torch.zeros(n, 1, 8, 2)}
    return y0, batch


def test_mmd_term_is_taken_at_the_annotation_rate_and_sees_a_speed_gap() -> None:
    p = rg.RegimeParams(mmd_statistics=("speed",), mmd_samples=128)
    real = {"speed": 1.0 + 0.1 * torch.randn(400, generator=torch.Generator().manual_seed(0))}
    rho = torch.ones(64)
    same, batch = _straight(1.0)
    fast, _ = _straight(2.0)
    m_same = nr.mmd_term(same, rho, batch, 1.0, 0.1, real, p, np.random.default_rng(0))
    m_fast = nr.mmd_term(fast, rho, batch, 1.0, 0.1, real, p, np.random.default_rng(0))
    assert float(m_same["total"]) < 0.1
    assert float(m_fast["total"]) > 0.5
    # a sample that is not the straight walk between the annotation steps does not count: only
    # steps 4 and 8 (0.4 s and 0.8 s) are read
    wiggle = same.clone()
    wiggle[:, 1, [0, 1, 2, 4, 5, 6], 1] += 0.5
    m_wiggle = nr.mmd_term(wiggle, rho, batch, 1.0, 0.1, real, p, np.random.default_rng(0))
    assert float(m_wiggle["total"]) == pytest.approx(float(m_same["total"]))
    assert nr.mmd_term(same, torch.zeros(64), batch, 1.0, 0.1, real, p, np.random.default_rng(0)) is None


def _train(tmp_path: Path, steps: int, **kw):
    syn = _fields(tmp_path, imitate_robot=True)
    real = _fields(tmp_path, imitate_robot=False)
    p = nr.NativeParams(steps=steps, batch=8, warmup=1)
    return nr.train_native("finetune", _net(), syn, p, real=real, **kw)


def test_finetune_is_seeded_and_resumes_to_the_same_weights(tmp_path: Path) -> None:
    states: list[dict] = []
    a, log_a = _train(tmp_path, 6, save_state=lambda s: states.append(copy.deepcopy(s)), state_every=3)
    b, _ = _train(tmp_path, 6)
    for x, y in zip(a.state_dict().values(), b.state_dict().values()):
        torch.testing.assert_close(x, y)
    assert any(not torch.equal(x, y) for x, y in zip(a.state_dict().values(), _net().state_dict().values()))
    assert [s["step"] for s in states] == [3, 6]
    c, log_c = _train(tmp_path, 6, resume=lambda: states[0])  # interrupted after step 3
    for x, y in zip(a.state_dict().values(), c.state_dict().values()):
        torch.testing.assert_close(x, y)
    assert log_c == log_a


def test_corrections_need_their_data_and_zero_shot_is_not_trained(tmp_path: Path) -> None:
    syn = _fields(tmp_path, imitate_robot=True)
    with pytest.raises(UserError, match="zero_shot is jppd.pt"):
        nr.train_native("zero_shot", _net(), syn, nr.NativeParams(steps=1))
    with pytest.raises(UserError, match="needs real windows"):
        nr.train_native("finetune", _net(), syn, nr.NativeParams(steps=1))


def test_replay_planner_names_resolve_to_the_fold_without_the_scene(tmp_path: Path) -> None:
    for name in ("biwi_eth", "biwi_hotel", "students001", "students003", "crowds_zara03"):
        write_walkers(tmp_path, name, 2, 12, seed=len(name))
    assert planner_spec("orca", tmp_path, "students003").type == "orca"
    zero = planner_spec("jppd@zero_shot", tmp_path, "students003")
    assert zero.type == "jppd" and Path(zero.params["checkpoint"]).name == "jppd.pt"
    with pytest.raises(UserError) as exc:
        planner_spec("jppd@finetune", tmp_path, "students003")
    assert "biwi_eth+biwi_hotel+crowds_zara03" in exc.value.lines[0]  # UNIV's training scenes
    assert "jppd predict-train --data DIR --scene SPLIT --models jppd_native@finetune" in exc.value.lines[0]
    assert len(exc.value.lines) == 1
    with pytest.raises(UserError, match="only jppd"):
        planner_spec("orca@mmd", tmp_path, "students003")
    with pytest.raises(UserError, match="no split's test scene"):
        planner_spec("jppd@mmd", tmp_path, "crowds_zara03")


def test_predict_train_refuses_a_missing_synthetic_set_with_exit_2(tmp_path: Path, capsys) -> None:
    from jppd_core import cli

    for name in ("biwi_eth", "students001", "students003"):
        write_walkers(tmp_path, name, 2, 12, seed=len(name))
    rc = cli.main(["predict-train", "--data", str(tmp_path), "--synthetic", str(tmp_path / "nothing"), "--scene", "univ",
                   "--models", "jppd_native@finetune", "--work", str(tmp_path / "work"), "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err
    assert rc == 2 and "manifest.jsonl: not found" in err and "Traceback" not in err
    assert not (tmp_path / "out").exists() and not (tmp_path / "work").exists()  # nothing half-written
