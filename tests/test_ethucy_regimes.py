"""ETH/UCY domain-correction regimes: synthetic windows, robot row, MMD data hygiene and effect, finetune init, CLI."""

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
from jppd_ethucy import regimes as rg
from jppd_ethucy.social_lstm import group_ids
from jppd_ethucy.synthetic import load_synthetic, robot_condition
from jppd_ethucy.windows import make_windows
from jppd_joint import flow
from jppd_joint.checkpoint import sha256_of
from jppd_joint.features import FeatureSpec, build_condition, canonical_rotation
from jppd_joint.synthetic import synthetic_episode

TINY = dr.DiffusionRowParams(d_model=32, blocks=1, heads=2, batch=16, steps=3, warmup=0, lr=1e-3)


@pytest.fixture(autouse=True)
def _threads():
    before = torch.get_num_threads()
    yield
    torch.set_num_threads(before)  # the rows set their own count; give the session its own back


def _episode(seed: int, steps: int = 100, participants: int = 4, speed: float | None = None,
             gap: tuple[int, int] | None = None) -> dict[str, np.ndarray]:
    """A tiny recorded episode (jppd_joint.synthetic) with exactly linear participant tracks.

    speed: every participant walks at this speed [m/s] (else the generator's random velocities);
    gap: participant 0 is inactive over these cycles [lo, hi).
    """
    ep = synthetic_episode(seed, steps=steps, participants=participants)
    if speed is not None:
        rng = np.random.default_rng(seed + 7)
        head = rng.uniform(0, 2 * np.pi, participants)
        v = speed * np.stack([np.cos(head), np.sin(head)], -1)
        p0 = rng.uniform(-3, 3, (participants, 2))
        t = ep["times"]
        ep["part_pos"] = (p0[None] + t[:, None, None] * v[None]).astype(np.float32)
        ep["part_vel"] = np.repeat(v[None], steps + 1, 0).astype(np.float32)
    if gap is not None:
        ep["part_active"][gap[0]:gap[1], 0] = False
    ep["goal"] = np.asarray(ep["goal"], np.float32)
    for k in ("robot_radius", "max_speed", "max_accel"):
        ep[k] = np.float32(ep[k])
    return ep


def _sim_dir(path: Path, episodes: list[dict[str, np.ndarray]], seeds: list[int], outcome: str = "success") -> Path:
    (path / "episodes").mkdir(parents=True)
    lines = []
    for i, (ep, s) in enumerate(zip(episodes, seeds)):
        name = f"episodes/{i:06d}.npz"
        np.savez(path / name, **ep)
        lines.append(json.dumps({"index": i, "file": name, "episode_seed": s, "outcome": outcome}))
    (path / "manifest.jsonl").write_text("\n".join(lines) + "\n")
    return path


def _scene_file(d: Path, name: str, speed: float = 1.0, peds: int = 3, rows: int = 26, seed: int = 0,
                spread: float = 0.0) -> Path:
    """A scene of ``peds`` walkers abreast at ``speed`` [m/s] (+- ``spread``, uniform) with small noise, in every frame."""
    rng = np.random.default_rng(seed)
    lines = []
    for i in range(peds):
        v = np.array([speed + spread * rng.uniform(-1, 1), 0.0])
        xy = np.array([0.0, 0.8 * i]) + np.arange(rows)[:, None] * 0.4 * v + 0.02 * rng.normal(size=(rows, 2))
        lines += [f"{10.0 * k}\t{float(i + 1)}\t{x!r}\t{y!r}\n" for k, (x, y) in enumerate(xy.tolist())]
    path = d / f"{name}.txt"
    path.write_text("".join(lines))
    return path


def _train(args: list[str]) -> int:
    """``jppd predict-train ARGS``."""
    return cli.main(["predict-train", *args])


# --- synthetic windows ---------------------------------------------------------------------------


