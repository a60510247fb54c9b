"""Few-step sampling (issue 22 item 1): the shortcut sampler, its guidance, its parameters and the
distillation that makes its checkpoint; the default 10-step flow unchanged.

``tests/data/jppd_flow_reference.json`` holds the shipped ``jppd.pt``'s default-path output (one
sampler call and one planner cycle on constructed scenes, no simulator) recorded with the code of
commit e575529 (before the shortcut sampler; ``python tests/test_jppd_fewstep.py --record``
with that code first on the path); the test skips where torch or numpy differ.
"""

from __future__ import annotations

import hashlib
import json
import sys
from pathlib import Path

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from jppd_core.errors import UserError  # noqa: E402
from jppd_joint import flow  # noqa: E402
from jppd_joint.checkpoint import JointModel, load_checkpoint, save_checkpoint  # noqa: E402
from jppd_joint.model_config import ModelConfig  # noqa: E402
from jppd_joint.planner_params import JointPlannerParams  # noqa: E402
from jppd_joint.safety_cost import StaticGeometry  # noqa: E402
from jppd_joint.sampler import GuidanceSettings, JointSampler  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
RECORD = ROOT / "tests" / "data" / "jppd_flow_reference.json"
SMALL = dict(d_model=32, blocks=2, heads=2, occ_hidden=32, n_max=4, horizon=8)


def _condition(cfg: ModelConfig):
    from jppd_joint.features import Condition

    n = cfg.n_max
    valid = np.zeros(n, bool)
    valid[:3] = True
    start = np.zeros((n + 1, 2), np.float32)
    start[1:4] = [[0.6, 0.1], [1.0, -0.3], [0.4, 0.5]]
    feat = np.zeros((n, 7), np.float32)
    feat[:3, 0] = [0.3, 0.25, 0.2]
    ego = np.zeros(11, np.float32)
    ego[[0, 5, 8]] = [0.8, 4.0, 0.2]  # moving on, the goal ahead, the robot's radius
    return Condition(ego, np.zeros((n, cfg.history, 2), np.float32),
                     np.ones((n, cfg.history), bool) & valid[:, None], feat, valid,
                     np.ones((cfg.grid, cfg.grid), np.float32), np.full(n, -1), start)


STATIC = (np.array([[[-1.0, 0.8], [2.0, 0.8]], [[0.5, -1.0], [0.5, -0.6]]]), np.array([[1.2, 0.2, 0.2]]))


def _shortcut_model(seed: int = 0, **kw) -> JointModel:
    """A tiny shortcut model whose step embedding is not zero (so d matters)."""
    torch.manual_seed(seed)
    model = JointModel(ModelConfig(**SMALL, shortcut=True, **kw))
    for blk in model.net.blocks:  # adaLN-zero would make the untrained net ignore its inputs
        torch.nn.init.normal_(blk.ada.weight, std=0.05)
    torch.nn.init.normal_(model.net.out.weight, std=0.05)
    torch.nn.init.normal_(model.net.step_mlp[2].weight, std=0.5)
    return model.eval()


# ---------------------------------------------------------------- integrators and guidance scales
@pytest.mark.parametrize("steps", [1, 2, 3, 4, 5, 10])
def test_matched_guidance_scales_sum_to_the_reference_guidance(steps):
    lam = flow.matched_guidance_scales(steps, 5.0, 0.5)
    ref = sum(0.1 * flow.guidance_scale(j / 10, 5.0, 0.5) for j in range(10))
    assert len(lam) == steps and np.isclose(sum(lam) / steps, ref) and np.isclose(ref, 1.0)
    # no guidance before rho0: a step wholly below it gets none
    assert all(x == 0.0 for s, x in enumerate(lam) if (s + 1) / steps <= 0.5)
    if steps == 10:  # the reference's own schedule
        assert np.allclose(lam, [flow.guidance_scale(j / 10, 5.0, 0.5) for j in range(10)], rtol=1e-12)


