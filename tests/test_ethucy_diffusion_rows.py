"""ETH/UCY diffusion rows: adapter, canonical frame, robot row absent, no leak, training, sampling, checkpoints."""

from __future__ import annotations

import copy
import json
from pathlib import Path

import numpy as np
import pytest

torch = pytest.importorskip("torch", reason="needs the [ethucy] extra (torch)")

from jppd_core import cli
from jppd_core.errors import UserError
from jppd_core.sim.recorded import load_recording
from jppd_ethucy import diffusion_rows as dr
from jppd_ethucy.models import MODELS
from jppd_ethucy.windows import ObservedWindows, Windows, make_windows
from jppd_joint.checkpoint import JointModel
from jppd_joint.features import Condition, FeatureSpec, build_condition
from jppd_joint.model import CDiT
from jppd_joint.safety_cost import CostWeights
from jppd_joint.sampler import GuidanceSettings, JointSampler
from jppd_joint.training.losses import LossWeights, joint_loss

from ethucy_scenes import write_walkers

TINY = dr.DiffusionRowParams(d_model=32, blocks=1, heads=2, batch=16, steps=3, warmup=0)


@pytest.fixture(autouse=True)
def _threads():
    before = torch.get_num_threads()
    yield
    torch.set_num_threads(before)  # the rows set their own count; give the session its own back


def _synthetic_windows(groups: int, per_group: int, seed: int, noise: float = 0.03) -> Windows:
    """Groups of walkers abreast (0.8 m apart), straight at 1-1.5 m/s, shared heading; 20 steps at 0.4 s."""
    rng = np.random.default_rng(seed)
    trajs, frames = [], []
    for g in range(groups):
        head = rng.uniform(0, 2 * np.pi)
        d = np.array([np.cos(head), np.sin(head)])
        speed = rng.uniform(1.0, 1.5)
        origin = rng.uniform(-5, 5, 2)
        for i in range(per_group):
            start = origin + 0.8 * i * np.array([-d[1], d[0]])
            trajs.append(start + np.arange(20)[:, None] * 0.4 * speed * d + noise * rng.normal(size=(20, 2)))
            frames.append(70.0 + 10.0 * g)
    t = np.array(trajs)
    n = len(t)
    obs = ObservedWindows(t[:, :8], ("syn",) * n, np.array(frames), np.arange(n, dtype=float), 0.4)
    return Windows(obs, t[:, 8:])




def _model(name: str = "diffusion_predictor", seed: int = 0, sigma: float = 1.5) -> JointModel:
    torch.manual_seed(seed)
    return JointModel(dr.model_config(name, TINY, sigma)).eval()


def test_canonical_frame_axes_and_exact_round_trip() -> None:
    rng = np.random.default_rng(0)
    hist = rng.normal(size=(5, 8, 2)) * 3.0
    hist[:, -1] = hist[:, -2] + np.array([[0.4, 0.3], [-0.2, 0.5], [0.0, -0.6], [0.3, 0.0], [0.01, 0.02]])
    origin, rot = dr.canonical_frames(hist, 0.4)
    np.testing.assert_array_equal(origin, hist[:, -1])
    v = (hist[:, -1] - hist[:, -2]) / 0.4
    vc = dr.rotate(v, rot)
    np.testing.assert_allclose(vc[:4, 1], 0.0, atol=1e-12)  # x along the last backward velocity
    np.testing.assert_allclose(vc[:4, 0], np.linalg.norm(v[:4], axis=1), atol=1e-12)
    np.testing.assert_array_equal(rot[4], np.eye(2))  # 0.056 m/s: below MIN_HEADING_SPEED, world axes
    pts = rng.normal(size=(5, 13, 12, 2)) * 20.0
    can = dr.to_canonical(pts, origin, rot)
    np.testing.assert_allclose(can[:, 0, 0], dr.rotate(pts[:, 0, 0] - origin, rot), atol=1e-12)
    np.testing.assert_allclose(dr.to_world(can, origin, rot), pts, rtol=0, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(can, axis=-1),
                               np.linalg.norm(pts - origin[:, None, None], axis=-1), atol=1e-12)  # a rotation