def test_synthetic_windows_are_subsampled_to_0_4_s_without_future_leak(tmp_path: Path) -> None:
    ep = _episode(1000, steps=100, participants=3, gap=(50, 52))
    syn = load_synthetic(_sim_dir(tmp_path / "sim", [ep], [1000]))
    obs, fut = syn.windows.observed, syn.windows.future
    assert obs.dt == pytest.approx(0.4) and obs.history.shape[1:] == (8, 2) and fut.shape[1:] == (12, 2)
    # participants 1, 2: active for cycles 0..100, phase 0 -> 26 frames, 7 windows each; participant 0's
    # gap (cycles 50, 51) splits it into cycles 0..48 (13 frames, no window) and 52..100 (13 frames, none)
    assert obs.count == 14 and set(obs.pid) == {1.0, 2.0}
    pos = ep["part_pos"].astype(float)
    for w in range(obs.count):
        e, i = int(obs.frame[w]), int(obs.pid[w])
        assert e % 4 == 0  # phase 0: every 4th 0.1 s cycle
        np.testing.assert_array_equal(obs.history[w], pos[e - 28:e + 1:4, i])  # 8 observed, 0.4 s apart
        np.testing.assert_array_equal(fut[w], pos[e + 4:e + 49:4, i])  # 12 future, all after e
        np.testing.assert_allclose(np.diff(obs.history[w], axis=0), np.broadcast_to(0.4 * ep["part_vel"][0, i], (7, 2)), atol=1e-5)
    # co-presence grouping as for the real windows: participants 1 and 2 share every last frame
    g = group_ids(obs)
    assert len(np.unique(g)) == 7 and all((g == k).sum() == 2 for k in np.unique(g))
    np.testing.assert_array_equal(syn.robot.position, ep["robot_pos"][obs.frame.astype(int)])
    # a later phase reads other cycles only
    syn1 = load_synthetic(tmp_path / "sim", phases=(1,))
    assert set((syn1.windows.observed.frame % 4).astype(int)) == {1}


def test_evaluation_seeds_are_refused(tmp_path: Path) -> None:
    d = _sim_dir(tmp_path / "sim", [_episode(1000), _episode(999)], [1000, 999])
    with pytest.raises(UserError, match="episode seed 999 .*>= 1000"):
        load_synthetic(d)


# --- the robot row ---------------------------------------------------------------------------------


def test_robot_row_is_present_for_jppd_on_synthetic_and_absent_elsewhere(tmp_path: Path) -> None:
    ep = _episode(1001, steps=100, participants=3)
    syn = load_synthetic(_sim_dir(tmp_path / "sim", [ep], [1001]))
    cfg_j, cfg_p = dr.model_config("jppd", TINY), dr.model_config("diffusion_predictor", TINY)
    fj, okj = rg.synthetic_fields(syn, "jppd", cfg_j)
    fp, okp = rg.synthetic_fields(syn, "diffusion_predictor", cfg_p)
    assert okj.all() and not okp.any()
    assert fj["loss_mask"][:, 0].all() and np.abs(fj["ego"][:, 8] - 0.2).max() < 1e-6  # robot radius 0.2 m
    assert not fp["loss_mask"][:, 0].any() and not fp["ego"].any() and not fp["y0"][:, 0].any()
    for k in ("agent_hist", "valid", "agent_feat"):  # the participants are the same for both rows
        np.testing.assert_array_equal(fj[k], fp[k])
    # robot target = its displacements over the 12 future steps, in the sample's canonical frame
    obs = syn.windows.observed
    _, rot = dr.canonical_frames(obs.history, 0.4)
    e = obs.frame.astype(int)
    disp = np.stack([ep["robot_pos"][x + 4:x + 49:4] - ep["robot_pos"][x] for x in e]).astype(float)
    np.testing.assert_allclose(fj["y0"][:, 0], dr.rotate(disp, rot), atol=1e-5)
    # real windows: no robot for either row
    (tmp_path / "real").mkdir()
    w = make_windows([load_recording(_scene_file(tmp_path / "real", "a"))])
    fr, okr = rg.real_fields(w, cfg_j)
    assert not okr.any() and not fr["ego"].any() and not fr["loss_mask"][:, 0].any()


def test_robot_ego_features_are_build_conditions_in_the_native_frame(tmp_path: Path) -> None:
    ep = _episode(1002, steps=100, participants=2)
    ep["robot_heading"] = ep["robot_heading"] + 0.3  # heading differs from the goal direction
    syn = load_synthetic(_sim_dir(tmp_path / "sim", [ep], [1002]))
    r = syn.robot.take(np.arange(3))
    rot = np.stack([canonical_rotation(g - p) for g, p in zip(r.goal, r.position)])  # native: x toward the goal
    ego, _, _ = robot_condition(r, rot)
    spec = FeatureSpec(history=8, horizon=12, dt=0.4)
    for b in range(3):
        cond, _ = build_condition(spec, robot_velocity=r.velocity[b], robot_heading=float(r.heading[b]),
                                  goal=r.goal[b] - r.position[b], robot_radius=float(r.radius[b]),
                                  max_speed=float(r.max_speed[b]), holonomic=bool(r.holonomic[b]),
                                  positions=np.zeros((0, 2)), velocities=np.zeros((0, 2)), radii=np.zeros(0),
                                  classes=np.zeros(0, int), history=np.zeros((0, 8, 2)),
                                  history_valid=np.zeros((0, 8), bool), segments=np.zeros((0, 2, 2)),
                                  discs=np.zeros((0, 3)))
        np.testing.assert_allclose(ego[b], cond.ego, atol=1e-5)


