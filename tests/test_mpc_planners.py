"""The MPC baselines ``mpc_cv`` and ``sicnav`` in closed loop: goal, avoidance, forced failures, determinism.

The conformance kit runs over both in tests/test_conformance.py. Each stack (and so each CasADi
build) is made once per module; the scenes are small open halls so an episode takes a second or two.
"""

from __future__ import annotations

import numpy as np
import pytest

from jppd_core.config import ComponentSpec, Scenario
from jppd_core.faults import FaultHooks
from jppd_core.loop import ClosedLoop, build_stack
from jppd_core.registry import Registry
from jppd_core.testing import make_context, make_observations, make_tracks
from jppd_core.types import Forecast

pytestmark = pytest.mark.needs("casadi")  # every test here builds mpc_cv or sicnav (jppd[mpc])

DT = 0.1
MAX_ACCEL = 1.5


def hall(populations: list[dict], length: float = 12.0) -> Scenario:
    """An open hall (length x 4 m); the robot drives from x = 1 to x = length - 1 along y = 2."""
    return Scenario.model_validate({
        "name": "hall", "family": "test",
        "world": {"size": [length, 4]},
        "robot": {"start": {"fixed": [1.0, 2.0]}, "goal": {"fixed": [length - 1.0, 2.0]},
                  "min_start_goal_distance": 1.0, "keep_clear_radius": 1.0, "max_accel": MAX_ACCEL},
        "participants": {"populations": populations},
        "episode": {"time_limit": 25.0, "control_period": DT},
    })


def head_on(inattentive: float) -> list[dict]:
    """One pedestrian walking along the robot's line toward it at 1.0 m/s."""
    return [{"class": "pedestrian", "count": 1, "speed": [1.0, 1.0], "radius": [0.25, 0.25],
             "behaviour": "crossing", "motion_model": "orca", "inattentive_share": inattentive,
             "start": {"min": [10.0, 1.99], "max": [10.01, 2.01]},
             "goal": {"min": [0.5, 1.99], "max": [0.51, 2.01]}, "at_goal": "stop"}]


class ForcedFailures(FaultHooks):
    """Forces the planner's solver to fail on a seeded share of cycles, or on every cycle from ``after``."""

    def __init__(self, share: float = 0.0, seed: int = 7, after: float | None = None):
        super().__init__()
        self.share, self.seed, self.after = share, seed, after
        self.forced: list[float] = []

    def reset(self, episode_seed: int) -> None:
        super().reset(episode_seed)
        self.forced = []

    def force_failure(self, component: str, stamp: float) -> bool:
        if component != "planner":
            return False
        cycle = int(round(stamp / DT))
        fail = (self.after is not None and stamp >= self.after - 1e-9) or (
            cycle >= 0 and np.random.default_rng([self.seed, cycle]).random() < self.share)
        if fail:
            self.forced.append(float(stamp))
        return bool(fail)


def bystander() -> list[dict]:
    """One pedestrian standing in a far corner, 1.5 m off the robot's line: "no one around".

    (A scenario with no participant at all trips ``jppd_core.loop._trace``, which cannot reshape
    an empty (T, 0, 2) trace; reported to the core's owner.)
    """
    return [{"class": "pedestrian", "count": 1, "speed": [0.3, 0.3], "radius": [0.2, 0.2],
             "behaviour": "crossing", "motion_model": "orca", "inattentive_share": 0.0,
             "start": {"min": [6.0, 3.6], "max": [6.01, 3.61]},
             "goal": {"min": [6.0, 3.6], "max": [6.01, 3.61]}, "at_goal": "stop"}]


REGISTRY = Registry.load()
FREE = hall(bystander())
HEAD_ON = hall(head_on(1.0))
HEAD_ON_REACTIVE = hall(head_on(0.0))
_STACKS: dict[tuple[str, int], object] = {}