def test_samples_match_the_native_condition_layout_and_targets_map_back_exactly() -> None:
    w = _synthetic_windows(3, 4, seed=1)
    cfg = dr.model_config("jppd", TINY)
    obs = w.observed
    slots = dr.training_slots(obs, cfg.n_max)
    s = dr.build_samples(obs.history, slots, cfg, w.future)
    f = s.fields
    assert f["agent_hist"].shape == (12, 12, 8, 2) and f["y0"].shape == (12, 13, 12, 2)
    assert f["loss_mask"].shape == (12, 13, 12) and f["grid"].shape == (12, 16, 16)
    np.testing.assert_array_equal(slots[:, 0], np.arange(12))  # sample w is centred on window w
    np.testing.assert_array_equal(f["valid"].sum(1), 4)  # the whole group, nobody else
    np.testing.assert_array_equal(f["agent_hist"][:, 0, -1], 0.0)  # the centre sits at the origin
    assert not f["loss_mask"][:, 0].any() and not f["y0"][:, 0].any()  # the robot row is absent
    assert not f["ego"].any() and (f["grid"] == 1.0).all()
    # The same layout as features.build_condition (the run-time path) with the centre as the origin.
    b = 5
    c = slots[b, 0]
    mem = slots[b][slots[b] >= 0]
    v = (obs.history[mem, -1] - obs.history[mem, -2]) / 0.4
    org = obs.history[c, -1]
    cond, rot = build_condition(
        FeatureSpec(cfg.n_max, 8, 12, 0.4, cfg.grid, cfg.grid_resolution), robot_velocity=np.zeros(2),
        robot_heading=0.0, goal=v[0] / np.linalg.norm(v[0]), robot_radius=0.0, max_speed=1.0, holonomic=True,
        positions=obs.history[mem, -1] - org, velocities=v, radii=np.full(len(mem), dr.PEDESTRIAN_RADIUS),
        classes=np.zeros(len(mem), int), history=obs.history[mem] - org, history_valid=np.ones((len(mem), 8), bool),
        segments=np.zeros((0, 2, 2)), discs=np.zeros((0, 3)))
    np.testing.assert_allclose(rot, s.rot[b], atol=1e-12)
    np.testing.assert_array_equal(cond.slot_ids[: len(mem)], np.arange(len(mem)))  # same slot order
    np.testing.assert_allclose(cond.agent_hist, f["agent_hist"][b], atol=1e-5)
    np.testing.assert_allclose(cond.agent_feat, f["agent_feat"][b], atol=1e-5)
    np.testing.assert_array_equal(cond.valid, f["valid"][b])
    np.testing.assert_array_equal(cond.grid, f["grid"][b])
    # canonical targets -> world: exactly the ground-truth futures
    back = dr.to_world(f["y0"][:, 1:] + f["agent_hist"][:, :, -1:], s.origin, s.rot)
    present = f["valid"]
    np.testing.assert_allclose(back[present], w.future[slots[present]], rtol=0, atol=1e-12)


def test_large_groups_are_covered_once_with_the_centre_first() -> None:
    w = _synthetic_windows(2, 30, seed=2)  # groups of 30 > n_max = 12
    slots, keep = dr.prediction_slots(w.observed, 12)
    kept = slots[keep]
    assert sorted(kept.tolist()) == list(range(60))  # every window exactly once
    assert keep[:, 0].all()  # a centre is always a window not predicted before
    assert (slots >= 0).all()  # each sample is full: 11 nearest members around its centre
    last = w.observed.history[:, -1]
    d = np.linalg.norm(last[slots] - last[slots[:, :1]], axis=-1)
    assert (np.diff(d, axis=1) >= 0).all()  # slots by distance to the centre
    small = _synthetic_windows(3, 5, seed=3)
    s2, k2 = dr.prediction_slots(small.observed, 12)
    assert len(s2) == 3 and k2.sum() == 15  # a group of <= n_max is one sample


def test_changing_the_future_changes_no_input() -> None:
    w = _synthetic_windows(3, 3, seed=4)
    cfg = dr.model_config("diffusion_predictor", TINY)
    slots = dr.training_slots(w.observed, cfg.n_max)
    a = dr.build_samples(w.observed.history, slots, cfg, w.future)
    other = w.future + np.random.default_rng(0).normal(size=w.future.shape)
    b = dr.build_samples(w.observed.history, slots, cfg, other)
    for k in ("ego", "agent_hist", "hist_valid", "agent_feat", "valid", "grid"):
        np.testing.assert_array_equal(a.fields[k], b.fields[k], err_msg=k)
    np.testing.assert_array_equal(a.rot, b.rot)
    assert not np.allclose(a.fields["y0"], b.fields["y0"])


