"""The closed loop's watchdogs (issue 3, item 4; SAFETY.md rules 4 and 5, figures 5 and 8).

Stale tracks and sensor blackouts brake, independently of each other; a localization jump is
found from integrated odometry in the cycle it happens; nothing non-finite reaches the actuator,
whichever stage produced it; the actuator limits hold per sample under faults.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest

from jppd_core.config import Scenario
from jppd_core.faults import FaultHooks
from jppd_core.interfaces import Planner, SafetyFilter, Tracker
from jppd_core.loop import ClosedLoop, build_stack
from jppd_core.watchdogs import LocalizationMonitor, Watchdogs
from jppd_core.registry import Registry
from jppd_core.sim.world import World
from jppd_core.types import Command, FilterResult, Plan, Tracks

DT = 0.1
WATCHDOG_KINDS = {"stale_tracks", "sensor_blackout", "localization_jump", "non_finite_output", "non_finite_command",
                  "missed_update"}


def light(faults: list[dict[str, Any]] | None = None) -> Scenario:
    """A 10 m x 6 m hall, two pedestrians well off the route, 12 s: the robot cruises at 1 m/s."""
    return Scenario.model_validate({
        "name": "hall", "family": "test", "world": {"size": [10, 6]},
        "robot": {"start": {"fixed": [1.0, 3.0]}, "goal": {"fixed": [9.0, 3.0]}},
        "participants": {"populations": [
            {"class": "pedestrian", "count": 2, "start": {"min": [3, 0.4], "max": [7, 0.8]},
             "goal": {"min": [3, 0.4], "max": [7, 0.8]}, "at_goal": "new_goal"}]},
        "sensors": {"lidar": {"beams": 90}},
        "episode": {"time_limit": 12.0},
        "faults": faults or [],
    })


@pytest.fixture(scope="module")
def registry() -> Registry:
    return Registry.load()


def loop_for(scenario: Scenario, registry: Registry, **kw: Any) -> ClosedLoop:
    return ClosedLoop(scenario, build_stack(scenario, registry), compute_twin=False, **kw)


def speeds(h: Any) -> np.ndarray:
    return np.linalg.norm(h.executed_commands[:, :2], axis=1)


def first(h: Any, kind: str) -> float | None:
    times = [e["t"] for e in h.events if e["kind"] == kind]
    return min(times) if times else None


# ------------------------------------------------------------------------------- stale tracks
def test_frozen_tracker_brakes_within_0_2_s_at_the_acceleration_limit(registry: Registry) -> None:
    h = loop_for(light([{"kind": "tracker_freeze", "at": 3.0, "duration": 2.0}]), registry).run(0)
    onset = first(h, "fault/tracker_freeze")
    brake = first(h, "stale_tracks")
    assert onset == pytest.approx(3.0) and brake is not None and brake - onset <= 0.2 + 1e-9
    k = round(brake / DT)
    v = speeds(h)
    assert v[k - 1] > 0.5  # it was cruising
    stop = k + int(math.ceil(v[k - 1] / (1.5 * DT)))
    assert np.all(np.diff(v[k - 1:stop + 1]) <= 1e-9) and np.all(v[stop:round(5.0 / DT)] < 0.05)
    assert np.all(h.filtered_commands[k:round(5.0 / DT)] == 0.0)  # the stop command, every cycle
    assert v[round(5.5 / DT)] > 0.1 and h.outcome == "success"  # it drives on after the freeze


class FreshTracker(Tracker):
    """Reports no one, always with the current stamp: it never looks at the scan."""

    def _update(self, observation: Any) -> Tracks:
        return Tracks.empty(observation.stamp, self.context.history_steps, self.context.control_period)


def test_blackout_brakes_even_when_the_tracker_looks_fresh(registry: Registry) -> None:
    sc = light([{"kind": "sensor_blackout", "at": 3.0, "duration": 1.0}])
    stack = build_stack(sc, registry)
    stack.tracker = FreshTracker(stack.tracker.context)
    h = ClosedLoop(sc, stack, compute_twin=False).run(0)
    braked = [round(e["t"], 6) for e in h.events if e["kind"] == "sensor_blackout"]
    assert braked == pytest.approx([3.1 + DT * i for i in range(9)])  # last scan at 2.9 s: > 0.15 s from 3.1 s
    assert "stale_tracks" not in h.fallbacks
    assert np.all(h.filtered_commands[31:40] == 0.0)


def test_blackout_with_ground_truth_tracker_also_makes_its_tracks_stale(registry: Registry) -> None:
    h = loop_for(light([{"kind": "sensor_blackout", "at": 3.0, "duration": 0.5}]), registry).run(0)
    stamps = {r.step: r.stamp for r in h.tracks}
    assert all(stamps[k] == pytest.approx(2.9) for k in range(30, 35))  # the old detections, old stamp
    assert stamps[35] == pytest.approx(3.5)
    assert h.fallbacks["stale_tracks"] == h.fallbacks["sensor_blackout"] == 4


def test_braking_starts_at_the_first_cycle_without_a_scan(registry: Registry) -> None:
    """Blackout from 3.0 s: the first blind cycle (t = 3.0 s, the last scan 0.1 s old) already
    brakes (``missed_update``), one cycle before the 0.15 s timeout's ``sensor_blackout``; with
    ``brake_on_missed_update`` off, braking starts only then."""
    out = {}
    for on in (True, False):
        sc = light([{"kind": "sensor_blackout", "at": 3.0, "duration": 0.5}])
        sc = sc.model_copy(update={"episode": sc.episode.model_copy(update={"brake_on_missed_update": on})})
        out[on] = loop_for(sc, registry).run(0)
    assert first(out[True], "missed_update") == pytest.approx(3.0)
    assert first(out[True], "sensor_blackout") == first(out[False], "sensor_blackout") == pytest.approx(3.1)
    assert "missed_update" not in out[False].fallbacks
    v_on, v_off = speeds(out[True]), speeds(out[False])
    assert v_on[29] == pytest.approx(v_off[29]) and v_on[29] > 0.5  # cruising before the blackout
    assert v_on[30] < v_on[29] - 0.1 and v_off[30] == pytest.approx(v_off[29], abs=0.05)  # one cycle earlier
    assert out[True].outcome == "success"  # and it drives on afterwards


def test_nominal_episodes_trigger_no_watchdog(registry: Registry) -> None:
    loop = loop_for(light(), registry)
    for seed in (0, 1):
        assert not WATCHDOG_KINDS & set(loop.run(seed).fallbacks)


# --------------------------------------------------------------------------- non-finite values
class NanPlanner(Planner):
    uses_predictions = False

    def __init__(self, context: Any, part: str):
        super().__init__(context)
        self.part = part

    def _plan(self, observation: Any, tracks: Any, forecast: Any) -> Plan:
        traj = np.outer(np.arange(1, 5) * 0.1, [1.0, 0.0])
        cmd = Command(1.0, 0.0, 0.0)
        if self.part == "command" and round(observation.stamp / DT) % 3 == 0:
            cmd = Command(float("nan"), 0.0, 0.0)
        if self.part == "trajectory" and round(observation.stamp / DT) % 3 == 0:
            traj = np.full_like(traj, np.inf)
        return Plan(observation.stamp, traj, DT, cmd)


class NanFilter(SafetyFilter):
    def _filter(self, request: Any) -> FilterResult:
        bad = round(request.observation.stamp / DT) % 4 == 0
        cmd = Command(float("inf"), -float("inf"), 0.0) if bad else request.nominal
        return FilterResult(request.observation.stamp, cmd, request.nominal, "pass")


class NanActuation(FaultHooks):
    def on_actuation(self, t: float, command: Command) -> Command:
        return Command(float("nan"), 0.0, float("nan")) if round(t / DT) % 5 == 0 else command


@pytest.mark.parametrize("source, counted", [
    ("planner_command", "non_finite_output"),
    ("planner_trajectory", "non_finite_output"),
    ("filter", "non_finite_output"),
    ("actuation", "non_finite_command"),
])
def test_non_finite_values_never_reach_the_actuator(registry: Registry, monkeypatch: pytest.MonkeyPatch,
                                                    source: str, counted: str) -> None:
    sc = light()
    hooks = NanActuation() if source == "actuation" else None
    stack = build_stack(sc, registry, faults=hooks)
    if source.startswith("planner"):
        stack.planner = NanPlanner(stack.planner.context, source.split("_")[1])
    if source == "filter":
        stack.safety_filter = NanFilter(stack.safety_filter.context)
    seen: list[np.ndarray] = []
    original = World.step

    def step(self: World, velocity: np.ndarray, yaw_rate: float) -> dict:
        seen.append(np.array([*velocity, yaw_rate], dtype=float))
        return original(self, velocity, yaw_rate)

    monkeypatch.setattr(World, "step", step)
    h = ClosedLoop(sc, stack, compute_twin=False).run(0)
    assert seen and np.all(np.isfinite(np.array(seen)))
    assert h.fallbacks[counted] >= h.steps // 6 and "actuator_non_finite" not in h.fallbacks


def test_actuator_limits_hold_per_sample_under_faults(registry: Registry) -> None:
    sc = light([{"kind": "actuation_delay", "cycles": 3, "at": 1.0, "duration": 3.0},
                {"kind": "planner_non_finite", "probability": 0.2, "value": "mixed"},
                {"kind": "localization_jump", "at": 5.0, "duration": 1.0}])
    h = loop_for(sc, registry).run(4)
    v = h.executed_commands[:, :2]
    assert np.all(np.linalg.norm(v, axis=1) <= sc.robot.max_speed + 1e-9)
    dv = np.linalg.norm(np.diff(np.vstack([np.zeros((1, 2)), v]), axis=0), axis=1)
    assert np.all(dv <= sc.robot.max_accel * DT + 1e-9)
    assert np.all(np.abs(h.executed_commands[:, 2]) <= sc.robot.max_yaw_rate + 1e-9)


# ------------------------------------------------------------------------- localization jumps
def _believed_positions(monkeypatch: pytest.MonkeyPatch) -> list[tuple[float, np.ndarray, np.ndarray]]:
    """Patch World.observe to log (t, believed position, true position) per robot cycle."""
    log: list[tuple[float, np.ndarray, np.ndarray]] = []
    original = World.observe

    def observe(self: World, localization: Any = None, previous_yaw: Any = None) -> Any:
        if localization is not None:
            log.append((self.time, np.array(localization[0], float), self.robot_position))
        return original(self, localization, previous_yaw)

    monkeypatch.setattr(World, "observe", observe)
    return log


@pytest.mark.parametrize("mode", ["reanchor", "accept"])
def test_localization_jump_found_in_its_cycle_and_handled(registry: Registry, monkeypatch: pytest.MonkeyPatch,
                                                          mode: str) -> None:
    log = _believed_positions(monkeypatch)
    sc = light([{"kind": "localization_jump", "offset": 0.5, "yaw_deg": 30.0, "at": 3.0}])
    h = loop_for(sc, registry, watchdogs=Watchdogs(on_jump=mode)).run(0)
    assert [e["t"] for e in h.events if e["kind"] == "localization_jump"] == pytest.approx([3.0])  # once, at onset
    k = round(3.0 / DT)
    assert np.all(h.filtered_commands[k] == 0.0)  # brake in that cycle
    error = [float(np.linalg.norm(b - t)) for _, b, t in log]
    assert max(error[:k]) < 0.02
    if mode == "reanchor":  # back on the odometry-propagated pose: within odometry drift
        assert max(error[k:]) < 0.05
    else:
        assert min(error[k:]) > 0.45


def test_monitor_judges_by_odometry_not_by_how_far_the_pose_moved() -> None:
    mon = LocalizationMonitor(Watchdogs())
    start = np.array([2.0, 3.0, 0.0])
    assert mon.update(np.array([2.0, 3.0]), 0.0, start)[2] is None
    # A real 0.5 m move that odometry saw too: no jump.
    moved = start + [0.5, 0.0, 0.3]
    assert mon.update(np.array([2.5, 3.0]), 0.3, moved)[2] is None
    # The same pose change without odometry seeing it: a jump, and re-anchored on odometry.
    pos, heading, jump = mon.update(np.array([3.0, 3.0]), 0.6, moved)
    assert jump == pytest.approx((0.5, 0.3)) and pos == pytest.approx([2.5, 3.0]) and heading == pytest.approx(0.3)
    # The jumped source keeps its offset: corrected, and no second detection.
    pos, heading, jump = mon.update(np.array([3.1, 3.0]), 0.6, moved + [0.1, 0.0, 0.0])
    assert jump is None and pos == pytest.approx([2.6, 3.0]) and heading == pytest.approx(0.3)


def test_monitor_ignores_a_slow_drift(registry: Registry) -> None:
    h = loop_for(light([{"kind": "localization_drift", "rate": 0.05, "at": 1.0, "duration": 4.0}]), registry).run(0)
    assert "localization_jump" not in h.fallbacks and h.events  # drift is below the per-cycle threshold