def run(planner: str, scenario: Scenario, seed: int = 1000, faults: FaultHooks | None = None):
    """One episode of ``scenario`` with ``planner`` (the stack is built once per planner and hooks)."""
    key = (planner, id(faults))
    if key not in _STACKS:
        _STACKS[key] = build_stack(scenario, REGISTRY, faults=faults,
                                   overrides={"planner": ComponentSpec(type=planner)})
    loop = ClosedLoop(scenario, _STACKS[key], compute_twin=False, keep_predictions=False)  # type: ignore[arg-type]
    return loop.run(seed)


@pytest.mark.parametrize("planner", ["mpc_cv", "sicnav"])
def test_reaches_the_goal_with_no_one_around(planner: str) -> None:
    h = run(planner, FREE)
    assert h.outcome == "success", (h.outcome, h.fallbacks)
    assert not h.fallbacks
    assert h.times[-1] < 15.0  # 10 m at up to 1 m/s: no dawdling


@pytest.mark.parametrize("planner", ["mpc_cv", "sicnav"])
def test_avoids_a_participant_walking_at_it(planner: str) -> None:
    # The pedestrian is inattentive: it walks the robot's line and never yields, so the robot
    # must leave the line itself. The straight planner hits it in this scene (checked below).
    h = run(planner, HEAD_ON)
    assert h.outcome == "success", (h.outcome, h.collision_with, h.fallbacks)
    assert float(np.min(h.min_clearance_per_cycle)) > 0.0
    lateral = np.abs(h.robot_positions[:, 1] - 2.0).max()
    assert lateral > 0.3  # it went round, not through


def test_the_head_on_scene_needs_avoidance() -> None:
    h = run("straight", HEAD_ON)
    assert h.outcome == "collision"


@pytest.mark.parametrize("planner", ["mpc_cv", "sicnav"])
def test_forced_failures_on_5_percent_of_cycles_always_brake(planner: str) -> None:
    # A reactive pedestrian: braking in front of one who never yields could end in contact that
    # is not the robot's doing; here any contact would be.
    faults = ForcedFailures(share=0.05, seed=11)
    h = run(planner, HEAD_ON_REACTIVE, faults=faults)
    forced = faults.forced
    assert len(forced) >= 3  # the seeded 5 % hit a handful of this episode's ~120 cycles
    events = [e for e in h.events if e["kind"] == "solver_failure"]
    assert [e["t"] for e in events] == [round(t, 6) for t in forced]  # every forced cycle fell back
    assert h.fallbacks.get("solver_failure") == len(forced)
    speeds = np.linalg.norm(h.robot_velocities, axis=1)
    for t in forced:
        i = int(np.argmin(np.abs(h.times - t)))
        # braking at the acceleration limit on that cycle (the actuator's own limit)
        assert speeds[i + 1] <= max(speeds[i] - MAX_ACCEL * DT, 0.0) + 1e-9
    assert h.outcome == "success", (h.outcome, h.collision_with)


@pytest.mark.parametrize("planner", ["mpc_cv", "sicnav"])
def test_stopping_distance_after_a_solver_failure(planner: str) -> None:
    # SAFETY.md figure 7: stopping distance within v^2 / 2a + v * latency + 0.05 m.
    faults = ForcedFailures(after=4.0)
    h = run(planner, FREE, faults=faults)
    i = int(np.argmin(np.abs(h.times - 4.0)))
    v0 = float(np.linalg.norm(h.robot_velocities[i]))
    assert v0 > 0.8  # it was cruising
    speeds = np.linalg.norm(h.robot_velocities[i:], axis=1)
    stop = i + int(np.argmax(speeds < 1e-9))
    assert speeds[stop - i] < 1e-9, "never stopped"
    travelled = float(np.linalg.norm(h.robot_positions[stop] - h.robot_positions[i]))
    assert travelled <= v0**2 / (2 * MAX_ACCEL) + v0 * DT + 0.05
    assert h.outcome == "timeout" and h.fallbacks["solver_failure"] == len(faults.forced)