def test_no_future_leak_into_predictions(tmp_path: Path) -> None:
    """Moving walker 2's first future position changes no prediction of the windows ending before it."""
    path = write_walkers(tmp_path, "s", peds=3, rows=21, seed=5)
    w = make_windows([load_recording(path)])
    row = dr.DiffusionRow(_model())
    before = row.predict(w.observed, 4, 12, np.random.default_rng(0))
    lines = path.read_text().splitlines()
    f, i, x, y = lines[21 + 8].split("\t")  # walker 2, annotated frame 8: future of start 0, history of start 1
    lines[21 + 8] = "\t".join([f, i, repr(float(x) + 1.0), y])
    path.write_text("\n".join(lines) + "\n")
    w2 = make_windows([load_recording(path)])
    first = w2.observed.frame == w.observed.frame.min()
    assert first.sum() == 3 and not np.array_equal(w2.future[first], w.future[first])
    after = row.predict(w2.observed, 4, 12, np.random.default_rng(0))
    np.testing.assert_array_equal(after[:, first], before[:, first])
    assert not np.allclose(after[:, ~first], before[:, ~first])  # where it is history, it matters


@pytest.mark.parametrize("name", ["diffusion_predictor", "jppd"])
def test_the_robot_row_is_absent_in_training_and_sampling(name: str, monkeypatch: pytest.MonkeyPatch) -> None:
    seen: list[torch.Tensor] = []
    real = CDiT.encode

    def spy(self, cond, robot_valid=None):
        seen.append(robot_valid.clone() if robot_valid is not None else torch.ones(1, dtype=torch.bool))
        return real(self, cond, robot_valid)

    monkeypatch.setattr(CDiT, "encode", spy)
    w = _synthetic_windows(4, 3, seed=6)
    net, losses = dr.train_diffusion(w, name, TINY.model_copy(update={"steps": 4}))
    assert net.cfg.role == dr.ROLES[name] and len(seen) == 4 and len(losses) == 4
    dr.DiffusionRow(net).predict(w.observed, 3, 12, np.random.default_rng(0))
    assert len(seen) > 4
    assert all(t.dtype == torch.bool and not t.any() for t in seen)


@pytest.mark.parametrize("role", ["predictor", "joint"])
def test_flow_matching_loss_is_joint_losss_main_term(role: str) -> None:
    name = {v: k for k, v in dr.ROLES.items()}[role]
    w = _synthetic_windows(4, 3, seed=7)
    model = _model(name)
    data = dr.training_samples(w, model.cfg)
    batch = dr.tensors(data)
    ours = dr.flow_matching_loss(model, batch, 1.5, torch.Generator().manual_seed(3))
    weights = LossWeights(lambda_occ=0.0, lambda_safe=0.0, lambda_clf=0.0, robot_mask_rate=1.0)
    _, parts = joint_loss(model, batch, 1.5, weights, CostWeights(), torch.Generator().manual_seed(3))
    assert float(ours.detach()) == pytest.approx(parts["main"], rel=1e-6)
    assert parts["safe"] == 0.0 and parts["clf"] == 0.0  # no robot: the robot terms vanish anyway


def test_training_on_straight_groups_lowers_the_flow_loss_and_is_seeded() -> None:
    train = _synthetic_windows(30, 3, seed=8)
    held = _synthetic_windows(10, 3, seed=9)
    p = dr.DiffusionRowParams(d_model=32, blocks=2, heads=2, batch=32, steps=40, lr=3e-3, warmup=0)
    cfg = dr.model_config("diffusion_predictor", p)
    batch = dr.tensors(dr.training_samples(held, cfg))

    def held_loss(model: JointModel, sigma: float) -> float:
        with torch.no_grad():  # fixed noise and flow times: comparable before / after
            return float(dr.flow_matching_loss(model, batch, sigma, torch.Generator().manual_seed(11)))

    net, losses = dr.train_diffusion(train, "diffusion_predictor", p)
    sigma = net.cfg.sigma_data
    torch.manual_seed(p.seed)
    before = held_loss(JointModel(dr.model_config("diffusion_predictor", p, sigma)), sigma)  # same initialisation
    after = held_loss(net, sigma)
    assert len(losses) == 40 and np.mean(losses[-5:]) < np.mean(losses[:5])
    assert after < 0.7 * before, (before, after)
    again, _ = dr.train_diffusion(train, "diffusion_predictor", p)
    for k, v in net.state_dict().items():
        assert torch.equal(v, again.state_dict()[k]), k