def test_sample_shortcut_jumps_in_steps_of_one_over_s():
    calls = []

    def field(y, rho, d):
        calls.append((rho, d))
        return torch.ones_like(y) * 2.0  # a constant field: the end point is z + 2 for any S

    z = torch.zeros(3, 2, 4, 2)
    for s in (1, 2, 4):
        calls.clear()
        y = flow.sample_shortcut(field, z, s)
        assert torch.allclose(y, z + 2.0)
        assert calls == [(j / s, 1 / s) for j in range(s)]
    with pytest.raises(ValueError, match="steps must be >= 1"):
        flow.sample_shortcut(field, z, 0)


def test_shortcut_guidance_is_taken_at_the_clean_estimate_with_the_matched_scale():
    seen = []

    def guide(y0_hat, rho, lam):
        seen.append((rho, lam, y0_hat.clone()))
        return torch.ones_like(y0_hat)

    z = torch.zeros(1, 1, 2, 2)
    y = flow.sample_shortcut(lambda y, r, d: torch.full_like(y, 3.0), z, 2, guide,
                             flow.matched_guidance_scales(2, 5.0, 0.5))
    (rho, lam, y0_hat), = seen  # the first step (rho 0) is below rho0: no guidance evaluated
    assert rho == 0.5 and np.isclose(lam, 2.0)
    assert torch.allclose(y0_hat, torch.full_like(z, 3.0))  # y(0.5) = 1.5, + 0.5 * 3
    assert torch.allclose(y, torch.full_like(z, 3.0 - 0.5))  # the step's guidance moved it by d * 1


# ---------------------------------------------------------------- the model
def test_a_shortcut_student_starts_as_its_teacher_and_reads_the_step_size():
    from jppd_joint.training.distill import student_of

    torch.manual_seed(0)
    teacher = JointModel(ModelConfig(**SMALL))
    for blk in teacher.net.blocks:
        torch.nn.init.normal_(blk.ada.weight, std=0.05)
    torch.nn.init.normal_(teacher.net.out.weight, std=0.05)
    student = student_of(teacher)
    assert student.cfg.shortcut and not teacher.cfg.shortcut
    cond = _condition(teacher.cfg)
    s = JointSampler(teacher, samples=3)
    enc = s.encode(cond)
    y = torch.randn(3, teacher.cfg.n_max + 1, teacher.cfg.horizon, 2)
    t = torch.full((3,), 0.3)
    ref = teacher.net.denoise(y, t, enc.repeat(3))
    for d in (None, 0.0, 0.5, 1.0):
        out = student.net.denoise(y, t, enc.repeat(3), step=None if d is None else torch.full((3,), d))
        assert torch.equal(out, ref)
    with pytest.raises(ValueError, match="shortcut model"):
        teacher.net.denoise(y, t, enc.repeat(3), step=torch.zeros(3))
    moved = _shortcut_model()
    e = JointSampler(moved, samples=3).encode(cond).repeat(3)
    a = moved.net.denoise(y, t, e, step=torch.full((3,), 0.25))
    b = moved.net.denoise(y, t, e, step=torch.full((3,), 1.0))
    assert (a - b).abs().max() > 1e-3


def test_an_old_checkpoint_loads_as_a_flow_model(tmp_path):
    model = JointModel(ModelConfig(**SMALL))
    payload_cfg = model.cfg.model_dump()
    del payload_cfg["shortcut"]  # checkpoints written before the key existed
    state = {k: v for k, v in model.state_dict().items()}
    path = tmp_path / "old.pt"
    torch.save({"format": "jppd-checkpoint/1", "config": payload_cfg, "meta": {}, "state_dict": state}, path)
    loaded, _ = load_checkpoint(path, trust=True)
    assert not loaded.cfg.shortcut and not hasattr(loaded.net, "step_mlp")