def test_the_loss_without_robot_is_the_real_only_rows_loss_and_the_robot_enters_jppds() -> None:
    rng = np.random.default_rng(0)
    torch.manual_seed(0)
    net = dr.JointModel(dr.model_config("jppd", TINY, 1.3))
    b, n = 6, TINY.n_max
    valid = np.zeros((b, n), bool)
    valid[:, :3] = True
    batch = {"ego": torch.randn(b, 11), "agent_hist": torch.randn(b, n, 8, 2), "hist_valid": torch.from_numpy(
        np.repeat(valid[..., None], 8, -1)), "agent_feat": torch.randn(b, n, 7), "valid": torch.from_numpy(valid),
        "grid": torch.ones(b, 16, 16), "y0": torch.from_numpy(rng.normal(size=(b, n + 1, 12, 2)).astype(np.float32)),
        "loss_mask": torch.ones(b, n + 1, 12, dtype=torch.bool)}
    a = rg.regime_loss(net, batch, torch.zeros(b, dtype=torch.bool), 1.3, torch.Generator().manual_seed(5))[0]
    ref = dr.flow_matching_loss(net, batch, 1.3, torch.Generator().manual_seed(5))
    assert float(a.detach()) == float(ref.detach())
    c = rg.regime_loss(net, batch, torch.ones(b, dtype=torch.bool), 1.3, torch.Generator().manual_seed(5), 0.0)[0]
    assert abs(float(c.detach()) - float(ref.detach())) > 1e-4  # the robot row is encoded and scored


# --- MMD -----------------------------------------------------------------------------------------------


def _split_dir(d: Path, test_speed: float) -> Path:
    """eth split: biwi_eth (the test scene, walkers at ``test_speed``) and two training scenes at 1 m/s."""
    d.mkdir(parents=True)
    _scene_file(d, "biwi_eth", speed=test_speed, seed=3)
    _scene_file(d, "hotel_like", speed=1.0, seed=1)
    _scene_file(d, "zara_like", speed=1.0, seed=2)
    return d


