"""DSPG guidance without autograd (issue 22 item 2): the closed-form gradients of U_safe's pairwise
and static terms and the prepared occupancy head equal autograd; the reference modes
(``guide_grad: autograd``, ``risk_over: all_exact``) still give the episode of the code before.

``tests/data/jppd_exact_episode.json`` was recorded with the code of commit 5b1ed35 (before the
analytic path); its simulator fingerprint, torch and numpy versions are in the record and the
test skips where they differ (a simulator ``jppd_core.simulator_identity`` lists as playing the same
episodes counts as the same). Rerecord it (``python tests/test_guidance_gradients.py --record``,
which runs ``guide_grad: autograd``) only after a change elsewhere legitimately changes that
episode.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from jppd_joint.checkpoint import JointModel  # noqa: E402
from jppd_joint.model import Encoding  # noqa: E402
from jppd_joint.model_config import ModelConfig  # noqa: E402
from jppd_joint.safety_cost import (CostWeights, StaticGeometry, clearance_grad, occupancy_grad,  # noqa: E402
                                    safety_cost)
from jppd_joint.sampler import GuidanceSettings, JointSampler  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
RECORD = ROOT / "tests" / "data" / "jppd_exact_episode.json"
SMALL = dict(d_model=32, blocks=2, heads=2, occ_hidden=32, n_max=4, horizon=8)


def _scene(b: int, n: int, k: int, segments: int, discs: int, dtype, seed: int):
    g = np.random.default_rng(seed)
    robot = g.normal(0, 1.0, (b, k, 2))
    others = robot[:, None] + g.normal(0, 0.5, (b, n, k, 2))  # many overlaps and near misses
    if n and k:
        others[0, 0, 0] = robot[0, 0]  # a participant exactly on a waypoint (no gradient there)
    radius = g.uniform(0.1, 0.4, n)
    valid = g.random(n) > 0.2
    seg = g.uniform(-2, 2, (segments, 2, 2))
    if segments:
        seg[0, 1] = seg[0, 0]  # a degenerate (point) segment
    dsc = np.concatenate([g.uniform(-2, 2, (discs, 2)), g.uniform(0.1, 0.4, (discs, 1))], 1)
    t = lambda x: torch.tensor(x, dtype=dtype)  # noqa: E731
    return (t(robot), t(others), t(radius), torch.from_numpy(valid),
            StaticGeometry.near(seg, dsc, 100.0, dtype))


def _maxabs(x: torch.Tensor) -> float:
    return float(x.abs().max()) if x.numel() else 0.0


def _autograd(robot, others, radius, valid, rr, static, weights):
    x, o = robot.clone().requires_grad_(True), others.clone().requires_grad_(True)
    u = safety_cost(x, o, radius, valid, rr, static, weights)
    if not u.requires_grad:  # no participant, no geometry: a constant
        return torch.zeros_like(x), torch.zeros_like(o)
    gx, go = torch.autograd.grad(u.sum(), (x, o), allow_unused=True)
    return gx, (torch.zeros_like(o) if go is None else go)


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
@pytest.mark.parametrize("shape", [(1, 0, 5, 0, 0), (3, 1, 4, 0, 0), (2, 0, 6, 4, 1), (4, 3, 6, 0, 2),
                                   (16, 12, 16, 20, 3), (5, 2, 1, 1, 0)])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_clearance_gradient_equals_autograd(dtype, shape, seed):
    """(B, N, K, segments, discs), with and without participants and geometry, invalid slots,
    overlaps, a participant exactly on a waypoint and a degenerate segment."""
    b, n, k, s, d = shape
    robot, others, radius, valid, static = _scene(b, n, k, s, d, dtype, seed)
    w = CostWeights(alpha=10.0, delta=0.15, delta_wall=0.1, w_pair=1.3, w_wall=0.7)
    gx, go = _autograd(robot, others, radius, valid, 0.3, static, w)
    ax, ao = clearance_grad(robot, others, radius, valid, 0.3, static, w, with_others=True)
    tol = 1e-10 if dtype == torch.float64 else 2e-5
    scale = 1.0 + _maxabs(gx)
    assert ax.dtype == dtype and ax.shape == robot.shape and ao.shape == others.shape
    assert _maxabs(ax - gx) <= tol * scale
    assert _maxabs(ao - go) <= tol * scale
    assert clearance_grad(robot, others, radius, valid, 0.3, static, w)[1] is None
    none_static = clearance_grad(robot, others, radius, valid, 0.3, None, w)[0]
    ref = _autograd(robot, others, radius, valid, 0.3, None, w)[0]
    assert _maxabs(none_static - ref) <= tol * scale


def test_static_distance_and_gradient_match_distance():
    g = np.random.default_rng(3)
    static = StaticGeometry.near(g.uniform(-3, 3, (6, 2, 2)), np.array([[1.0, 1.0, 0.3], [-1, 0, 0.5]]), 100.0,
                                 torch.float64)
    p = torch.tensor(g.uniform(-4, 4, (7, 9, 2))).requires_grad_(True)
    d_ref = static.distance(p)
    (g_ref,) = torch.autograd.grad(d_ref.sum(), p)
    d, grad = static.distance_and_grad(p.detach())
    assert torch.equal(d, d_ref.detach())
    assert float((grad - g_ref).abs().max()) < 1e-12
    far = StaticGeometry.near(np.zeros((0, 2, 2)), np.zeros((0, 3)), 1.0)
    d0, g0 = far.distance_and_grad(torch.zeros(3, 2))
    assert torch.equal(d0, torch.full((3,), 10.0)) and torch.equal(g0, torch.zeros(3, 2))


def _encoding(cfg: ModelConfig, m: int, present: int, seed: int = 0) -> Encoding:
    g = torch.Generator().manual_seed(seed)
    a = cfg.n_max + 1
    valid = torch.zeros(1, a, dtype=torch.bool)
    valid[0, :1 + present] = True
    enc = Encoding(torch.randn(1, cfg.d_model, generator=g), torch.randn(1, a, cfg.d_model, generator=g), valid)
    return enc.repeat(m)


@pytest.mark.parametrize("present", [0, 2, 4])
def test_prepared_occupancy_head_equals_its_forward(present):
    """Logits and the occupancy term's gradient: the prepared head (per-cycle constants, one
    encoding row) against ``OccupancyHead.forward`` on the M-row encoding, absent tokens masked."""
    torch.manual_seed(present)
    cfg = ModelConfig(**SMALL)
    head = JointModel(cfg).occ.eval()
    m, k = 5, cfg.horizon
    enc = _encoding(cfg, m, present, seed=present)
    pts = torch.randn(m, k, 2)
    w = CostWeights()
    x = pts.clone().requires_grad_(True)
    logits = head(x, torch.arange(k).expand(m, -1), enc)
    u = w.w_occ * torch.nn.functional.softplus(w.alpha * (torch.sigmoid(logits) - w.p_max)).sum()
    (g_ref,) = torch.autograd.grad(u, x)
    prep = head.prepare(enc)
    grad, got = occupancy_grad(head, prep, pts, w)
    assert float((got - logits.detach()).abs().max()) < 1e-5
    assert float((grad - g_ref).abs().max()) < 1e-5 * (1 + float(g_ref.abs().max()))
    # any number of rows and a shorter horizon, in one evaluation
    more = torch.randn(m + 3, k - 2, 2)
    ref = head(more, torch.arange(k - 2).expand(m + 3, -1), _encoding(cfg, m + 3, present, seed=present))
    with torch.no_grad():
        assert float((head.prepared_logits(more, prep) - ref).abs().max()) < 1e-5


def _condition(cfg: ModelConfig):
    from jppd_joint.features import Condition

    n = cfg.n_max
    valid = np.zeros(n, bool)
    valid[:3] = True
    start = np.zeros((n + 1, 2), np.float32)
    start[1:4] = [[0.6, 0.1], [1.0, -0.3], [0.4, 0.5]]
    feat = np.zeros((n, 7), np.float32)
    feat[:3, 0] = [0.3, 0.25, 0.2]
    return Condition(np.zeros(11, np.float32), np.zeros((n, cfg.history, 2), np.float32),
                     np.ones((n, cfg.history), bool) & valid[:, None], feat, valid,
                     np.ones((cfg.grid, cfg.grid), np.float32), np.full(n, -1), start)


@pytest.mark.parametrize("rows,w_occ", [("robot", 1.0), ("all", 1.0), ("robot", 0.0)])
def test_sampler_analytic_and_autograd_guidance_agree(rows, w_occ):
    """The same noise through both gradient paths: the same samples to float rounding, walls and
    participants present; the analytic path keeps the occupancy head's constants for the selector."""
    torch.manual_seed(0)
    cfg = ModelConfig(**SMALL)
    model = JointModel(cfg)
    cond = _condition(cfg)
    static = StaticGeometry.near(np.array([[[-1.0, 0.8], [2.0, 0.8]], [[0.5, -1.0], [0.5, -0.6]]]),
                                 np.array([[1.2, 0.2, 0.2]]), 10.0)
    out = {}
    for mode in ("analytic", "autograd"):
        s = JointSampler(model, steps=10, samples=6,
                         guidance=GuidanceSettings(lambda_max=3.0, rho0=0.3, rows=rows,
                                                   weights=CostWeights(w_occ=w_occ), gradient=mode))
        out[mode] = s.sample(cond, s.encode(cond), static, 0.25, torch.Generator().manual_seed(4))
    a, b = out["analytic"], out["autograd"]
    assert np.abs(a.joint - b.joint).max() < 1e-4
    assert b.occupancy is None and a.occupancy is not None
    unguided = JointSampler(model, steps=10, samples=6, guidance=GuidanceSettings(kind="none"))
    ref = unguided.sample(cond, unguided.encode(cond), static, 0.25, torch.Generator().manual_seed(4)).joint
    assert np.abs(a.joint - ref).max() > 1e-2  # the guidance did act
    # the selector's occupancy: one evaluation for samples + extra candidates equals blocks of M
    s = JointSampler(model, steps=10, samples=6, guidance=GuidanceSettings())
    paths = np.random.default_rng(0).normal(0, 1, (8, cfg.horizon, 2)).astype(np.float32)
    blocks = np.concatenate([s.occupancy(paths[:6], a.encoding),
                             s.occupancy(np.concatenate([paths[6:], paths[7:].repeat(4, 0)]), a.encoding)[:2]])
    assert np.abs(s.occupancy(paths, a.encoding, a.occupancy) - blocks).max() < 1e-6