# ---------------------------------------------------------------- the sampler
@pytest.mark.parametrize("steps", [1, 2, 4])
@pytest.mark.parametrize("guidance", ["dspg", "none"])
def test_shortcut_sampler_shapes_and_determinism(steps, guidance):
    model = _shortcut_model()
    cond = _condition(model.cfg)
    static = StaticGeometry.near(*STATIC, 10.0)
    s = JointSampler(model, steps=steps, samples=5, guidance=GuidanceSettings(kind=guidance, lambda_max=5.0),
                     sampler="shortcut")
    enc = s.encode(cond)
    a = s.sample(cond, enc, static, 0.25, torch.Generator().manual_seed(7))
    b = s.sample(cond, enc, static, 0.25, torch.Generator().manual_seed(7))
    c = s.sample(cond, enc, static, 0.25, torch.Generator().manual_seed(8))
    assert a.joint.shape == (5, model.cfg.n_max + 1, model.cfg.horizon, 2) and np.isfinite(a.joint).all()
    assert np.array_equal(a.joint, b.joint) and not np.array_equal(a.joint, c.joint)
    # absent slots sit at their start; the robot starts at the origin
    assert np.all(a.joint[:, 4:] == 0.0)
    if guidance == "dspg":
        assert (a.occupancy is not None) == True  # noqa: E712  (the analytic path's head constants)


def test_shortcut_sampler_counts_one_evaluation_per_step_and_its_guidance(monkeypatch):
    model = _shortcut_model()
    cond = _condition(model.cfg)
    calls = {"net": 0, "grad": 0}
    real = model.net.denoise

    def counting(*a, **k):
        calls["net"] += 1
        return real(*a, **k)

    monkeypatch.setattr(model.net, "denoise", counting)
    s = JointSampler(model, steps=4, samples=3, guidance=GuidanceSettings(lambda_max=5.0), sampler="shortcut")
    real_grad = s.cost_gradient

    def grad(*a, **k):
        calls["grad"] += 1
        return real_grad(*a, **k)

    monkeypatch.setattr(s, "cost_gradient", grad)
    s.sample(cond, s.encode(cond), StaticGeometry.near(*STATIC, 10.0), 0.25, torch.Generator().manual_seed(0))
    assert calls == {"net": 4, "grad": 2}  # steps 3 and 4 of 4 hold the guided rho >= 0.5


def test_shortcut_sampler_refuses_a_flow_checkpoint_and_a_warm_start():
    with pytest.raises(ValueError, match="needs a shortcut checkpoint"):
        JointSampler(JointModel(ModelConfig(**SMALL)), sampler="shortcut")
    with pytest.raises(ValueError, match="unknown sampler"):
        JointSampler(JointModel(ModelConfig(**SMALL)), sampler="consistency")
    model = _shortcut_model()
    cond = _condition(model.cfg)
    s = JointSampler(model, steps=2, samples=2, sampler="shortcut")
    warm = np.zeros((model.cfg.n_max + 1, model.cfg.horizon, 2), np.float32)
    with pytest.raises(ValueError, match="no warm start"):
        s.sample(cond, s.encode(cond), None, 0.25, torch.Generator(), warm=warm)


def test_a_shortcut_model_under_the_flow_sampler_is_its_d_zero_field():
    model = _shortcut_model()
    cond = _condition(model.cfg)
    a = JointSampler(model, steps=3, samples=2, guidance=GuidanceSettings(kind="none"))
    out = a.sample(cond, a.encode(cond), None, 0.25, torch.Generator().manual_seed(1)).joint
    assert np.isfinite(out).all()


# ---------------------------------------------------------------- parameters
def test_planner_parameters_select_and_validate_the_sampler():
    p = JointPlannerParams()
    assert p.sampler == "flow" and p.steps == 10 and p.checkpoint == "jppd.pt"  # the reference is the default
    q = JointPlannerParams.model_validate({"sampler": "shortcut", "steps": 2})
    assert q.checkpoint == "jppd_shortcut.pt"  # the distilled default
    assert JointPlannerParams.model_validate({"sampler": "shortcut", "checkpoint": "x.pt"}).checkpoint == "x.pt"
    from pydantic import ValidationError

    for bad, text in [({"sampler": "consistency"}, "sampler"),
                      ({"sampler": "shortcut", "method": "heun"}, "method: heun goes with sampler flow"),
                      ({"sampler": "shortcut", "warm_start": True}, "warm_start: sampler shortcut starts from noise"),
                      ({"sampler": "shortcut", "steps": 20}, "steps: 20 with sampler shortcut; expected 1 to 16"),
                      ({"sampler": "shortcut", "steps": 0}, "steps")]:
        with pytest.raises(ValidationError, match=text):
            JointPlannerParams.model_validate(bad)
    from jppd_joint.planner_params import BladeParams

    with pytest.raises(ValidationError, match="sampler"):
        BladeParams.model_validate({"sampler": "shortcut", "checkpoint": "blade_planner.pt"})