def test_interrupted_training_resumes_to_the_same_weights() -> None:
    w = _synthetic_windows(4, 3, seed=10)
    p = TINY.model_copy(update={"steps": 4})
    states: list[dict] = []
    full, _ = dr.train_diffusion(w, "jppd", p, save_state=lambda s: states.append(copy.deepcopy(s)), state_every=2)
    assert [s["step"] for s in states] == [2, 4]
    mid = states[0]
    resumed, losses = dr.train_diffusion(w, "jppd", p, resume=lambda: mid)
    assert len(losses) == 4
    for k, v in full.state_dict().items():
        assert torch.equal(v, resumed.state_dict()[k]), k


def test_batched_sampler_equals_the_native_joint_sampler_for_the_predictor_role() -> None:
    w = _synthetic_windows(2, 4, seed=13)
    model = _model("diffusion_predictor")
    slots, _ = dr.prediction_slots(w.observed, 12)
    f = dr.build_samples(w.observed.history, slots, model.cfg).fields
    b, m = 1, 5
    start = np.zeros((13, 2), np.float32)
    start[1:] = f["agent_hist"][b, :, -1]
    cond = Condition(f["ego"][b].astype(np.float32), f["agent_hist"][b].astype(np.float32), f["hist_valid"][b],
                     f["agent_feat"][b].astype(np.float32), f["valid"][b], f["grid"][b].astype(np.float32),
                     np.where(slots[b] >= 0, np.arange(12), -1), start)
    sampler = JointSampler(model, steps=10, samples=m, guidance=GuidanceSettings("none"))
    native = sampler.sample(cond, sampler.encode(cond), None, 0.3, torch.Generator().manual_seed(7)).joint
    z = torch.randn((m, 5, 12, 2), generator=torch.Generator().manual_seed(7))  # the draw JointSampler makes
    ours = dr.sample_displacements(model, dr.tensors(f, np.array([b])), z[None], 10)[0]
    np.testing.assert_allclose(ours[:, 1:].numpy(), native[:, 1:5] - start[None, 1:5, None], atol=1e-5)


def test_predictions_are_seeded_shaped_and_world_framed() -> None:
    w = _synthetic_windows(3, 4, seed=12)
    row = dr.DiffusionRow(_model("jppd"))
    a = row.predict(w.observed, 6, 12, np.random.default_rng(3))
    assert a.shape == (6, 12, 12, 2) and np.isfinite(a).all()
    np.testing.assert_array_equal(a, row.predict(w.observed, 6, 12, np.random.default_rng(3)))
    assert not np.allclose(a, row.predict(w.observed, 6, 12, np.random.default_rng(4)))
    assert not np.allclose(a[0], a[1])  # the samples differ: min-of-S is meaningful
    np.testing.assert_array_equal(row.predict(w.observed, 6, 8, np.random.default_rng(3)), a[:, :, :8])
    # Moving a whole scene moves its predictions with it (the frame is relative to the observed people).
    shifted = ObservedWindows(w.observed.history + np.array([100.0, -40.0]), w.observed.scene, w.observed.frame,
                              w.observed.pid, 0.4)
    np.testing.assert_allclose(row.predict(shifted, 6, 12, np.random.default_rng(3)), a + np.array([100.0, -40.0]),
                               atol=1e-4)
    with pytest.raises(UserError, match="trained for 12 steps"):
        row.predict(w.observed, 2, 13, np.random.default_rng(0))