def _episode(params: dict, time_limit: float = 1.2, seed: int = 1200) -> np.ndarray:
    from jppd_core.loop import ClosedLoop, build_stack
    from jppd_core.registry import Registry
    from jppd_core.scenario_loading import load_scenario

    items = [f'stack.planner={{"type": "jppd", "params": {json.dumps(params)}}}', f"episode.time_limit={time_limit}"]
    scenario = load_scenario(ROOT / "scenarios" / "plaza_crossing.yaml", items)
    stack = build_stack(scenario, Registry.load())
    return np.asarray(ClosedLoop(scenario, stack, compute_twin=False).run(seed).robot_positions, float)


def _environment() -> dict:
    from jppd_core.sim import simulator_fingerprint

    return {"torch": torch.__version__, "numpy": np.__version__, "simulator": simulator_fingerprint()}


def _record() -> dict:
    from jppd_core.simulator_identity import same_episodes

    rec = json.loads(RECORD.read_text())
    env = _environment()
    differs = {k: (rec[k], v) for k, v in env.items() if rec[k] != v}
    if "simulator" in differs and same_episodes(rec["simulator"]):  # a faster simulator, the same episodes
        del differs["simulator"]
    if differs:
        pytest.skip(f"the exact-episode record was made with {differs} (recorded, here)")
    return rec


def test_reference_modes_reproduce_the_episode_before_the_analytic_path():
    """``guide_grad: autograd`` with the exact risk (``all_exact`` and ``all``): the robot positions
    of the recorded 12-cycle jppd episode, bit for bit; the default (analytic) stays within float
    rounding of it."""
    rec = _record()
    want = np.array([[float.fromhex(x), float.fromhex(y)] for x, y in rec["robot_positions"]])
    for risk in ("all_exact", "all"):
        got = _episode({"guide_grad": "autograd", "risk_over": risk})
        np.testing.assert_array_equal(got, want)
    default = _episode({})
    assert np.abs(default - want).max() < 1e-5


if __name__ == "__main__" and "--record" in sys.argv:
    pos = _episode({"guide_grad": "autograd", "risk_over": "all_exact"})
    RECORD.parent.mkdir(parents=True, exist_ok=True)
    RECORD.write_text(json.dumps({**_environment(), "scenario": "plaza_crossing", "seed": 1200, "time_limit": 1.2,
                                  "params": {"guide_grad": "autograd", "risk_over": "all_exact"},
                                  "robot_positions": [[float(x).hex(), float(y).hex()] for x, y in pos]}, indent=1))
    print(f"wrote {RECORD}")
