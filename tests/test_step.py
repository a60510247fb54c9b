"""The step API (issue 21): ClosedLoop.reset(seed) / step() / run(), the one control cycle
(jppd_core.cycle.ControlCycle) and the watchdogs and fallbacks of jppd_core.watchdogs.

run() is reset() plus step() until done; reset(seed) starts every episode from the same state;
the control cycle needs nothing but observations (what a deployment runtime feeds it); each
watchdog brakes with its one fallback; a non-finite planner output gets one fallback whether the
planner returned it or raised it (jppd_core.adapters).
"""

from __future__ import annotations

import importlib.util
import io
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from jppd_core.config import Scenario
from jppd_core.cycle import ControlCycle, CycleEvent, StepResult
from jppd_core.errors import SolverFailure
from jppd_core.history import history_digest
from jppd_core.interfaces import Planner
from jppd_core.loop import ClosedLoop, build_stack
from jppd_core.registry import Registry
from jppd_core.types import Command, Frame2D, Plan, Tracks
from jppd_core.watchdogs import FALLBACKS, CycleWatchdogs, PlannerHold, Watchdogs

ROOT = Path(__file__).resolve().parents[1]
DT = 0.1


def light(faults: list[dict[str, Any]] | None = None, **episode: Any) -> Scenario:
    """10 m x 6 m, four pedestrians crossing the robot's route, 12 s."""
    return Scenario.model_validate({
        "name": "light", "family": "plaza_crossing", "world": {"size": [10, 6]},
        "robot": {"start": {"fixed": [1.0, 3.0]}, "goal": {"fixed": [9.0, 3.0]}},
        "participants": {"populations": [
            {"class": "pedestrian", "count": 2, "start": {"min": [4, 0.5], "max": [6, 1.0]},
             "goal": {"min": [4, 5.0], "max": [6, 5.5]}, "at_goal": "new_goal"},
            {"class": "pedestrian", "count": 2, "start": {"min": [4, 5.0], "max": [6, 5.5]},
             "goal": {"min": [4, 0.5], "max": [6, 1.0]}, "at_goal": "new_goal"}]},
        "sensors": {"lidar": {"beams": 90}},
        "episode": {"time_limit": 12.0, **episode},
        "faults": faults or [],
    })


ALL_FAULTS = [{"kind": "tracker_freeze", "at": 2.0, "duration": 0.5},
              {"kind": "sensor_blackout", "at": 4.0, "duration": 0.3},
              {"kind": "planner_non_finite", "probability": 0.1, "value": "mixed"},
              {"kind": "localization_jump", "offset": 0.5, "yaw_deg": 30.0, "at": 6.0},
              {"kind": "actuation_delay", "cycles": 2, "at": 7.0, "duration": 1.0}]


@pytest.fixture(scope="module")
def registry() -> Registry:
    return Registry.load()


def stepped(loop: ClosedLoop, seed: int) -> tuple[list[StepResult], Any]:
    loop.reset(seed)
    steps = []
    while not loop.done:
        steps.append(loop.step())
    return steps, loop.history()


@pytest.mark.parametrize("faults", [None, ALL_FAULTS], ids=["nominal", "faults"])
def test_run_is_reset_then_step_until_done(registry: Registry, faults: Any) -> None:
    sc = light(faults)
    loop = ClosedLoop(sc, build_stack(sc, registry))
    h = loop.run(3)
    steps, h2 = stepped(loop, 3)
    assert history_digest(h2) == history_digest(h)
    assert len(steps) == h.steps and steps[-1].done and steps[-1].outcome == h.outcome
    assert all(not r.done and r.outcome is None for r in steps[:-1])
    for k, r in enumerate(steps):  # each step's record is the history's row
        frame = r.observation.frame
        v = frame.vectors_to_world(np.array([r.command.vx, r.command.vy]))
        assert np.array_equal(h.filtered_commands[k], [v[0], v[1], r.command.yaw_rate])
        assert np.array_equal(h.executed_commands[k], r.executed) and h.filter_status[k] == r.status
        assert r.latencies.cycle is not None and r.latencies.cycle >= r.latencies.planner
    events = [e.as_dict() for r in steps for e in r.events]
    assert h.events[:len(events)] == events and h.events[len(events):] == loop.faults.occurrences
    counted: dict[str, int] = {}
    for e in events:
        counted[e["kind"]] = counted.get(e["kind"], 0) + 1
    assert counted == h.fallbacks
    if faults:
        assert {"stale_tracks", "missed_update", "localization_jump", "non_finite_output"} <= set(h.fallbacks)


def test_reset_seed_is_reproducible_whatever_ran_before(registry: Registry) -> None:
    """The same seed, fresh or after other episodes (and after one stopped midway), gives the same
    episode: components, fault hooks, watchdogs and the planner hold all start over."""
    sc = light(ALL_FAULTS)
    fresh = ClosedLoop(sc, build_stack(sc, registry), compute_twin=False).run(5)
    loop = ClosedLoop(sc, build_stack(sc, registry), compute_twin=False)
    loop.run(6)
    loop.reset(7)
    for _ in range(45):  # abandoned mid-episode, past the tracker freeze and the blackout
        loop.step()
    again = loop.run(5)
    assert history_digest(again) == history_digest(fresh)