def test_checkpoint_round_trip_role_and_tampering(tmp_path: Path) -> None:
    recs = [load_recording(write_walkers(tmp_path, n, seed=k)) for k, n in enumerate(("b", "a"))]
    path, net = dr.train_and_save("jppd", recs, tmp_path / "ck", TINY)
    assert path == tmp_path / "ck" / "jppd__a+b.pt"
    info = json.loads(path.with_suffix(".json").read_text())
    assert info["meta"]["train_scenes"] == ["a", "b"] and info["config"]["role"] == "joint"
    assert (info["config"]["history"], info["config"]["horizon"], info["config"]["dt"]) == (8, 12, 0.4)
    loaded = dr.diffusion_factory(recs, "jppd", checkpoint_dir=tmp_path / "ck")
    w = make_windows(recs)
    np.testing.assert_array_equal(loaded.predict(w.observed, 3, 12, np.random.default_rng(0)),
                                  dr.DiffusionRow(net).predict(w.observed, 3, 12, np.random.default_rng(0)))
    with pytest.raises(UserError, match="diffusion_predictor: no checkpoint"):
        dr.diffusion_factory(recs, "diffusion_predictor", checkpoint_dir=tmp_path / "ck")
    # a joint-role model under the predictor's name
    (tmp_path / "ck" / "diffusion_predictor__a+b.pt").write_bytes(path.read_bytes())
    (tmp_path / "ck" / "diffusion_predictor__a+b.json").write_text(json.dumps({**info, "model": "diffusion_predictor"}))
    with pytest.raises(UserError, match="a joint model"):
        dr.diffusion_factory(recs, "diffusion_predictor", checkpoint_dir=tmp_path / "ck")
    (tmp_path / "x").mkdir()
    other = [load_recording(write_walkers(tmp_path / "x", n, seed=9)) for n in ("a", "b")]  # same names
    with pytest.raises(UserError, match="trained on different data"):
        dr.diffusion_factory(other, "jppd", checkpoint_dir=tmp_path / "ck")
    raw = bytearray(path.read_bytes())
    raw[-20] ^= 0xFF
    path.write_bytes(bytes(raw))
    with pytest.raises(UserError, match="sha256 .* does not match"):
        dr.load_row(path, "jppd")


@pytest.mark.parametrize("name", ["diffusion_predictor", "jppd"])
def test_missing_checkpoint_exits_2_then_predict_train_trains_it(
        name: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]) -> None:
    assert name in MODELS
    data = tmp_path / "data"
    data.mkdir()
    for k, s in enumerate(("biwi_eth", "biwi_hotel")):
        write_walkers(data, s, seed=k)
    monkeypatch.setattr(dr, "DEFAULT_CHECKPOINT_DIR", tmp_path / "ck")
    args = ["predict-eval", "--data", str(data), "--scene", "eth", "--model", name, "--samples", "3"]
    assert cli.main(args) == 2
    err = capsys.readouterr().err
    assert str(tmp_path / "ck" / f"{name}__biwi_hotel.pt") in err
    assert f"jppd predict-train --data {data} --scene eth --models {name} --checkpoint-dir {tmp_path / 'ck'}" in err
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1
    argv = ["predict-train", "--data", str(data), "--scene", "eth", "--models", name, "--steps", "2", "--out",
            str(tmp_path / "ck"), "--work", str(tmp_path / "work"), "--force"]
    assert cli.main(argv) == 0
    capsys.readouterr()
    info = json.loads((tmp_path / "ck" / f"{name}__biwi_hotel.json").read_text())
    assert info["meta"]["train_scenes"] == ["biwi_hotel"] and info["params"]["steps"] == 2  # never the test scene
    assert (tmp_path / "work" / f"{name}__biwi_hotel.state.pt").is_file()
    assert cli.main(argv + ["--steps", "3"]) == 2  # the last --steps wins: a different run
    assert "training state of another run" in capsys.readouterr().err
    first, _, _ = dr.load_row(tmp_path / "ck" / f"{name}__biwi_hotel.pt", name)
    assert cli.main(argv) == 0  # the same run again (--force): resumes from its finished state
    assert "resuming from" in capsys.readouterr().out
    again, _, _ = dr.load_row(tmp_path / "ck" / f"{name}__biwi_hotel.pt", name)
    for k, v in first.state_dict().items():
        assert torch.equal(v, again.state_dict()[k]), k
    assert cli.main(args) == 0
    assert f"| eth | {name} | 15 |" in capsys.readouterr().out  # 3 walkers x (24 - 20 + 1) windows