@pytest.mark.parametrize("planner", ["mpc_cv", "sicnav"])
def test_two_runs_give_identical_commands(planner: str) -> None:
    a, b = run(planner, HEAD_ON, seed=1001), run(planner, HEAD_ON, seed=1001)
    assert np.array_equal(a.nominal_commands, b.nominal_commands)
    assert np.array_equal(a.executed_commands, b.executed_commands)


def test_mpc_cv_uses_every_kept_forecast_sample() -> None:
    # Two equally weighted modes: one passes left of the robot's line, one right. Each is a
    # constraint of its own (samples_per_participant = 2), so the plan keeps clear of both.
    from jppd_mpc.mpc_cv import MpcCvPlanner

    ctx = make_context("holonomic", horizon_steps=16)
    planner = MpcCvPlanner(ctx, {"samples_per_participant": 2})
    planner.reset(0)
    obs = make_observations(1, n_participants=1, seed=3)[0]
    tracks = make_tracks(obs)
    t = DT * np.arange(1, 17)
    goal = obs.goal.position / np.linalg.norm(obs.goal.position)
    side = np.array([-goal[1], goal[0]])
    modes = [1.0 * goal + 0.35 * s * side for s in (1.0, -1.0)]
    traj = np.stack([(m[None] + 0.6 * goal[None] * t[:, None])[None] for m in modes])  # (2, 1, K, 2)
    forecast = Forecast(obs.stamp, tracks.ids, traj, np.array([0.5, 0.5]), DT)
    plan = planner.plan(obs, tracks, forecast)
    need = ctx.robot.radius + tracks.radii[0]
    for m in range(2):
        gap = np.linalg.norm(plan.trajectory - traj[m, 0], axis=1).min()
        assert gap >= need - 0.02, (m, gap)


def test_warm_start_is_shifted_in_the_world_frame() -> None:
    # Velocities stored in frame A must come back as the same world velocities in frame B.
    from jppd_core.types import Frame2D
    from jppd_mpc.robot_model import shifted_guess, to_world

    limits = make_context("holonomic").robot
    frame_a = Frame2D(np.array([1.0, 2.0]), 0.3)
    frame_b = Frame2D(np.array([1.1, 2.05]), 0.3 + np.pi / 2)
    u_a = np.array([[1.0, 0.0], [0.9, 0.1], [0.8, 0.2], [0.7, 0.3]])  # (K, 2) in frame A
    guess = shifted_guess(limits, to_world(limits, u_a.reshape(-1), frame_a), frame_b, 1).reshape(-1, 2)
    expected = frame_b.vectors_to_frame(frame_a.vectors_to_world(u_a[[1, 2, 3, 3]]))
    np.testing.assert_allclose(guess, expected, atol=1e-12)


def test_forecast_rows_are_matched_by_id_and_extended() -> None:
    from jppd_mpc.scene import forecast_for

    obs = make_observations(1, n_participants=3, seed=2)[0]
    tracks = make_tracks(obs)
    # A 4-step forecast for the last two tracks only, in reversed order, bending sideways.
    steps = np.arange(1, 5)[:, None] * DT
    rows = [tracks.positions[i] + np.array([0.0, 1.0]) * steps for i in (2, 1)]
    fc = Forecast(obs.stamp, tracks.ids[[2, 1]], np.stack(rows)[None], np.ones(1), DT)
    out, w = forecast_for(tracks, fc, 8, DT)
    assert out.shape == (1, 3, 8, 2) and w.tolist() == [1.0]
    cv = tracks.positions[0] + tracks.velocities[0] * DT * np.arange(1, 9)[:, None]
    np.testing.assert_allclose(out[0, 0], cv)  # not in the forecast: constant velocity
    for i, row in ((2, rows[0]), (1, rows[1])):
        np.testing.assert_allclose(out[0, i, :4], row)  # matched by id, not by row
        np.testing.assert_allclose(out[0, i, 4:], row[-1] + np.array([0.0, 1.0]) * np.arange(1, 5)[:, None] * DT)