def test_step_needs_a_running_episode(registry: Registry) -> None:
    sc = light(time_limit=0.3)
    loop = ClosedLoop(sc, build_stack(sc, registry), compute_twin=False)
    with pytest.raises(RuntimeError, match="reset"):
        loop.step()
    loop.reset(0)
    results = [loop.step() for _ in range(3)]
    assert loop.done and results[-1].outcome == "timeout"
    with pytest.raises(RuntimeError, match="reset"):
        loop.step()


def test_the_control_cycle_needs_only_observations(registry: Registry, monkeypatch: pytest.MonkeyPatch) -> None:
    """A second ControlCycle fed the observations of a simulated episode (as a runtime feeds those
    of a transport) decides the same commands; it has no world and moves nothing."""
    sc = light()
    warm: list[Any] = []
    original = ControlCycle.warm_up

    def warm_up(self: ControlCycle, observation: Any) -> Any:
        warm.append(observation)
        return original(self, observation)

    monkeypatch.setattr(ControlCycle, "warm_up", warm_up)
    steps, _ = stepped(ClosedLoop(sc, build_stack(sc, registry), compute_twin=False), 2)
    monkeypatch.setattr(ControlCycle, "warm_up", original)
    cycle = ControlCycle(sc, build_stack(sc, registry))
    cycle.reset(2)
    for obs in warm:
        cycle.warm_up(obs)
    for r in steps:
        mine = cycle.step(r.observation)
        assert mine.command == r.command and mine.status == r.status and mine.nominal == r.nominal
        assert mine.executed is None and mine.outcome is None and not mine.done
        assert mine.events == r.events


# ------------------------------------------------------------------ watchdogs, one at a time
def _tracks(stamp: float) -> Tracks:
    return Tracks.empty(stamp, 8, DT)


def test_each_perception_watchdog_and_its_order() -> None:
    wd = CycleWatchdogs(stale_timeout=0.15, control_period=DT, brake_on_missed_update=True)
    assert [a.kind for a in wd.perception(0.0, _tracks(0.0), None)] == ["sensor_blackout"]  # never a scan

    class Scan:
        def __init__(self, stamp: float):
            self.stamp = stamp

    wd.saw_scan(Scan(1.0))  # type: ignore[arg-type]
    assert wd.perception(1.0, _tracks(1.0), None) == []
    assert [a.kind for a in wd.perception(1.1, _tracks(1.1), None)] == ["missed_update"]  # scan 0.1 s old
    assert [a.kind for a in wd.perception(1.0, _tracks(0.9), None)] == ["missed_update"]  # tracks 0.1 s old
    kinds = [a.kind for a in wd.perception(1.2, _tracks(1.0), (0.5, 0.3))]
    assert kinds == ["stale_tracks", "sensor_blackout", "localization_jump"]  # missed_update not on top
    wd.saw_scan(None)
    wd.saw_scan(Scan(0.5))  # type: ignore[arg-type]  # an older scan does not refresh
    assert wd.last_scan == 1.0
    off = CycleWatchdogs(stale_timeout=0.15, control_period=DT, brake_on_missed_update=False)
    off.saw_scan(Scan(1.0))  # type: ignore[arg-type]
    assert off.perception(1.1, _tracks(1.0), None) == []
    wd.reset()
    assert wd.last_scan == -math.inf and wd.localization.reference is None
    assert {a for a in ("stale_tracks", "sensor_blackout", "missed_update", "localization_jump",
                        "non_finite_command")} <= set(FALLBACKS)


def test_actuator_guard_stops_anything_non_finite() -> None:
    assert CycleWatchdogs.actuator_guard(Command(0.3, 0.1, 0.0)) == (Command(0.3, 0.1, 0.0), None)
    for bad in (Command(float("nan"), 0.0, 0.0), Command(0.0, 0.0, float("inf"))):
        command, alarm = CycleWatchdogs.actuator_guard(bad)
        assert command == Command.stop() and alarm is not None and alarm.kind == "non_finite_command"


def test_planner_hold_keeps_the_world_velocity_for_a_bounded_time() -> None:
    hold = PlannerHold(0.1)
    frame = Frame2D(np.array([1.0, 2.0]), 0.0)
    assert hold.command(0.0, frame) is None  # nothing valid yet: brake
    hold.remember(Plan(1.0, np.zeros((3, 2)), DT, Command(0.5, 0.0, 0.2)), frame)
    turned = Frame2D(np.array([1.05, 2.0]), math.pi / 2)
    cmd, stamp = hold.command(1.1, turned)  # type: ignore[misc]
    assert stamp == 1.0 and cmd.vx == pytest.approx(0.0, abs=1e-12) and cmd.vy == pytest.approx(-0.5)
    assert cmd.yaw_rate == 0.2
    assert hold.command(1.2 + 1e-6, turned) is None  # older than planner_hold: brake
    hold.reset()
    assert hold.command(1.1, frame) is None