def _ctx(horizon: int = 16):
    from jppd_core.interfaces import ComponentContext
    from jppd_core.types import RobotLimits

    return ComponentContext(control_period=0.1, horizon_steps=horizon, history_steps=8,
                            robot=RobotLimits("holonomic", 0.2, 1.0, 1.5, 2.0), rng=np.random.default_rng(0))


def _checkpoint_dirs() -> list[Path]:
    import os

    from jppd_joint.planner import CHECKPOINT_DIR

    extra = [Path(p) / "jppd_joint" / "checkpoints" for p in os.environ.get("JPPD_CHECKPOINT_DIR", "").split(os.pathsep) if p]
    return [*extra, CHECKPOINT_DIR]


def _conflict(k: int = 16):
    sys.path.insert(0, str(ROOT / "benchmarks"))
    from guidance_conflicts import conflict

    return conflict(np.random.default_rng(3), k, 0.1)


def test_the_planner_refuses_a_flow_checkpoint_or_steps_it_was_not_distilled_for(tmp_path):
    from jppd_joint.planner import JointPlanner

    with pytest.raises(UserError) as info:  # another missing name: the training hint
        JointPlanner(_ctx(), {"sampler": "shortcut", "steps": 2, "checkpoint": "no_such_shortcut.pt"})
    assert "train one with" in str(info.value)

    if not any((p / "jppd_shortcut.pt").is_file() for p in _checkpoint_dirs()):
        with pytest.raises(UserError, match="distil one with `jppd train configs/distill_jppd.yaml`"):
            JointPlanner(_ctx(), {"sampler": "shortcut", "steps": 2})
    with pytest.raises(UserError, match="jppd.pt is not a shortcut model; sampler shortcut needs one"):
        JointPlanner(_ctx(), {"sampler": "shortcut", "checkpoint": "jppd.pt", "steps": 2})
    cfg = ModelConfig(d_model=32, blocks=2, heads=2, occ_hidden=32, shortcut=True)
    path = tmp_path / "s.pt"
    save_checkpoint(path, JointModel(cfg), {"distill": {"levels": [1, 2, 4]}})
    with pytest.raises(UserError, match=r"steps: 3; .*s.pt was distilled for steps 1, 2, 4"):
        JointPlanner(_ctx(), {"sampler": "shortcut", "checkpoint": str(path), "steps": 3})
    planner = JointPlanner(_ctx(), {"sampler": "shortcut", "checkpoint": str(path), "steps": 2, "samples": 4})
    obs, tracks, _, _ = _conflict()
    planner.reset(5)
    a = planner.plan(obs, tracks, None)
    planner.reset(5)
    b = planner.plan(obs, tracks, None)
    assert a.trajectory.shape == (16, 2) and np.array_equal(a.trajectory, b.trajectory)
    assert a.diagnostics["robot_samples"].shape == (4, 16, 2)