def test_predict_train_resumes_and_its_mmd_run_never_reads_the_test_scene(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    sim = _sim_dir(tmp_path / "sim", [_episode(1000 + i, speed=1.4) for i in range(2)], [1000, 1001])
    ck = tmp_path / "ck"
    data0 = _split_dir(tmp_path / "data0", 1.0)
    base = ["--synthetic", str(sim), "--out", str(ck), "--threads", "1", "--scene", "eth"]
    zero_args = base + ["--data", str(data0), "--models", "jppd@zero_shot", "--steps", "2", "--work", str(tmp_path / "w0")]
    assert _train(zero_args) == 0
    first, _, _ = rg.load_regime(ck / "jppd@zero_shot__synthetic.pt", "jppd", "zero_shot")
    assert _train(zero_args) == 0  # up to date: not retrained
    assert "jppd@zero_shot: up to date" in capsys.readouterr().out
    assert _train(zero_args + ["--steps", "3", "--force"]) == 2  # another run's state: refused
    assert "training state of another run" in capsys.readouterr().err
    assert _train(zero_args + ["--force"]) == 0  # the same run: resumes from its saved state, same weights
    assert "resuming from" in capsys.readouterr().out
    again, _, _ = rg.load_regime(ck / "jppd@zero_shot__synthetic.pt", "jppd", "zero_shot")
    for k, v in first.state_dict().items():
        assert torch.equal(v, again.state_dict()[k]), k
    weights = []
    for k, speed in enumerate((1.0, 50.0)):  # an impossible 50 m/s test scene
        data = _split_dir(tmp_path / f"data{k}", speed) if k else data0
        args = base + ["--models", "jppd@mmd", "--data", str(data), "--steps", "3", "--mmd-lambda", "5",
                       "--work", str(tmp_path / f"w{k + 1}"), "--force"]
        assert _train(args) == 0
        path = ck / "jppd@mmd__hotel_like+zara_like.pt"
        net, _, meta = rg.load_regime(path, "jppd", "mmd")
        assert meta["train_scenes"] == ["hotel_like", "zara_like"] and meta["final_loss"]["mmd"] > 0
        weights.append(net.state_dict())
    for k, v in weights[0].items():
        assert torch.equal(v, weights[1][k]), k
    # control: the 50 m/s scene would change the MMD target had it been read
    recs = [load_recording(tmp_path / "data1" / f"{s}.txt") for s in ("hotel_like", "zara_like")]
    with_test = recs + [load_recording(tmp_path / "data1" / "biwi_eth.txt")]
    assert rg.real_statistics(recs)["speed"].max() < 2.0 < rg.real_statistics(with_test)["speed"].max()
    capsys.readouterr()


def _clean_estimate_speed(net: dr.JointModel, fields: dict[str, np.ndarray], rho: float = 0.75) -> float:
    """Median speed [m/s] of the one-step clean estimate Y0_hat on fixed samples and noise (what the term sees)."""
    batch = dr.tensors(fields, np.arange(min(len(fields["ego"]), 64)))
    sigma = net.cfg.sigma_data
    y0 = batch["y0"] / sigma
    z = torch.randn(y0.shape, generator=torch.Generator().manual_seed(123))
    r = torch.full((y0.shape[0],), rho)
    with torch.no_grad():
        y_t = flow.interpolate(y0, z, r)
        v = net.net.denoise(y_t, r, net.net.encode(batch, torch.zeros(y0.shape[0], dtype=torch.bool)))
        y0_hat = flow.clean_estimate(y_t, v, r) * sigma
    return float(rg.predicted_statistics(y0_hat, batch, 0.4)["speed"].median())


def test_the_mmd_term_moves_predicted_speeds_toward_the_real_ones(tmp_path: Path) -> None:
    # synthetic walkers at 2 m/s; unlabelled real walkers at 1 +- 0.3 m/s; the speed statistic only
    sim = _sim_dir(tmp_path / "sim", [_episode(1000 + i, speed=2.0, participants=4) for i in range(3)],
                   [1000, 1001, 1002])
    syn = load_synthetic(sim)
    (tmp_path / "real").mkdir()
    real = [load_recording(_scene_file(tmp_path / "real", f"r{k}", speed=1.0, seed=k, peds=6, spread=0.3))
            for k in range(2)]
    stats = rg.real_statistics(real)
    assert abs(float(stats["speed"].median()) - 1.0) < 0.1
    model = "diffusion_predictor"
    fields, ok = rg.synthetic_fields(syn, model, dr.model_config(model, TINY))
    zero, _ = rg.train_regime(model, "zero_shot", fields, ok, TINY.model_copy(update={"steps": 400}))
    p = TINY.model_copy(update={"steps": 100})
    y0_hat_speed, mean_speed, mmd_first, mmd_last = {}, {}, {}, {}
    for lam in (0.0, 5.0):
        rp = rg.RegimeParams(mmd_lambda=lam, mmd_samples=256, mmd_statistics=("speed",))
        net, log = rg.train_regime(model, "mmd", fields, ok, p, rp, init=zero, real_stats=stats)
        y0_hat_speed[lam] = _clean_estimate_speed(net, fields)
        pred = dr.DiffusionRow(net).predict(syn.windows.observed, 4, 12, np.random.default_rng(0))
        start = syn.windows.observed.history[:, -1]
        mean_speed[lam] = float(np.linalg.norm(pred[:, :, -1] - start, axis=-1).mean() / 4.8)  # over the 4.8 s
        if lam:
            mmd_first[lam] = np.nanmean([r["mmd"] for r in log[:20]])
            mmd_last[lam] = np.nanmean([r["mmd"] for r in log[-20:]])
    # the flow loss alone keeps the synthetic 2 m/s; the MMD term pulls toward the real 1 m/s
    assert mean_speed[0.0] > 1.9
    assert mean_speed[5.0] < mean_speed[0.0] - 0.15
    assert abs(y0_hat_speed[5.0] - 1.0) < abs(y0_hat_speed[0.0] - 1.0) - 0.15
    assert mmd_last[5.0] < 0.85 * mmd_first[5.0]


# --- finetune, resume, checkpoints, CLI -------------------------------------------------------------


def test_finetune_starts_from_the_zero_shot_weights(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    sim = _sim_dir(tmp_path / "sim", [_episode(1000, speed=1.4)], [1000])
    syn = load_synthetic(sim)
    (tmp_path / "real").mkdir()
    real = [load_recording(_scene_file(tmp_path / "real", "a"))]
    ck = tmp_path / "ck"
    monkeypatch.setattr(dr, "DEFAULT_CHECKPOINT_DIR", tmp_path / "shipped")  # no shipped zero-shot to fall back on
    with pytest.raises(UserError, match="jppd predict-train .*--models jppd@zero_shot"):
        rg.train_and_save_regime("jppd", "finetune", ck, train=real, params=TINY)
    zpath, zero = rg.train_and_save_regime("jppd", "zero_shot", ck, synthetic=syn, params=TINY)
    path, net = rg.train_and_save_regime("jppd", "finetune", ck, train=real, params=TINY.model_copy(update={"steps": 0}))
    for k, v in zero.state_dict().items():
        assert torch.equal(v, net.state_dict()[k]), k
    _, _, meta = rg.load_regime(path, "jppd", "finetune")
    assert meta["init_sha256"] == sha256_of(zpath) and meta["train_scenes"] == ["a"]
    assert net.cfg.sigma_data == zero.cfg.sigma_data  # the zero-shot scale is kept
    _, moved = rg.train_and_save_regime("jppd", "finetune", ck, train=real, params=TINY.model_copy(update={"steps": 2}))
    assert any(not torch.equal(v, moved.state_dict()[k]) for k, v in zero.state_dict().items())
    # served under its protocol name; a checkpoint of another regime is refused
    assert isinstance(rg.regime_factory(real, "jppd@finetune", ck), dr.DiffusionRow)
    path.rename(ck / "x.pt")
    zpath.rename(path)
    (ck / "jppd@zero_shot__synthetic.pt.sha256").rename(path.with_suffix(".pt.sha256"))
    zpath.with_suffix(".json").rename(path.with_suffix(".json"))
    with pytest.raises(UserError, match="a zero_shot checkpoint; expected jppd@finetune"):
        rg.regime_factory(real, "jppd@finetune", ck)


def test_interrupted_regime_training_resumes_to_the_same_weights(tmp_path: Path) -> None:
    syn = load_synthetic(_sim_dir(tmp_path / "sim", [_episode(1000, speed=1.4)], [1000]))
    cfg = dr.model_config("jppd", TINY)
    fields, ok = rg.synthetic_fields(syn, "jppd", cfg)
    p = TINY.model_copy(update={"steps": 4})
    full, _ = rg.train_regime("jppd", "zero_shot", fields, ok, p)
    saved: list[dict] = []
    # deep copies: a state dict's tensors are the live parameters, which the next steps change
    rg.train_regime("jppd", "zero_shot", fields, ok, p, save_state=lambda s: saved.append(copy.deepcopy(s)),
                    state_every=2)
    assert [s["step"] for s in saved] == [2, 4]
    torch.save(saved[0], tmp_path / "s.pt")
    resumed, _ = rg.train_regime("jppd", "zero_shot", fields, ok, p,
                                 resume=lambda: torch.load(tmp_path / "s.pt", weights_only=True))
    for k, v in full.state_dict().items():
        assert torch.equal(v, resumed.state_dict()[k]), k


def test_missing_regime_checkpoint_exits_2_with_the_training_command(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]) -> None:
    data = _split_dir(tmp_path / "data", 1.0)
    monkeypatch.setattr(dr, "DEFAULT_CHECKPOINT_DIR", tmp_path / "ck")
    for name, stem in (("diffusion_predictor@zero_shot", "synthetic"), ("jppd@mmd", "hotel_like+zara_like")):
        args = ["predict-eval", "--data", str(data), "--scene", "eth", "--model", name, "--samples", "2"]
        assert cli.main(args) == 2
        err = capsys.readouterr().err
        assert str(tmp_path / "ck" / f"{name}__{stem}.pt") in err and "Traceback" not in err
        assert len(err.strip().splitlines()) == 1
        assert f"jppd predict-train --data {data} --scene eth --models {name} --checkpoint-dir {tmp_path / 'ck'} " \
               "--synthetic SIMDIR" in err
    argv = ["--models", "jppd@finetune", "--data", str(data), "--scene", "eth", "--out", str(tmp_path / "ck"),
            "--work", str(tmp_path / "w")]
    assert _train(argv) == 2  # no zero-shot checkpoint to start from (none shipped here either)
    err = capsys.readouterr().err
    assert "--models jppd@finetune: starts from jppd@zero_shot" in err and len(err.strip().splitlines()) == 1
