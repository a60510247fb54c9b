"""JPPD network, sampler, guidance and selection: shapes, masks and the behaviour they promise."""

from __future__ import annotations

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from jppd_joint import ddpm, flow  # noqa: E402
from jppd_joint.checkpoint import JointModel  # noqa: E402
from jppd_joint.model import CDiT  # noqa: E402
from jppd_joint.model_config import ModelConfig  # noqa: E402
from jppd_joint.safety_cost import CostWeights, StaticGeometry, safety_cost  # noqa: E402
from jppd_joint.sampler import GuidanceSettings, JointSampler  # noqa: E402
from jppd_joint.selection import SelectionWeights, select  # noqa: E402

SMALL = dict(d_model=32, blocks=2, heads=2, occ_hidden=32, n_max=4, horizon=8)


def _cond(cfg: ModelConfig, present: int, fill: float | None = None, seed: int = 0) -> dict[str, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    n, h = cfg.n_max, cfg.history
    valid = torch.zeros(1, n, dtype=torch.bool)
    valid[0, :present] = True
    cond = {
        "ego": torch.randn(1, 11, generator=g),
        "agent_hist": torch.randn(1, n, h, 2, generator=g),
        "hist_valid": torch.ones(1, n, h, dtype=torch.bool) & valid[..., None],
        "agent_feat": torch.randn(1, n, 7, generator=g),
        "valid": valid,
        "grid": torch.randn(1, cfg.grid, cfg.grid, generator=g),
    }
    if fill is not None:  # overwrite every absent slot's inputs
        absent = ~valid[0]
        cond["agent_hist"][0, absent] = fill
        cond["agent_feat"][0, absent] = fill
    return cond


def _perturb_absent(cfg, cond, y, present, value):
    cond = {k: v.clone() for k, v in cond.items()}
    y = y.clone()
    cond["agent_hist"][0, present:] = value
    cond["agent_feat"][0, present:] = value
    cond["hist_valid"][0, present:] = True  # even a claimed-valid history of an absent slot
    y[:, 1 + present:] = value
    return cond, y


@pytest.mark.parametrize("layout", ["agent", "agent_time"])
@pytest.mark.parametrize("attention", ["bidirectional", "unidirectional"])
def test_absent_slots_cannot_change_present_outputs(layout, attention):
    torch.manual_seed(0)
    cfg = ModelConfig(**SMALL, layout=layout, attention=attention)
    net = CDiT(cfg).eval()
    for p in net.parameters():  # adaLN-zero starts as identity; randomise so the test can fail
        torch.nn.init.normal_(p, std=0.2)
    present = 2
    cond = _cond(cfg, present)
    y = torch.randn(3, cfg.n_max + 1, cfg.horizon, 2)
    with torch.no_grad():
        ref = net.denoise(y, torch.full((3,), 0.3), net.encode(cond).repeat(3))
        for value in (1e6, float(np.random.default_rng(1).normal())):
            c2, y2 = _perturb_absent(cfg, cond, y, present, value)
            out = net.denoise(y2, torch.full((3,), 0.3), net.encode(c2).repeat(3))
            assert torch.isfinite(out).all()
            assert (out[:, : 1 + present] - ref[:, : 1 + present]).abs().max() <= 1e-6
            assert out[:, 1 + present:].abs().max() == 0.0  # absent rows are zeroed


def test_unidirectional_mask_blocks_exactly_participant_to_robot_edges():
    for layout in ("agent", "agent_time"):
        bi = CDiT(ModelConfig(**SMALL, layout=layout)).edge_mask(torch.device("cpu"))
        uni = CDiT(ModelConfig(**SMALL, layout=layout, attention="unidirectional")).edge_mask(torch.device("cpu"))
        k = 1 if layout == "agent" else SMALL["horizon"]
        agent = torch.arange(SMALL["n_max"] + 1).repeat_interleave(k)
        blocked = (agent[:, None] >= 1) & (agent[None, :] == 0)
        assert torch.equal(uni, bi & ~blocked)  # only participant-query / robot-key edges removed
        assert bi[blocked].any()  # and those existed in the bidirectional mask
        assert uni[0].any() and torch.equal(uni[0], bi[0])  # the robot still attends to everyone


def test_agent_time_lookahead_mask():
    cfg = ModelConfig(**SMALL, layout="agent_time", delta_ctx=2)
    m = CDiT(cfg).edge_mask(torch.device("cpu"))
    k = cfg.horizon
    # token (a=1, k=0) sees (b=2, l) for l <= 2 only
    row = m[1 * k + 0, 2 * k: 3 * k]
    assert row.tolist() == [True, True, True] + [False] * (k - 3)


def test_unidirectional_participant_outputs_ignore_the_robot_row():
    torch.manual_seed(0)
    cfg = ModelConfig(**SMALL, attention="unidirectional")
    net = CDiT(cfg).eval()
    for p in net.parameters():
        torch.nn.init.normal_(p, std=0.2)
    cond = _cond(cfg, 3)
    y = torch.randn(2, cfg.n_max + 1, cfg.horizon, 2)
    y2 = y.clone()
    y2[:, 0] += 5.0
    with torch.no_grad():
        enc = net.encode(cond).repeat(2)
        a = net.denoise(y, torch.full((2,), 0.5), enc)
        b = net.denoise(y2, torch.full((2,), 0.5), enc)
    assert (a[:, 1:] - b[:, 1:]).abs().max() <= 1e-6
    assert (a[:, 0] - b[:, 0]).abs().max() > 1e-3
    bi = CDiT(ModelConfig(**SMALL)).eval()
    bi.load_state_dict(net.state_dict())  # same parameter count and names
    with torch.no_grad():
        enc = bi.encode(cond).repeat(2)
        assert (bi.denoise(y, torch.full((2,), 0.5), enc)[:, 1:] - bi.denoise(y2, torch.full((2,), 0.5), enc)[:, 1:]).abs().max() > 1e-4


@pytest.mark.parametrize("method", ["euler", "midpoint", "heun"])
def test_integrators_reach_the_target_of_an_analytic_field(method):
    target = torch.tensor([[[[1.0, -2.0]]]])
    z = torch.randn(64, 1, 1, 2, generator=torch.Generator().manual_seed(0))
    # the exact flow-matching field towards a single point y0: v = (y0 - y) / (1 - rho) (Heun
    # evaluates at rho = 1, where y = y0 and the field is 0 / 0: its limit is finite)
    out = flow.sample(lambda y, rho: (target - y) / max(1 - rho, 1e-6), z, steps=20, method=method)
    assert (out - target).abs().max() < 1e-5


def test_guidance_scale_is_zero_below_rho0_and_ramps_to_lambda_max():
    assert flow.guidance_scale(0.0, 2.0, 0.5) == 0.0
    assert flow.guidance_scale(0.499, 2.0, 0.5) == 0.0
    assert flow.guidance_scale(0.75, 2.0, 0.5) == pytest.approx(1.0)
    assert flow.guidance_scale(1.0, 2.0, 0.5) == pytest.approx(2.0)


@pytest.mark.parametrize("gradient", ["analytic", "autograd"])
def test_sampler_evaluates_the_safety_cost_only_at_or_above_rho0(monkeypatch, gradient):
    """S = 10 Euler steps at rho = 0, 0.1, ..., 0.9: with rho0 = 0.55 the cost is evaluated at the
    four steps from 0.6 on, never below; with rho0 = 1 never, and the samples equal unguided ones."""
    from jppd_joint.features import Condition

    cfg = ModelConfig(**SMALL)
    model = JointModel(cfg)
    n = cfg.n_max
    valid = np.zeros(n, bool)
    valid[:2] = True
    start = np.zeros((n + 1, 2), np.float32)
    start[1:3] = [[0.6, 0.1], [1.0, -0.3]]  # two people close ahead: the cost has a gradient
    feat = np.zeros((n, 7), np.float32)
    feat[:2, 0] = 0.3
    cond = Condition(np.zeros(11, np.float32), np.zeros((n, cfg.history, 2), np.float32),
                     np.ones((n, cfg.history), bool) & valid[:, None], feat, valid,
                     np.ones((cfg.grid, cfg.grid), np.float32), np.full(n, -1), start)
    out = {}
    for rho0 in (0.55, 1.0):
        sampler = JointSampler(model, steps=10, samples=3, guidance=GuidanceSettings(rho0=rho0, gradient=gradient))
        calls = []
        cost = sampler.cost_gradient
        monkeypatch.setattr(sampler, "cost_gradient", lambda *a, _c=cost, _l=calls: (_l.append(1), _c(*a))[1])
        out[rho0] = sampler.sample(cond, sampler.encode(cond), None, 0.2, torch.Generator().manual_seed(0)).joint
        assert len(calls) == (4 if rho0 == 0.55 else 0)
    plain = JointSampler(model, steps=10, samples=3, guidance=GuidanceSettings(kind="none"))
    ref = plain.sample(cond, plain.encode(cond), None, 0.2, torch.Generator().manual_seed(0)).joint
    assert np.array_equal(out[1.0], ref) and not np.array_equal(out[0.55], ref)


def test_ddpm_noise_and_clean_estimate_are_inverse():
    y0 = torch.randn(4, 3, 5, 2)
    eps = torch.randn_like(y0)
    t = torch.tensor([0.1, 0.4, 0.7, 0.95])
    x = ddpm.noise(y0, eps, t)
    assert torch.allclose(ddpm.clean_estimate(x, eps, t), y0, atol=1e-4)
    # DDIM with the exact noise of a single data point returns that point
    target = torch.full((1, 1, 1, 2), 0.7)

    def eps_model(xx, tt):
        ab = float(ddpm.alpha_bar(torch.tensor(tt)))
        return (xx - ab ** 0.5 * target) / (1 - ab) ** 0.5

    out = ddpm.sample(eps_model, torch.randn(8, 1, 1, 2), steps=20)
    assert (out - target).abs().max() < 1e-3
    # so does the ancestral sampler: its fresh noise moves the path, not the end point
    gen = torch.Generator().manual_seed(0)
    out = ddpm.sample(eps_model, torch.randn(8, 1, 1, 2), steps=20, eta=1.0, generator=gen)
    assert (out - target).abs().max() < 1e-3


@pytest.mark.parametrize("eta", [0.0, 1.0])
def test_ddim_and_the_ancestral_ddpm_sampler_draw_the_data_distribution(eta):
    """Data N(0, s^2) per coordinate has the exact noise prediction
    eps = sqrt(1 - ab) x / (ab s^2 + 1 - ab); both samplers then draw N(0, s^2) up to their
    discretisation error (1 % / 1.2 % at 400 steps, 27 % / 40 % at 10), and eta = 1 draws
    fresh noise from its generator."""
    s2 = 0.25

    def eps_model(xx, tt):
        ab = float(ddpm.alpha_bar(torch.tensor(tt)))
        return (1 - ab) ** 0.5 * xx / (ab * s2 + 1 - ab)

    z = torch.randn(16000, 1, 1, 2, generator=torch.Generator().manual_seed(1))  # < 32k: no intra-op threads
    out = ddpm.sample(eps_model, z, steps=400, eta=eta, generator=torch.Generator().manual_seed(2))
    assert abs(float(out.var()) / s2 - 1.0) < 0.03 and abs(float(out.mean())) < 0.02
    again = ddpm.sample(eps_model, z, steps=400, eta=eta, generator=torch.Generator().manual_seed(3))
    assert torch.equal(out, again) == (eta == 0.0)


@pytest.mark.parametrize("eta", [0.0, 1.0])
def test_the_clean_estimate_is_clipped_so_an_early_error_is_not_amplified(eta):
    """A noise estimate off by 0.1 at t = 1 puts x0_hat about 30 away (sqrt(ab) = 0.003). A
    network's output is bounded (here the exact noise clamped to +-4), so unclipped the samples
    cannot be pulled back from there; clipped, every sample ends on the data point."""
    target = torch.full((1, 1, 1, 2), 0.7)

    def eps_model(xx, tt):
        ab = float(ddpm.alpha_bar(torch.tensor(tt)))
        exact = ((xx - ab ** 0.5 * target) / (1 - ab) ** 0.5).clamp(-4.0, 4.0)
        return exact + (0.1 if tt == 1.0 else 0.0)

    z = torch.randn(64, 1, 1, 2, generator=torch.Generator().manual_seed(0))
    clipped = ddpm.sample(eps_model, z, steps=10, eta=eta, generator=torch.Generator().manual_seed(1))
    raw = ddpm.sample(eps_model, z, steps=10, eta=eta, generator=torch.Generator().manual_seed(1), x0_clip=None)
    assert (clipped - target).abs().max() < 1e-3
    assert (raw - target).abs().max() > 5.0


def test_the_ddpm_ablations_differ_only_in_the_sampler():
    from jppd_joint.plugin import VARIANTS, variant_params

    ancestral = variant_params("jppd_ddpm", VARIANTS["jppd_ddpm"][0])()
    ddim = variant_params("jppd_ddim", VARIANTS["jppd_ddim"][0])()
    assert ancestral.ddpm_eta == 1.0 and ddim.ddpm_eta == 0.0
    assert ancestral.model_dump(exclude={"ddpm_eta"}) == ddim.model_dump(exclude={"ddpm_eta"})


def test_guidance_lowers_u_safe_on_a_constructed_conflict():
    """A participant standing on the robot's path: the guided samples keep more clearance."""
    from jppd_joint.features import Condition

    torch.manual_seed(0)
    cfg = ModelConfig(**SMALL, sigma_data=0.5)
    model = JointModel(cfg)
    n, k = cfg.n_max, cfg.horizon
    # a field that drives the robot row straight along +x at 1 m/s, participants stand still
    straight = torch.zeros(cfg.n_max + 1, k, 2)
    straight[0, :, 0] = torch.arange(1, k + 1) * 0.1 / cfg.sigma_data

    class Field(torch.nn.Module):
        def forward(self, y, t, enc, attn=None):
            return (straight - y) / (1 - t[:, None, None, None]).clamp(min=0.05)

    model.net.denoise = Field()  # type: ignore[assignment]
    valid = np.zeros(n, bool)
    valid[0] = True
    feat = np.zeros((n, 7), np.float32)
    feat[0, 0] = 0.3
    start = np.zeros((n + 1, 2), np.float32)
    start[1] = [0.5, 0.0]  # on the path, 0.5 m ahead
    cond = Condition(np.zeros(11, np.float32), np.zeros((n, cfg.history, 2), np.float32),
                     np.zeros((n, cfg.history), bool), feat, valid, np.ones((cfg.grid, cfg.grid), np.float32),
                     np.full(n, -1), start)
    enc = model.net.encode({k2: torch.from_numpy(v[None]) for k2, v in
                            {"ego": cond.ego, "agent_hist": cond.agent_hist, "hist_valid": cond.hist_valid,
                             "agent_feat": cond.agent_feat, "valid": cond.valid, "grid": cond.grid}.items()})
    costs = {}
    for kind in ("none", "dspg"):
        s = JointSampler(model, steps=10, samples=8,
                         guidance=GuidanceSettings(kind=kind, lambda_max=2.0, rho0=0.3))
        out = s.sample(cond, enc, None, 0.2, torch.Generator().manual_seed(3))
        robot = torch.from_numpy(out.joint[:, 0])
        others = torch.from_numpy(out.joint[:, 1:])
        costs[kind] = float(safety_cost(robot, others, torch.from_numpy(feat[:, 0]), torch.from_numpy(valid), 0.2,
                                        None, CostWeights()).mean())
    assert costs["dspg"] < 0.5 * costs["none"]


def test_static_geometry_distance_matches_numpy():
    from jppd_joint.features import static_distance

    rng = np.random.default_rng(0)
    seg = rng.uniform(-3, 3, (5, 2, 2))
    discs = np.array([[1.0, 1.0, 0.3]])
    pts = rng.uniform(-3, 3, (50, 2))
    geo = StaticGeometry.near(seg, discs, 100.0)
    got = geo.distance(torch.from_numpy(pts).float()).numpy()
    assert np.allclose(got, np.minimum(static_distance(pts, seg, discs), 10.0), atol=1e-4)


def test_selection_risk_over_all_does_not_trust_samples_where_people_yield():
    """Two candidates: A drives through where the participant is in its own sample only because
    that sample has the person stepping aside; B keeps clear of every sample. ``own`` picks A."""
    k = 5
    xs = np.linspace(0.2, 1.0, k)
    a = np.stack([xs, np.zeros(k)], -1)  # straight through
    b = np.stack([xs * 0.9, np.full(k, 0.6)], -1)  # a small detour
    robot = np.stack([a, b])
    person_stays = np.tile([0.8, 0.0], (k, 1))
    person_yields = np.tile([0.8, 1.5], (k, 1))
    parts = np.stack([person_yields[None], person_stays[None]])  # sample A: the person yields
    sel_kwargs = dict(valid=np.array([True]), radii=np.array([0.25]), robot_radius=0.2, goal=np.array([5.0, 0.0]),
                      static_distance=np.full((2, k), 5.0), cv_positions=np.zeros((0, k, 2)), cv_radii=np.zeros(0))
    own = select(robot, parts, weights=SelectionWeights(risk_over="own"), **sel_kwargs)
    every = select(robot, parts, weights=SelectionWeights(risk_over="all"), **sel_kwargs)
    assert own.index == 0 and every.index == 1


def test_selection_consistency_prefers_the_candidate_that_continues_the_motion():
    """Two equally good plans, mirrored about the goal line: with the robot already moving to the
    left, the consistency term picks the left one; without it the tie goes to the first."""
    k = 6
    t = np.arange(1, k + 1)[:, None] * 0.1
    right = np.concatenate([t * 0.8, -t * 0.4], 1)
    left = np.concatenate([t * 0.8, t * 0.4], 1)
    robot = np.stack([right, left])
    args = dict(participants=np.zeros((2, 0, k, 2)), valid=np.zeros(0, bool), radii=np.zeros(0), robot_radius=0.2,
                goal=np.array([5.0, 0.0]), static_distance=np.full((2, k), 5.0), cv_positions=np.zeros((0, k, 2)),
                cv_radii=np.zeros(0))
    moving_left = np.array([0.8, 0.4])
    off = select(robot, weights=SelectionWeights(), velocity=moving_left, **args)
    on = select(robot, weights=SelectionWeights(w_consistency=1.0, segment_steps=5), velocity=moving_left, **args)
    assert off.index == 0 and on.index == 1
    assert on.parts["consistency"][1] == pytest.approx(0.0, abs=1e-12)
    assert on.parts["consistency"][0] == pytest.approx(0.8)


def test_selection_risk_follows_the_guidance_kind_and_adds_occupancy():
    """``repulsion`` is the APF potential 0.5 (1/d - 1/d0)^2 of the surface distance; the DSPG
    occupancy probabilities add softplus(alpha (p - 0.5)) per waypoint."""
    k = 1
    robot = np.array([[[0.0, 0.0]], [[0.0, 2.0]]])
    person = np.array([0.65, 0.0])  # surface distance 0.65 - 0.2 - 0.25 = 0.2 m from candidate 0
    parts = np.broadcast_to(person, (2, 1, k, 2)).copy()
    args = dict(valid=np.array([True]), radii=np.array([0.25]), robot_radius=0.2, goal=np.array([0.0, 1.0]),
                static_distance=np.full((2, k), 5.0), cv_positions=np.zeros((0, k, 2)), cv_radii=np.zeros(0))
    rep = select(robot, parts, weights=SelectionWeights(risk="repulsion", influence=1.0), **args)
    assert rep.parts["risk"][0] == pytest.approx(0.5 * (1 / 0.2 - 1.0) ** 2)
    assert rep.parts["risk"][1] == pytest.approx(0.0)  # beyond the influence range
    soft = select(robot, parts, weights=SelectionWeights(), **args)
    occ = select(robot, parts, weights=SelectionWeights(), occupancy=np.array([[1.0], [0.0]]), **args)
    assert occ.parts["risk"][0] - soft.parts["risk"][0] == pytest.approx(np.logaddexp(0, 5.0))
    assert occ.parts["risk"][1] - soft.parts["risk"][1] == pytest.approx(np.logaddexp(0, -5.0))


def test_selection_drops_candidates_inside_static_geometry():
    k = 4
    robot = np.zeros((3, k, 2))
    sd = np.full((3, k), 1.0)
    sd[0, 2] = 0.05  # candidate 0 overlaps a wall at step 2
    out = select(robot, np.zeros((3, 0, k, 2)), np.zeros(0, bool), np.zeros(0), 0.2, np.array([1.0, 0.0]), sd,
                 np.zeros((0, k, 2)), np.zeros(0), SelectionWeights())
    assert np.isinf(out.scores[0]) and out.index in (1, 2)
    sd[:] = 0.0
    none = select(robot, np.zeros((3, 0, k, 2)), np.zeros(0, bool), np.zeros(0), 0.2, np.array([1.0, 0.0]), sd,
                  np.zeros((0, k, 2)), np.zeros(0), SelectionWeights())
    assert none.index is None


def test_condition_without_participants_or_geometry():
    from jppd_joint.features import FeatureSpec, build_condition

    spec = FeatureSpec()
    cond, rot = build_condition(
        spec, robot_velocity=np.array([0.5, 0.0]), robot_heading=0.0, goal=np.array([0.0, 3.0]), robot_radius=0.2,
        max_speed=1.0, holonomic=True, positions=np.zeros((0, 2)), velocities=np.zeros((0, 2)), radii=np.zeros(0),
        classes=np.zeros(0, int), history=np.zeros((0, 8, 2)), history_valid=np.zeros((0, 8), bool),
        segments=np.zeros((0, 2, 2)), discs=np.zeros((0, 3)))
    assert not cond.valid.any() and cond.dropped == 0
    assert np.allclose(rot @ np.array([0.0, 3.0]), [3.0, 0.0])  # the goal lies on the canonical +x axis
    assert np.allclose(cond.ego[:2], rot @ np.array([0.5, 0.0]))
    assert np.all(cond.grid == 1.0)  # no geometry: the clipped distance everywhere


def test_slots_take_the_smallest_clearance_first():
    from jppd_joint.features import FeatureSpec, build_condition

    spec = FeatureSpec(n_max=2)
    pos = np.array([[2.0, 0.0], [2.2, 0.0], [3.0, 0.0]])
    radii = np.array([0.2, 0.9, 0.2])  # the big cart at 2.2 m is closer by surface than the person at 2 m
    cond, _ = build_condition(
        spec, robot_velocity=np.zeros(2), robot_heading=0.0, goal=np.array([5.0, 0.0]), robot_radius=0.2,
        max_speed=1.0, holonomic=True, positions=pos, velocities=np.zeros((3, 2)), radii=radii,
        classes=np.zeros(3, int), history=np.repeat(pos[:, None], 8, 1), history_valid=np.ones((3, 8), bool),
        segments=np.zeros((0, 2, 2)), discs=np.zeros((0, 3)))
    assert cond.slot_ids.tolist() == [1, 0] and cond.dropped == 1


def _slots(rule: str, pos: np.ndarray, vel: np.ndarray, n_max: int, robot_velocity=(0.0, 0.0)):
    from jppd_joint.features import FeatureSpec, build_condition

    n = len(pos)
    cond, _ = build_condition(
        FeatureSpec(n_max=n_max, slot_rule=rule), robot_velocity=np.asarray(robot_velocity, float), robot_heading=0.0,
        goal=np.array([8.0, 0.0]), robot_radius=0.2, max_speed=1.0, holonomic=True, positions=pos, velocities=vel,
        radii=np.full(n, 0.2), classes=np.zeros(n, int), history=np.repeat(pos[:, None], 8, 1),
        history_valid=np.ones((n, 8), bool), segments=np.zeros((0, 2, 2)), discs=np.zeros((0, 3)))
    return cond


def test_approach_slots_go_to_who_comes_closest_and_change_nothing_below_n_max():
    # 0: 2 m ahead walking off; 1: 4 m ahead walking at the robot; 2: 3 m to the side, standing
    pos = np.array([[2.0, 0.0], [4.0, 0.0], [0.0, 3.0]])
    vel = np.array([[1.0, 0.0], [-1.2, 0.0], [0.0, 0.0]])
    assert _slots("clearance", pos, vel, 2).slot_ids.tolist() == [0, 2]
    approach = _slots("approach", pos, vel, 2)
    assert approach.slot_ids.tolist() == [0, 1] and approach.dropped == 1  # still closest surface first
    # the robot's own motion counts: driving at the standing one, it comes closer than the walker going off
    assert _slots("approach", pos, vel, 1, robot_velocity=(0.0, 1.0)).slot_ids.tolist() == [2]
    for rule in ("clearance", "approach"):  # room for everyone: the same condition under both rules
        assert _slots(rule, pos, vel, 3).slot_ids.tolist() == [0, 2, 1]


def test_the_planner_takes_its_slot_rule_and_selector_weights_from_its_params():
    from jppd_core.interfaces import ComponentContext
    from jppd_core.types import RobotLimits
    from jppd_joint.planner import JointPlanner

    ctx = ComponentContext(control_period=0.1, horizon_steps=16, history_steps=8,
                           robot=RobotLimits("holonomic", 0.2, 1.0, 1.5, 2.0), rng=np.random.default_rng(0))
    assert JointPlanner(ctx).cfg.slot_rule == "clearance"  # the shipped checkpoint was trained so
    crowded = JointPlanner(ctx, {"slot_rule": "approach", "w_goal": 3.0, "w_risk": 0.3})
    assert crowded.cfg.slot_rule == "approach" and crowded.cfg.feature_spec().slot_rule == "approach"
    assert (crowded.selection.w_goal, crowded.selection.w_risk) == (3.0, 0.3)  # the selector's weights too


@pytest.mark.parametrize("layout", ["agent", "agent_time"])
def test_compacting_away_empty_slots_is_exact(layout):
    """The sampler computes only the present rows; that must equal the full computation."""
    from jppd_joint.model import Encoding

    torch.manual_seed(0)
    cfg = ModelConfig(**SMALL, layout=layout, attention="unidirectional")
    net = CDiT(cfg).eval()
    for p in net.parameters():
        torch.nn.init.normal_(p, std=0.2)
    cond = _cond(cfg, 2)
    cond["valid"][0] = torch.tensor([True, False, True, False])
    y = torch.randn(2, cfg.n_max + 1, cfg.horizon, 2)
    rows = torch.tensor([0, 1, 3])
    with torch.no_grad():
        enc = net.encode(cond).repeat(2)
        full = net.denoise(y, torch.full((2,), 0.4), enc)
        sub = Encoding(enc.global_, enc.agent[:, rows], enc.valid[:, rows])
        compact = net.denoise(y[:, rows], torch.full((2,), 0.4), sub)
    assert (full[:, rows] - compact).abs().max() <= 1e-5


def test_speed_limited_paths_and_holding_at_the_goal():
    from jppd_joint.selection import hold_at_goal, speed_limited

    paths = np.array([[[0.3, 0.0], [0.35, 0.0], [1.0, 0.0]]])
    out = speed_limited(paths, 0.1)
    steps = np.linalg.norm(np.diff(np.concatenate([np.zeros((1, 1, 2)), out], 1), axis=1), axis=-1)
    assert np.all(steps <= 0.1 + 1e-12) and np.allclose(out[0, :, 0], [0.1, 0.2, 0.3])
    path = np.stack([np.linspace(0.2, 2.0, 10), np.zeros(10)], -1)
    held = hold_at_goal(path, np.array([1.0, 0.05]), 0.3)
    k = int(np.argmin(np.linalg.norm(path - [1.0, 0.05], axis=-1)))
    assert np.allclose(held[:k], path[:k]) and np.allclose(held[k:], [1.0, 0.05])
    assert np.array_equal(hold_at_goal(path, np.array([1.0, 2.0]), 0.3), path)  # goal not reached: unchanged