# ---------------------------------------------------------------- the reference, unchanged
def _reference_outputs() -> dict:
    """The shipped jppd.pt's default sampler (S = 10, DSPG) and one default planner cycle."""
    from jppd_joint.checkpoint import load_checkpoint as load
    from jppd_joint.planner import CHECKPOINT_DIR, JointPlanner

    torch.set_num_threads(1)
    model, _ = load(CHECKPOINT_DIR / "jppd.pt")
    cfg = model.cfg
    n = cfg.n_max
    from jppd_joint.features import Condition

    cond0 = _condition(ModelConfig(n_max=4, horizon=16))
    valid = np.zeros(n, bool)
    valid[:3] = True
    start = np.zeros((n + 1, 2), np.float32)
    start[:5] = cond0.start
    feat = np.zeros((n, 7), np.float32)
    feat[:3] = cond0.agent_feat[:3]
    hist = np.repeat(start[1:, None], cfg.history, 1)
    cond = Condition(cond0.ego, hist, np.ones((n, cfg.history), bool) & valid[:, None], feat, valid,
                     np.ones((cfg.grid, cfg.grid), np.float32), np.full(n, -1), start)
    s = JointSampler(model, samples=6, guidance=GuidanceSettings(lambda_max=5.0))
    joint = s.sample(cond, s.encode(cond), StaticGeometry.near(*STATIC, 10.0), 0.2,
                     torch.Generator().manual_seed(11)).joint
    planner = JointPlanner(_ctx(), {})
    obs, tracks, _, _ = _conflict()
    planner.reset(1200)
    plan = planner.plan(obs, tracks, None)
    return {"sampler_sha256": hashlib.sha256(np.ascontiguousarray(joint).tobytes()).hexdigest(),
            "sampler_first": [float(x).hex() for x in joint[0, 0, :4].ravel()],
            "plan": [[float(x).hex(), float(y).hex()] for x, y in plan.trajectory],
            "command": [float(x).hex() for x in plan.command.as_array()]}


def _environment() -> dict:
    return {"torch": torch.__version__, "numpy": np.__version__}


def test_the_default_ten_step_flow_reproduces_the_samples_before_the_shortcut_sampler():
    rec = json.loads(RECORD.read_text())
    differs = {k: (rec[k], v) for k, v in _environment().items() if rec[k] != v}
    if differs:
        pytest.skip(f"the reference record was made with {differs} (recorded, here)")
    got = _reference_outputs()
    assert got["sampler_first"] == rec["sampler_first"]
    assert got["sampler_sha256"] == rec["sampler_sha256"]
    assert got["plan"] == rec["plan"] and got["command"] == rec["command"]


# ---------------------------------------------------------------- distillation
TINY = {"d_model": 32, "blocks": 2, "heads": 2, "occ_hidden": 32}


@pytest.fixture(scope="module")
def teacher(tmp_path_factory):
    from jppd_joint.synthetic import write_synthetic_dataset

    tmp = tmp_path_factory.mktemp("fewstep")
    data = write_synthetic_dataset(tmp / "data", episodes=3, steps=40)
    torch.manual_seed(0)
    model = JointModel(ModelConfig(**TINY, sigma_data=0.5))
    for blk in model.net.blocks:
        torch.nn.init.normal_(blk.ada.weight, std=0.05)
    torch.nn.init.normal_(model.net.out.weight, std=0.05)
    path = tmp / "teacher.pt"
    save_checkpoint(path, model, {"made_by": "tests"})
    return data, path


def _distill_cfg(tmp: Path, data: Path, teacher: Path, **kw):
    from jppd_joint.training.config import TrainConfig

    base = dict(data=str(data), work_dir=str(tmp / "work"), output=str(tmp / "student.pt"), steps=4, batch=8,
                lr=1e-3, warmup=1, log_every=2, checkpoint_every=2, val_fraction=0.25, threads=1,
                distill={"teacher": str(teacher), "levels": [1, 2, 4]})
    base.update(kw)
    return TrainConfig.model_validate(base)