class Faulty(Planner):
    """The scenario's planner, failing on the cycles ``bad`` in one of several ways."""

    def __init__(self, inner: Planner, bad: set[int], how: str):
        super().__init__(inner.context)
        self.inner, self.bad, self.how = inner, bad, how
        self.uses_predictions = inner.uses_predictions

    def reset(self, seed: int) -> None:
        self.inner.reset(seed)

    def _plan(self, observation: Any, tracks: Any, forecast: Any) -> Plan:
        plan = self.inner.plan(observation, tracks, forecast)
        if round(observation.stamp / DT) not in self.bad:
            return plan
        if self.how == "raised":  # what jppd_core.adapters does with a non-finite trajectory
            from jppd_core.adapters import trajectory_to_command

            trajectory_to_command(np.full((3, 2), np.nan), DT, self.context.robot)
        if self.how == "returned":
            return Plan(plan.stamp, plan.trajectory, plan.dt, Command(float("nan"), 0.0, 0.0))
        if self.how == "declared":
            raise SolverFailure("infeasible")
        raise AssertionError(self.how)


@pytest.mark.parametrize("how", ["raised", "returned", "declared"])
def test_one_fallback_per_planner_failure_kind(registry: Registry, how: str) -> None:
    """A non-finite planner output is held for one cycle (then braked) whether the planner
    returned it or raised it as NonFiniteOutput; a declared failure brakes at once."""
    sc = light()
    stack = build_stack(sc, registry)
    stack.planner = Faulty(stack.planner, {10, 20, 21}, how)
    steps, h = stepped(ClosedLoop(sc, stack, compute_twin=False), 1000)
    n = h.nominal_commands
    kinds = {k: [e.kind for e in steps[k].events] for k in (10, 20, 21)}
    if how == "declared":
        assert kinds == {10: ["solver_failure"], 20: ["solver_failure"], 21: ["solver_failure"]}
        assert all(np.all(n[k] == 0.0) for k in (10, 20, 21)) and "planner_hold" not in h.fallbacks
        return
    assert kinds == {10: ["non_finite_output", "planner_hold"], 20: ["non_finite_output", "planner_hold"],
                     21: ["non_finite_output"]}
    assert np.allclose(n[10], n[9], atol=1e-9) and np.any(n[10] != 0) and np.all(n[21] == 0.0)
    assert steps[10].plan is None and steps[10].planner_fell_back


def test_each_fault_watchdog_brakes_in_the_cycle_it_fires(registry: Registry) -> None:
    """Every watchdog that fires replaces the filter's command by a stop in that cycle
    (``StepResult.braked_by``), and only then."""
    sc = light(ALL_FAULTS)
    steps, _ = stepped(ClosedLoop(sc, build_stack(sc, registry), compute_twin=False), 4)
    fired = set()
    for r in steps:
        fired |= set(r.braked_by)
        if r.braked_by:
            assert r.command == Command.stop()
        assert set(r.braked_by) == {e.kind for e in r.events} & {
            "stale_tracks", "sensor_blackout", "missed_update", "localization_jump"}
    assert {"stale_tracks", "sensor_blackout", "missed_update", "localization_jump"} <= fired
    assert all(isinstance(e, CycleEvent) for r in steps for e in r.events)


# ------------------------------------------------------------------ the deployment example
@pytest.mark.needs("filterpy", "osqp")  # the deployment scenario's kalman tracker and cbf_qp filter
def test_the_deployment_example_drives_closed_loop_step(registry: Registry) -> None:
    """examples/deploy_jppd_cbf.py plays the cycle of ClosedLoop.step(): the same commands as run()."""
    spec = importlib.util.spec_from_file_location("deploy_jppd_cbf", ROOT / "examples" / "deploy_jppd_cbf.py")
    deploy = importlib.util.module_from_spec(spec)  # type: ignore[arg-type]
    spec.loader.exec_module(deploy)  # type: ignore[union-attr]
    from jppd_core.scenario_loading import load_scenario

    sc = load_scenario(ROOT / "scenarios" / "jppd_cbf_deployment.yaml",
                       ["stack.planner.type=orca", "stack.planner.params={}", "episode.time_limit=3"])
    stack = build_stack(sc, registry)
    out = io.StringIO()
    steps = deploy.drive(ClosedLoop(sc, stack, compute_twin=False), 1000, out)
    h = ClosedLoop(sc, build_stack(sc, registry), compute_twin=False).run(1000)
    assert np.array_equal(np.array([r.executed for r in steps]), h.executed_commands)
    assert "t=  1.0 s" in out.getvalue()
    assert deploy.main(["--set", "stack.planner.type=orca", "--set", "stack.planner.params={}",
                        "--set", "episode.time_limit=1"]) == 0
    assert deploy.main(["--set", "episode.time_limit=-1"]) == 2  # a bad override: one line, exit 2
