"""The ``cbf_qp`` safety filter: SAFETY.md figures 1, 2 and 7 (small versions), rules 2 and 3.

Large versions: ``benchmarks/filter_qp.py`` (figures 1 and 2 on 100k problems).
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("osqp", reason="needs the [cbf] extra (osqp)")
cp = pytest.importorskip("cvxpy", reason="needs cvxpy (the [test] extra)")

from jppd_cbf import scenes
from jppd_cbf.cbf_qp import CbfQpFilter
from jppd_cbf.hard_set import holonomic_hard_set, unicycle_hard_set
from jppd_cbf.osqp_backend import OsqpBackend, Solution
from jppd_cbf.params import ROBUST_OFF, CbfQpParams
from jppd_core import config
from jppd_core.adapters import brake_command
from jppd_core.faults import FaultHooks
from jppd_core.loop import ClosedLoop, build_stack
from jppd_core.registry import Registry
from jppd_core.scenario_loading import load_scenario
from jppd_core.sim.robot import apply_actuator_limits
from jppd_core.streams import stream_int
from jppd_core.testing import make_context
from jppd_core.types import Command

TOL = 1e-6
KINEMATICS = ("holonomic", "unicycle")
SOLVERS = ("exact", "osqp")  # the enumeration (default) and the OSQP path it falls back to


class AlwaysFail(FaultHooks):
    def force_failure(self, component: str, stamp: float) -> bool:
        return component == "safety_filter"


def _filter(kinematics: str, limits, faults=None, robust: bool = False, **params) -> CbfQpFilter:
    """A filter; by default with the plain barrier (``ROBUST_OFF``) that the reference models here write."""
    extras = {"faults": faults} if faults is not None else {}
    params = params if robust else {**ROBUST_OFF, **params}
    f = CbfQpFilter(make_context(kinematics, limits=limits, extras=extras), params)
    f.reset(0)
    return f


def _decision(kinematics: str, command: Command) -> np.ndarray:
    return np.array([command.vx, command.yaw_rate] if kinematics == "unicycle" else [command.vx, command.vy])


# ---------------------------------------------------------------------- figure 1: feasible QPs
@pytest.mark.parametrize("solver", SOLVERS)
@pytest.mark.parametrize("kinematics", KINEMATICS)
def test_random_feasible_qps_satisfy_every_row_within_1e6(kinematics: str, solver: str) -> None:
    rng = np.random.default_rng(100 + len(kinematics))
    limits = scenes.draw_limits(rng, kinematics)
    f = _filter(kinematics, limits, solver=solver)
    statuses: dict[str, int] = {}
    for _ in range(1000):
        scene = scenes.feasible_scene(rng, limits)
        res = f.filter(scene.request())
        statuses[res.status] = statuses.get(res.status, 0) + 1
        viol = scenes.reference_violations(scene, res.command)
        assert res.status in ("pass", "corrected"), (res.status, res.diagnostics)
        assert max(viol.values()) <= TOL, viol
        assert res.slack <= TOL
        # rule 3: the actuator never alters a verified command
        heading = 0.0
        out = apply_actuator_limits(scene.v_now, heading, np.array([res.command.vx, res.command.vy]),
                                    res.command.yaw_rate, limits, scene.dt)
        assert np.allclose(out.velocity, [res.command.vx, res.command.vy], atol=1e-9, rtol=0)
        assert out.yaw_rate == pytest.approx(res.command.yaw_rate, abs=1e-12)
    assert statuses.get("corrected", 0) > 800  # the generator really makes the filter work
    assert f.counters["exact_fallbacks"] == 0


def _reference_hard(kinematics: str, scene: scenes.Scene, u: cp.Variable) -> list:
    """The hard set written from the spec (not from jppd_cbf.hard_set)."""
    lim, dt, v = scene.limits, scene.dt, scene.v_now
    if kinematics == "unicycle":
        return [u[0] >= 0.0, u[0] <= lim.max_speed, cp.abs(u[0] - v[0]) <= lim.max_accel * dt,
                cp.abs(u[1]) <= lim.max_yaw_rate]
    cons = []
    theta_b = math.atan2(-v[1], -v[0]) if np.hypot(*v) > 0 else 0.0
    for k in range(16):
        a = math.pi / 16 + 2 * math.pi * k / 16
        n = np.array([math.cos(a), math.sin(a)])
        cons.append(n @ u <= lim.max_speed * math.cos(math.pi / 16))
        b = theta_b + a
        m = np.array([math.cos(b), math.sin(b)])
        cons.append(m @ (u - v) <= lim.max_accel * dt * math.cos(math.pi / 16))
    return cons


def _reference_barriers(scene: scenes.Scene) -> list[tuple[np.ndarray, np.ndarray, float, float]]:
    """(p - o, w, h, ||p - o||) of every obstacle, from the raw geometry."""
    p, _, r_ref = scene.reference()
    rows = []
    for o, w, r in zip(scene.positions, scene.velocities, scene.radii):
        rows.append((p - o, w, r))
    for seg in scene.segments:
        a, b = seg
        t = np.clip((p - a) @ (b - a) / ((b - a) @ (b - a)), 0, 1)
        rows.append((p - (a + t * (b - a)), np.zeros(2), 0.0))
    for x, y, r in scene.discs:
        rows.append((p - np.array([x, y]), np.zeros(2), r))
    out = []
    for d, w, r in rows:
        dist = float(np.linalg.norm(d))
        out.append((d, w, dist**2 - (r_ref + r + scene.margin) ** 2, dist))
    return out


@pytest.mark.parametrize("solver", SOLVERS)
@pytest.mark.parametrize("kinematics", KINEMATICS)
def test_matches_cvxpy_clarabel_on_feasible_qps(kinematics: str, solver: str) -> None:
    rng = np.random.default_rng(200 + len(kinematics))
    limits = scenes.draw_limits(rng, kinematics)
    params = CbfQpParams()
    f = _filter(kinematics, limits, solver=solver)
    worst = 0.0
    for _ in range(120):
        scene = scenes.feasible_scene(rng, limits, alpha=params.alpha, margin=params.margin,
                                      lookahead=params.lookahead)
        res = f.filter(scene.request())
        _, J, _ = scene.reference()
        u = cp.Variable(2)
        cons = _reference_hard(kinematics, scene, u)
        for d, w, h, _dist in _reference_barriers(scene):
            cons.append(2 * d @ (J @ u - w) + scene.alpha * h >= 0)
        u_nom = _decision(kinematics, scene.nominal)
        W = np.array([1.0, params.yaw_weight]) if kinematics == "unicycle" else np.ones(2)
        prob = cp.Problem(cp.Minimize(cp.sum(cp.multiply(W, cp.square(u - u_nom)))), cons)
        prob.solve(solver=cp.CLARABEL, tol_gap_abs=1e-12, tol_gap_rel=1e-12, tol_feas=1e-12)
        assert prob.status == cp.OPTIMAL
        worst = max(worst, float(np.max(np.abs(_decision(kinematics, res.command) - u.value))))
    assert worst <= 1e-4, worst


@pytest.mark.parametrize("solver", SOLVERS)
@pytest.mark.parametrize("kinematics", KINEMATICS)
def test_released_command_matches_cvxpy_clarabel_soft_qp(kinematics: str, solver: str) -> None:
    """In conflicts the released command is the soft QP's optimum (normalised rows, same weights; the
    exact solver with the release priority of ``CbfQpFilter._release_qp``, OSQP without it)."""
    rng = np.random.default_rng(300 + len(kinematics))
    limits = scenes.draw_limits(rng, kinematics)
    params = CbfQpParams()
    factor = params.release_no_approach_factor if solver == "exact" else 0.0
    f = _filter(kinematics, limits, solver=solver, release_no_approach_factor=factor)
    worst = 0.0
    for _ in range(40):
        scene = scenes.conflict_scene(rng, limits, alpha=params.alpha, margin=params.margin,
                                      lookahead=params.lookahead)
        res = f.filter(scene.request())
        assert res.status == "released"
        _, J, _ = scene.reference()
        rows = _reference_barriers(scene)
        u, s, s2 = cp.Variable(2), cp.Variable(len(rows)), cp.Variable(len(rows))
        cons = _reference_hard(kinematics, scene, u) + [s >= 0] + ([s2 >= 0] if factor > 0 else [])
        rho = params.slack_weight
        penalty = 0
        for j, (d, w, h, dist) in enumerate(rows):
            demand = float((d / dist) @ w - scene.alpha * h / (2 * dist))  # [m/s] retreat demanded if > 0
            cons.append((d / dist) @ (J @ u) - demand + s[j] >= 0)
            if demand > 0 and factor > 0:  # closing in at all weighs factor times more
                cons.append((d / dist) @ (J @ u) + s2[j] >= 0)
                penalty += rho * (s[j] + cp.square(s[j])) + factor * rho * (s2[j] + cp.square(s2[j]))
            else:
                penalty += (1 + factor) * rho * (s[j] + cp.square(s[j]))
        u_nom = _decision(kinematics, scene.nominal)
        W = np.array([1.0, params.yaw_weight]) if kinematics == "unicycle" else np.ones(2)
        prob = cp.Problem(cp.Minimize(cp.sum(cp.multiply(W, cp.square(u - u_nom))) + penalty), cons)
        prob.solve(solver=cp.CLARABEL, tol_gap_abs=1e-12, tol_gap_rel=1e-12, tol_feas=1e-12)
        assert prob.status == cp.OPTIMAL
        worst = max(worst, float(np.max(np.abs(_decision(kinematics, res.command) - u.value))))
        assert res.slack == pytest.approx(float(np.max(s.value)), abs=1e-4)
    assert worst <= 1e-4, worst


# ---------------------------------------------------------------------- figure 2: conflicts
@pytest.mark.parametrize("solver", SOLVERS)
@pytest.mark.parametrize("kinematics", KINEMATICS)
def test_conflicts_release_least_violating_within_hard_limits_or_brake_when_forced(kinematics: str, solver: str) -> None:
    rng = np.random.default_rng(400 + len(kinematics))
    limits = scenes.draw_limits(rng, kinematics)
    f = _filter(kinematics, limits, solver=solver)
    failing = _filter(kinematics, limits, faults=AlwaysFail())
    n = 200
    for k in range(n):
        scene = dataclasses.replace(scenes.conflict_scene(rng, limits), stamp=0.1 * k)
        res = f.filter(scene.request())
        assert res.status == "released", res.diagnostics
        assert res.slack > TOL
        viol = scenes.reference_violations(scene, res.command)
        assert viol["barrier"] > TOL  # really violated, and reported with the violation's size
        assert res.slack == pytest.approx(viol["barrier"], rel=1e-6, abs=1e-9)
        assert max(v for key, v in viol.items() if key != "barrier") <= TOL
        assert {"track:0", "track:1"} & set(res.diagnostics["slacks"])
        forced = failing.filter(scene.request())
        assert forced.status == "brake" and forced.diagnostics["reason"] == "forced_failure"
        assert forced.command == brake_command(scene.v_now, limits, scene.dt)
    assert f.counters["released"] == f.counters["barrier_violations"] == n
    assert failing.counters["brake"] == failing.counters["forced_failures"] == n


# ---------------------------------------------------------------------- rule 2: braking admitted
@pytest.mark.parametrize("kinematics", KINEMATICS)
def test_hard_set_always_contains_braking_even_above_the_speed_limit(kinematics: str) -> None:
    rng = np.random.default_rng(5)
    limits = scenes.draw_limits(rng, kinematics)
    dt = 0.1
    speeds = np.concatenate([[0.0, 1e-12, limits.max_accel * dt], rng.uniform(0, 3 * limits.max_speed, 500)])
    for sp in speeds:
        ang = rng.uniform(0, 2 * math.pi)
        if kinematics == "unicycle":
            hard = unicycle_hard_set(float(sp * math.copysign(1, math.cos(ang))), limits, dt, 0.0)
            expected = brake_command(np.array([sp * math.copysign(1, math.cos(ang)), 0.0]), limits, dt)
            assert hard.brake[0] == pytest.approx(expected.vx, abs=1e-12)
        else:
            v = sp * np.array([math.cos(ang), math.sin(ang)])
            hard = holonomic_hard_set(v, limits, dt)
            expected = brake_command(v, limits, dt)
            assert np.allclose(hard.brake, [expected.vx, expected.vy], atol=1e-12)
        Hb = hard.H @ hard.brake
        assert np.all(Hb <= hard.upper + 1e-12) and np.all(Hb >= hard.lower - 1e-12)


def test_pushed_robot_still_gets_a_solved_command_inside_the_acceleration_limit() -> None:
    """Current velocity 1.8x the limit: the QP stays feasible and decelerates at most max_accel dt."""
    rng = np.random.default_rng(6)
    limits = scenes.draw_limits(rng, "holonomic")
    f = _filter("holonomic", limits)
    for _ in range(50):
        scene = scenes.feasible_scene(rng, limits)
        ang = rng.uniform(0, 2 * math.pi)
        scene = dataclasses.replace(scene, v_now=1.8 * limits.max_speed * np.array([math.cos(ang), math.sin(ang)]))
        res = f.filter(scene.request())
        assert res.status in ("corrected", "released"), res.diagnostics
        step = math.hypot(res.command.vx - scene.v_now[0], res.command.vy - scene.v_now[1])
        assert step <= limits.max_accel * scene.dt + TOL


# ---------------------------------------------------------------------- plumbing
def test_constraint_matrix_keeps_explicit_zeros_and_a_fixed_nonzero_count() -> None:
    be = OsqpBackend(max_barriers=5, hard_rows=32, slack=True, eps_abs=1e-5, eps_rel=1e-5, max_iter=4000,
                     polish=True)
    assert be.nnz == 2 * (5 + 32) + 2 * 5
    limits = scenes.draw_limits(np.random.default_rng(0), "holonomic")
    f = _filter("holonomic", limits, solver="osqp")
    rng = np.random.default_rng(1)
    counts = set()
    for _ in range(30):
        scene = scenes.feasible_scene(rng, limits, max_participants=3, max_static=0)
        res = f.filter(scene.request())
        if res.status == "corrected":
            a = f.hard_stage.solver._derivative_cache["A"]  # what OSQP was set up / updated with
            counts.add(len(a.data))
            assert len(a.data) == a.nnz == f.hard_stage.nnz  # zeros of the unused barrier rows still stored
    assert counts == {f.hard_stage.nnz}


def test_osqp_prints_nothing(capfd: pytest.CaptureFixture[str]) -> None:
    rng = np.random.default_rng(2)
    for kin in KINEMATICS:
        limits = scenes.draw_limits(rng, kin)
        f = _filter(kin, limits, solver="osqp")
        for _ in range(100):
            f.filter(scenes.feasible_scene(rng, limits).request())
        for _ in range(20):
            f.filter(scenes.conflict_scene(rng, limits).request())
    out, err = capfd.readouterr()
    assert out == "" and err == ""


class _FakeStage:
    def __init__(self, status: str, u: np.ndarray):
        self.status, self.u = status, u

    def solve(self, qp, accept=None):  # type: ignore[no-untyped-def]
        return Solution(self.status, self.u.copy(), np.zeros(qp.barriers), 1, True)

    def reset(self) -> None:
        pass


@pytest.mark.parametrize(("status", "u", "reason", "counter"), [
    ("maximum iterations reached", np.zeros(2), "solver status", "solver_failures"),
    ("solved inaccurate", np.zeros(2), "solver status", "solver_failures"),
    ("solved", np.array([np.nan, 0.0]), "re-check", "recheck_failures"),
    ("solved", np.array([50.0, 0.0]), "re-check", "recheck_failures"),  # breaks the speed rows
])
def test_solver_failures_and_failed_rechecks_brake_and_are_counted(status: str, u: np.ndarray, reason: str,
                                                                  counter: str) -> None:
    rng = np.random.default_rng(3)
    limits = scenes.draw_limits(rng, "holonomic")
    f = _filter("holonomic", limits, solver="osqp")
    f.hard_stage = _FakeStage(status, u)  # type: ignore[assignment]
    f.soft_stage = _FakeStage(status, u)  # type: ignore[assignment]
    scene = scenes.conflict_scene(rng, limits)
    res = f.filter(scene.request())
    assert res.status == "brake" and reason in res.diagnostics["reason"]
    assert res.command == brake_command(scene.v_now, limits, scene.dt)
    assert f.counters[counter] == 1 and f.counters["brake"] == 1


def test_a_solved_but_stale_answer_fails_the_recheck() -> None:
    """An answer to an old problem (what OSQP returns after a bad Ax update) never passes."""
    rng = np.random.default_rng(4)
    limits = scenes.draw_limits(rng, "holonomic")
    f = _filter("holonomic", limits, solver="osqp")
    scene = scenes.feasible_scene(rng, limits)
    old = f.filter(scene.request())
    far = dataclasses.replace(scene, v_now=-scene.v_now - 0.5 * np.sign(scene.v_now))
    f.hard_stage = _FakeStage("solved", _decision("holonomic", old.command))  # type: ignore[assignment]
    f.soft_stage = f.hard_stage  # type: ignore[assignment]
    res = f.filter(far.request())
    assert res.status == "brake" and f.counters["recheck_failures"] == 1


@pytest.mark.filterwarnings("ignore:overflow encountered")  # brake_command's norm of 1e308 (reported)
@pytest.mark.parametrize("kinematics", KINEMATICS)
def test_non_finite_or_huge_inputs_brake_with_a_finite_command(kinematics: str) -> None:
    rng = np.random.default_rng(7)
    limits = scenes.draw_limits(rng, kinematics)
    f = _filter(kinematics, limits)
    base = scenes.feasible_scene(rng, limits, max_participants=3)
    nan, inf = float("nan"), float("inf")
    cases = [
        dataclasses.replace(base, nominal=Command(nan, 0.0, 0.0)),
        dataclasses.replace(base, nominal=Command(0.2, 0.0, inf)),
        dataclasses.replace(base, positions=np.full((2, 2), nan), velocities=np.zeros((2, 2)), radii=np.full(2, 0.3)),
        dataclasses.replace(base, positions=np.ones((1, 2)), velocities=np.array([[inf, 0.0]]), radii=np.ones(1)),
        dataclasses.replace(base, v_now=np.array([nan, 0.0])),
        dataclasses.replace(base, nominal=Command(1e308, 0.0, 1e308)),
        dataclasses.replace(base, v_now=np.array([1e308, 0.0])),
    ]
    for scene in cases:
        res = f.filter(scene.request())
        assert res.command.is_finite(), scene
        assert res.status in ("brake", "corrected", "released")
        if not scene.nominal.is_finite() or not np.all(np.isfinite(scene.v_now)):
            assert res.status == "brake"
    assert f.counters["brake"] >= 5


def test_pass_when_nothing_is_near_and_the_nominal_is_inside_the_limits() -> None:
    limits = scenes.draw_limits(np.random.default_rng(8), "holonomic")
    f = _filter("holonomic", limits)
    scene = scenes.Scene(limits, 0.1, np.array([0.5, 0.0]), np.array([[8.0, 0.0]]), np.zeros((1, 2)),
                         np.array([0.3]), np.zeros((0, 2, 2)), np.zeros((0, 3)), Command(0.55, 0.02, 0.0), 1.5,
                         0.05, 0.15)
    res = f.filter(scene.request())
    assert res.status == "pass" and res.command == scene.nominal and res.diagnostics["correction_norm"] == 0.0


def test_unicycle_slows_for_a_person_ahead_and_keeps_vy_zero() -> None:
    limits = scenes.draw_limits(np.random.default_rng(9), "unicycle")
    f = _filter("unicycle", limits)
    ahead = limits.radius + 0.15 + 0.3 + 0.05 + 0.3
    scene = scenes.Scene(limits, 0.1, np.array([0.8 * limits.max_speed, 0.0]), np.array([[ahead, 0.0]]),
                         np.array([[-0.8, 0.0]]), np.array([0.3]), np.zeros((0, 2, 2)), np.zeros((0, 3)),
                         Command(limits.max_speed, 0.0, 0.0), 1.5, 0.05, 0.15)
    res = f.filter(scene.request())
    assert res.status in ("corrected", "released") and res.command.vy == 0.0
    assert res.command.vx < 0.8 * limits.max_speed
    assert "track:0" in res.diagnostics["active_barriers"] or res.status == "released"


def test_static_segments_and_discs_become_barriers() -> None:
    limits = scenes.draw_limits(np.random.default_rng(10), "holonomic")
    f = _filter("holonomic", limits)
    wall = np.array([[[limits.radius + 0.1, -2.0], [limits.radius + 0.1, 2.0]]])
    disc = np.array([[0.0, -(limits.radius + 0.3), 0.2]])
    scene = scenes.Scene(limits, 0.1, np.array([0.3, 0.0]), np.zeros((0, 2)), np.zeros((0, 2)), np.zeros(0), wall,
                         disc, Command(0.6, -0.4, 0.0), 1.5, 0.05, 0.15)
    res = f.filter(scene.request())
    assert res.status in ("corrected", "released")
    assert scenes.reference_violations(scene, res.command)["barrier"] <= TOL or res.status == "released"
    labels = res.diagnostics["active_barriers"] + list(res.diagnostics["slacks"])
    assert any(label.startswith("segment:") for label in labels)
    assert res.diagnostics["barrier_rows"] == 2  # the wall and the disc prop


# ---------------------------------------------------------------------- figure 7: forced failures
class SeededFailures(FaultHooks):
    """Forces the filter's solver to fail on a seeded 5 % of stamps, and on every stamp from
    ``latch_after`` [s] on (a persistent failure, to measure the stopping distance)."""

    def __init__(self, share: float = 0.05, latch_after: float | None = None):
        super().__init__()
        self.share, self.latch_after = share, latch_after
        self.forced: list[float] = []

    def reset(self, episode_seed: int) -> None:
        super().reset(episode_seed)
        self.rng = np.random.default_rng(stream_int(episode_seed, "fault/safety_filter"))
        self.forced = []

    def force_failure(self, component: str, stamp: float) -> bool:
        if component != "safety_filter":
            return False
        fail = bool(self.rng.random() < self.share) or (self.latch_after is not None and stamp >= self.latch_after)
        if fail:
            self.forced.append(round(stamp, 9))
            self.record(stamp, "forced_solver_failure", component=component)
        return fail


def _loop(faults: FaultHooks):
    scenario = load_scenario(Path(__file__).resolve().parents[1] / "scenarios" / "plaza_crossing.yaml")
    over = {"planner": config.ComponentSpec(type="orca"), "safety_filter": config.ComponentSpec(type="cbf_qp")}
    stack = build_stack(scenario, Registry.load(), faults=faults, overrides=over)
    return scenario, ClosedLoop(scenario, stack, compute_twin=False, keep_predictions=False)


def test_forced_failures_on_5_percent_of_steps_always_brake_in_closed_loop() -> None:
    faults = SeededFailures(0.05)
    scenario, loop = _loop(faults)
    h = loop.run(1003)
    dt, a = scenario.episode.control_period, scenario.robot.max_accel
    times = np.round(h.times[:len(h.filter_status)], 9)
    forced = set(faults.forced)
    assert len(forced) >= 3
    for k, t in enumerate(times):
        if t in forced:
            assert h.filter_status[k] == "brake"
            v0, v1 = h.robot_velocities[k], h.robot_velocities[k + 1]
            s0 = float(np.linalg.norm(v0))
            # braking at the acceleration limit along the current velocity, never reversing
            assert float(np.linalg.norm(v1)) == pytest.approx(max(s0 - a * dt, 0.0), abs=1e-6)
            assert float(v1 @ v0) >= -1e-12
    assert h.filter_status.count("brake") == len(forced)


@pytest.mark.parametrize("latch_after", [3.0])
def test_stopping_distance_after_a_persistent_solver_failure(latch_after: float) -> None:
    faults = SeededFailures(0.05, latch_after=latch_after)
    scenario, loop = _loop(faults)
    h = loop.run(1004)
    dt, a = scenario.episode.control_period, scenario.robot.max_accel
    k0 = int(np.flatnonzero(h.times >= latch_after - 1e-9)[0])
    v = float(np.linalg.norm(h.robot_velocities[k0]))
    assert v > 0.2  # it was moving when the solver failed for good
    stopped = np.flatnonzero(np.linalg.norm(h.robot_velocities[k0:], axis=1) <= 1e-9)
    assert len(stopped), "never stopped"
    path = np.linalg.norm(np.diff(h.robot_positions[k0:k0 + stopped[0] + 1], axis=0), axis=1).sum()
    latency = dt  # the failure is seen at the cycle's start, the command holds for one period
    assert path <= v**2 / (2 * a) + v * latency + 0.05
    assert all(s == "brake" for s in h.filter_status[k0:])