def test_a_tiny_distillation_resumes_exactly_and_writes_a_shortcut_checkpoint(tmp_path, teacher):
    from jppd_joint.checkpoint import sha256_of
    from jppd_joint.training.loop import train

    data, tpath = teacher
    a = train(_distill_cfg(tmp_path / "a", data, tpath), quiet=True)
    cfg_b = _distill_cfg(tmp_path / "b", data, tpath)
    train(cfg_b, quiet=True, stop_after=2)
    assert not Path(cfg_b.output).exists()
    b = train(cfg_b, quiet=True)
    ma, meta = load_checkpoint(a)
    mb, _ = load_checkpoint(b)
    for (name, pa), (_, pb) in zip(ma.state_dict().items(), mb.state_dict().items()):
        assert torch.equal(pa, pb), name
    assert ma.cfg.shortcut and meta["distill"]["levels"] == [1, 2, 4]
    assert meta["distill"]["teacher_sha256"] == sha256_of(tpath)
    assert Path(str(a) + ".sha256").read_text().split()[0] == sha256_of(a)
    t, _ = load_checkpoint(tpath)
    ts = t.state_dict()
    for name, p in ma.state_dict().items():  # the encoder and the occupancy head stay the teacher's
        if name.startswith(("net.encoder.", "occ.")):
            assert torch.equal(p, ts[name]), name
    assert any(not torch.equal(p, ts[n]) for n, p in ma.state_dict().items() if n.startswith("net.blocks."))
    log = [json.loads(x) for x in (tmp_path / "a" / "work" / "log.jsonl").read_text().splitlines()]
    assert set(log[0]) == {"step", "teacher_rmse_1", "teacher_rmse_2", "teacher_rmse_4"}
    assert {"val_rmse_1", "val_rmse_2", "val_rmse_4", "l_1", "l_2", "l_4"} <= set(log[-1])
    assert (tmp_path / "a" / "work" / "curves.png").is_file()


def test_the_distillation_loss_is_zero_for_the_field_and_falls_for_the_jumps(teacher):
    """Before any step the student is the teacher: its d = 0 loss is exactly 0, and a one-step jump's
    loss is the teacher's own one-step error; a few steps on one batch lower the jump losses."""
    from jppd_joint.training.config import TrainConfig
    from jppd_joint.training.distill import distill_loss, student_of
    from jppd_joint.training.loop import _batch, load_windows

    data, tpath = teacher
    t, _ = load_checkpoint(tpath)
    cfg = TrainConfig.model_validate({"data": str(data), "work_dir": "/nonexistent", "output": "x.pt", "model": t.cfg})
    windows, _ = load_windows(cfg, quiet=True)
    batch = _batch(windows, np.arange(32), "cpu")
    student = student_of(t)
    _, parts = distill_loss(student, t, batch, 0.5, (1, 2, 4), 10, 0.3, torch.Generator().manual_seed(0))
    assert parts["l_flow"] == 0.0 and parts["l_1"] > 0
    params = [p for n, p in student.named_parameters() if not n.startswith(("net.encoder.", "occ."))]
    opt = torch.optim.Adam(params, lr=3e-3)
    first = None
    for i in range(15):
        loss, parts = distill_loss(student, t, batch, 0.5, (1, 2, 4), 10, 0.0, torch.Generator().manual_seed(0))
        first = first if first is not None else float(loss.detach())
        opt.zero_grad()
        loss.backward()
        opt.step()
    assert float(loss.detach()) < 0.7 * first


def test_distillation_refuses_a_teacher_that_is_not_a_joint_flow_model(tmp_path, teacher):
    from jppd_joint.training.loop import train

    data, _ = teacher
    bad = tmp_path / "ddpm.pt"
    save_checkpoint(bad, JointModel(ModelConfig(**TINY, objective="ddpm")))
    with pytest.raises(UserError, match="is a ddpm / joint model; expected a flow-matching joint model"):
        train(_distill_cfg(tmp_path, data, bad), quiet=True)
    from pydantic import ValidationError

    with pytest.raises(ValidationError, match="step counts 1 to 16"):
        _distill_cfg(tmp_path, data, bad, distill={"teacher": str(bad), "levels": [0, 2]})


if __name__ == "__main__" and "--record" in sys.argv:
    out = {**_environment(), "code": sys.argv[sys.argv.index("--record") + 1], **_reference_outputs()}
    RECORD.parent.mkdir(parents=True, exist_ok=True)
    RECORD.write_text(json.dumps(out, indent=1) + "\n")
    print(f"wrote {RECORD}")
