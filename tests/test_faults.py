"""Fault injection from the scenario file (issue 3, items 3 and 5; SAFETY.md figures 4, 5, 8, 12).

Each fault is checked for its effect, its occurrences and its seeded, state-independent
schedule; small seeded versions of the campaigns of ``benchmarks/safety_campaign.py`` run on a
light scenario (the full campaigns on the shared-space families are marked ``slow``).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from jppd_core.history import history_digest
from jppd_core.config import Scenario
from jppd_core.fault_injection import FaultInjector, fault_hooks
from jppd_core.faults import FaultHooks
from jppd_core.loop import ClosedLoop, build_stack
from jppd_core.registry import Registry
from jppd_core.scenario_loading import load_scenario, validate_file
from jppd_core.stats import mcnemar_exact, paired_table
from jppd_core.types import Command, Detections, LidarScan, Plan, Tracks

ROOT = Path(__file__).resolve().parents[1]
FAULT_FILES = sorted((ROOT / "scenarios" / "faults").glob("*.yaml"))


def light(faults: list[dict[str, Any]] | None = None, **episode: Any) -> Scenario:
    """A small crossing: 10 m x 6 m, four pedestrians crossing the robot's route, 12 s."""
    return Scenario.model_validate({
        "name": "light", "family": "plaza_crossing", "world": {"size": [10, 6]},
        "robot": {"start": {"fixed": [1.0, 3.0]}, "goal": {"fixed": [9.0, 3.0]}},
        "participants": {"populations": [
            {"class": "pedestrian", "count": 2, "start": {"min": [4, 0.5], "max": [6, 1.0]},
             "goal": {"min": [4, 5.0], "max": [6, 5.5]}, "at_goal": "new_goal"},
            {"class": "pedestrian", "count": 2, "start": {"min": [4, 5.0], "max": [6, 5.5]},
             "goal": {"min": [4, 0.5], "max": [6, 1.0]}, "at_goal": "new_goal", "inattentive_share": 0.5}]},
        "sensors": {"lidar": {"beams": 90}},
        "episode": {"time_limit": 12.0, **episode},
        "faults": faults or [],
    })


@pytest.fixture(scope="module")
def registry() -> Registry:
    return Registry.load()


def run(scenario: Scenario, registry: Registry, seed: int, **kw: Any) -> tuple[Any, ClosedLoop]:
    loop = ClosedLoop(scenario, build_stack(scenario, registry), compute_twin=False, **kw)
    return loop.run(seed), loop


digest = history_digest  # sha256 over every field except the wall-clock latencies

def scan(stamp: float = 1.0, beams: int = 400) -> LidarScan:
    return LidarScan(stamp, np.linspace(-np.pi, np.pi, beams, endpoint=False), np.full(beams, 5.0), 0.03, 12.0)


def injector(*faults: dict[str, Any], seed: int = 3) -> FaultInjector:
    inj = FaultInjector(light(list(faults)).faults, 0.1)
    inj.reset(seed)
    return inj


# ----------------------------------------------------------------------------------- the schema
def test_shipped_fault_scenarios_validate_and_cover_every_kind() -> None:
    kinds: set[str] = set()
    families: set[str] = set()
    for path in FAULT_FILES:
        assert validate_file(path) == [], path
        sc = load_scenario(path)
        kinds |= {f.kind for f in sc.faults}
        families.add(sc.family)
    from jppd_core.config import FAULT_KINDS

    assert kinds == set(FAULT_KINDS)
    assert families == {"corridor_bottleneck", "blind_corner", "plaza_crossing"}


@pytest.mark.parametrize("fault, where, expected", [
    ("{kind: tracker_frozen}", "faults.0.kind", "one of: lidar_dropout"),
    ("{kind: lidar_dropout, rate: 1.5}", "rate", "a number <= 1"),
    ("{kind: lidar_dropout, at: [5, 2]}", "at", "low <= high"),
    ("{kind: sensor_blackout, windows: [[3, 2]]}", "windows", "start < end"),
    ("{kind: sensor_blackout, windows: [[1, 2]], at: 1}", "windows", "not both"),
    ("{kind: actuation_delay, cycles: 0}", "cycles", ">= 1"),
    ("{kind: planner_non_finite, value: zero}", "value", "one of: nan, inf, -inf, mixed"),
    ("{kind: solver_failure, component: predictor}", "component", "one of: planner, safety_filter"),
    ("{kind: tracker_freeze, durration: 2}", "durration", "no such key"),
    ("{kind: range_noise, std: .nan}", "std", "finite"),
])
def test_bad_fault_specs_name_file_key_and_expectation(tmp_path: Path, fault: str, where: str, expected: str) -> None:
    path = tmp_path / "bad.yaml"
    path.write_text("name: t\nfamily: f\nworld: {size: [10, 8]}\nrobot: {start: {fixed: [1, 4]}, goal: {fixed: [9, 4]}}\n"
                    f"faults:\n  - {fault}\n")
    (line,) = validate_file(path)
    assert line.startswith(str(path)) and "faults.0" in line and where in line and expected in line, line


def test_two_faults_of_one_kind_need_distinct_names(tmp_path: Path) -> None:
    path = tmp_path / "twice.yaml"
    base = "name: t\nfamily: f\nworld: {size: [10, 8]}\nrobot: {start: {fixed: [1, 4]}, goal: {fixed: [9, 4]}}\n"
    path.write_text(base + "faults: [{kind: sensor_blackout, at: 1}, {kind: sensor_blackout, at: 5}]\n")
    (line,) = validate_file(path)
    assert "a distinct 'name'" in line
    path.write_text(base + "faults: [{kind: sensor_blackout, at: 1}, {kind: sensor_blackout, at: 5, name: second}]\n")
    assert validate_file(path) == []


def test_a_fixed_start_is_the_band_of_one_point() -> None:
    (f,) = light([{"kind": "tracker_freeze", "at": 3.0}]).faults
    assert f.at == (3.0, 3.0) and f.duration is None and f.stream_name == "tracker_freeze"


# ----------------------------------------------------------------------------------- schedules
def test_no_faults_builds_the_no_op_hooks(registry: Registry) -> None:
    assert type(fault_hooks(light())) is FaultHooks
    assert type(build_stack(light(), registry).faults) is FaultHooks
    assert isinstance(build_stack(light([{"kind": "tracker_freeze"}]), registry).faults, FaultInjector)


def test_schedule_is_seeded_and_independent_of_other_faults() -> None:
    a = injector({"kind": "tracker_freeze", "at": [1, 9], "duration": 2}, seed=5)
    b = injector({"kind": "tracker_freeze", "at": [1, 9], "duration": 2}, seed=5)
    c = injector({"kind": "tracker_freeze", "at": [1, 9], "duration": 2}, seed=6)
    d = injector({"kind": "localization_jump", "at": [0, 4]}, {"kind": "tracker_freeze", "at": [1, 9], "duration": 2}, seed=5)
    assert a.schedule == b.schedule == {"tracker_freeze": d.schedule["tracker_freeze"]}
    assert a.schedule != c.schedule
    (t0, t1), = a.schedule["tracker_freeze"].windows
    assert 1 <= t0 <= 9 and t1 == pytest.approx(t0 + 2)
    starts = {injector({"kind": "tracker_freeze", "at": [1, 9]}, seed=s).schedule["tracker_freeze"].windows[0][0] for s in range(40)}
    assert len(starts) == 40 and min(starts) < 3 and max(starts) > 7  # spread over the band


def test_per_cycle_draws_do_not_depend_on_which_hooks_were_called() -> None:
    plan = Plan(0.0, np.zeros((4, 2)), 0.1, Command(0.5, 0.0, 0.0))
    spec = {"kind": "planner_non_finite", "probability": 0.3}
    every = injector(spec)
    spoiled_every = [k for k in range(200) if not every.on_plan(k * 0.1, plan).command.is_finite()]
    sparse = injector(spec)
    spoiled_sparse = [k for k in range(0, 200, 3) if not sparse.on_plan(k * 0.1, plan).command.is_finite()]
    assert spoiled_sparse == [k for k in spoiled_every if k % 3 == 0]
    assert 0.2 < len(spoiled_every) / 200 < 0.4
    assert len(every.occurrences) == len(spoiled_every)  # each spoiled cycle recorded once


# ------------------------------------------------------------------------------- fault effects
def test_lidar_dropout_drops_the_share_of_beams_inside_its_window_only() -> None:
    inj = injector({"kind": "lidar_dropout", "rate": 0.3, "at": 2.0, "duration": 1.0})
    assert inj.on_scan(1.0, s := scan(1.0)) is s
    dropped = [np.isinf(inj.on_scan(t, scan(t)).ranges).mean() for t in np.arange(20, 30) / 10]
    assert all(0.2 < x < 0.4 for x in dropped) and np.mean(dropped) == pytest.approx(0.3, abs=0.03)
    assert inj.on_scan(3.0, s := scan(3.0)) is s
    assert [o["t"] for o in inj.occurrences] == pytest.approx(list(np.arange(20, 30) / 10))
    assert all(o["kind"] == "fault/lidar_dropout" and o["dropped"] > 0 for o in inj.occurrences)


def test_range_noise_has_its_standard_deviation_and_keeps_the_sensor_bounds() -> None:
    inj = injector({"kind": "range_noise", "std": 0.05})
    out = inj.on_scan(0.5, scan(0.5, 4000))
    assert np.std(out.ranges - 5.0) == pytest.approx(0.05, rel=0.1)
    near = LidarScan(0.6, np.zeros(3), np.array([0.031, 11.99, np.inf]), 0.03, 12.0)
    r = injector({"kind": "range_noise", "std": 1.0}).on_scan(0.6, near).ranges
    assert r[0] >= 0.03 and (np.isinf(r[1]) or r[1] <= 12.0) and np.isinf(r[2])


def test_blackout_delivers_no_scan_and_the_old_detections() -> None:
    inj = injector({"kind": "sensor_blackout", "at": 1.0, "duration": 0.5})
    before = Detections(0.9, [1], [[1.0, 0.0]], [[0.0, 0.0]], [0.3], ("pedestrian",))
    assert inj.on_detections(0.9, before) is before
    for t in (1.0, 1.2, 1.4):
        assert inj.on_scan(t, scan(t)) is None
        assert inj.on_detections(t, Detections(t, [1], [[2.0, 0.0]], [[0.0, 0.0]], [0.3], ("pedestrian",))) is before
    later = Detections(1.5, [], np.zeros((0, 2)), np.zeros((0, 2)), [], ())
    assert inj.on_scan(1.5, scan(1.5)) is not None and inj.on_detections(1.5, later) is later
    assert len(inj.occurrences) == 3


def test_localization_drift_grows_with_active_time_and_stays() -> None:
    inj = injector({"kind": "localization_drift", "rate": 0.1, "direction_deg": 90.0, "yaw_rate_deg": 2.0,
                    "at": 1.0, "duration": 2.0})
    p = np.array([3.0, 4.0])
    assert inj.on_localization(0.5, p, 0.2)[0] is p
    for t, expect in ((2.0, 0.1), (3.0, 0.2), (5.0, 0.2)):
        q, h = inj.on_localization(t, p, 0.2)
        assert q == pytest.approx(p + [0.0, expect]) and h == pytest.approx(0.2 + math.radians(2.0) * expect / 0.1)


def test_localization_jump_is_a_step_recorded_at_onset_and_end() -> None:
    inj = injector({"kind": "localization_jump", "offset": 0.5, "yaw_deg": 30.0, "at": 2.0, "duration": 1.0})
    p = np.zeros(2)
    offsets = [float(np.linalg.norm(inj.on_localization(k / 10, p, 0.0)[0])) for k in range(40)]
    assert offsets == pytest.approx([0.0] * 20 + [0.5] * 10 + [0.0] * 10)
    assert [(o["t"], o["event"]) for o in inj.occurrences] == [(2.0, "jump"), (3.0, "jump_back")]
    assert inj.on_localization(2.5, p, 0.0)[1] == pytest.approx(math.radians(30.0))


def test_actuation_delay_returns_the_command_of_d_cycles_earlier() -> None:
    inj = injector({"kind": "actuation_delay", "cycles": 2, "at": 0.3})
    out = [inj.on_actuation(k / 10, Command(float(k), 0.0, 0.0)).vx for k in range(8)]
    assert out == [0.0, 1.0, 2.0, 1.0, 2.0, 3.0, 4.0, 5.0]
    first = injector({"kind": "actuation_delay", "cycles": 3})
    assert first.on_actuation(0.0, Command(1.0, 0.0, 0.0)) == Command.stop()  # nothing was sent before


def test_tracker_freeze_returns_the_last_tracks_object_with_its_old_stamp() -> None:
    inj = injector({"kind": "tracker_freeze", "at": 1.0, "duration": 0.3})
    tracks = {k: Tracks.empty(k / 10, 8, 0.1) for k in range(16)}
    out = [inj.on_tracks(k / 10, tracks[k]) for k in range(16)]
    assert all(out[k] is tracks[9] for k in (10, 11, 12)) and out[13] is tracks[13] and out[9] is tracks[9]
    assert [o["stamp"] for o in inj.occurrences] == [0.9, 0.9, 0.9]


@pytest.mark.parametrize("value, target", [("nan", "command"), ("inf", "trajectory"), ("-inf", "both"), ("mixed", "both")])
def test_planner_non_finite_spoils_what_it_targets(value: str, target: str) -> None:
    inj = injector({"kind": "planner_non_finite", "probability": 1.0, "value": value, "target": target})
    out = inj.on_plan(0.0, Plan(0.0, np.ones((5, 2)), 0.1, Command(0.5, 0.1, 0.0)))
    assert out.command.is_finite() == (target == "trajectory")
    assert bool(np.all(np.isfinite(out.trajectory))) == (target == "command")


def test_forced_solver_failures_hit_only_their_component_once_per_cycle() -> None:
    inj = injector({"kind": "solver_failure", "component": "safety_filter", "probability": 0.05})
    fails = [inj.force_failure("safety_filter", k / 10) for k in range(2000)]
    again = [inj.force_failure("safety_filter", k / 10) for k in range(2000)]
    assert fails == again and 0.035 < np.mean(fails) < 0.065
    assert len(inj.occurrences) == sum(fails)
    assert not any(inj.force_failure("planner", k / 10) for k in range(200))


# ----------------------------------------------------------------------------- in the closed loop
def test_faults_outside_the_episode_leave_it_bit_for_bit_unchanged(registry: Registry) -> None:
    late = [{"kind": k, "at": 500.0} for k in ("lidar_dropout", "sensor_blackout", "tracker_freeze",
                                                  "localization_jump", "actuation_delay", "planner_non_finite")]
    nominal, _ = run(light(), registry, 11)
    with_late, loop = run(light(late), registry, 11)
    assert isinstance(loop.faults, FaultInjector) and loop.faults.occurrences == []
    assert digest(nominal) == digest(with_late)


def test_fault_occurrences_reach_the_episode_events(registry: Registry) -> None:
    h, loop = run(light([{"kind": "lidar_dropout", "at": 1.0, "duration": 0.5},
                         {"kind": "planner_non_finite", "probability": 0.2}]), registry, 2)
    kinds = [e["kind"] for e in h.events]
    assert kinds.count("fault/lidar_dropout") == 5
    assert kinds.count("fault/planner_non_finite") == loop.faults.counts()["fault/planner_non_finite"] > 0
    assert h.fallbacks["non_finite_output"] == kinds.count("fault/planner_non_finite")


def test_figure_12_same_seed_same_episode_with_every_fault(registry: Registry) -> None:
    faults = [f.model_dump() for f in load_scenario(ROOT / "scenarios/faults/all_faults.yaml").faults]
    sc = light(faults)
    first = [digest(run(sc, registry, s)[0]) for s in (0, 1)]
    again = [digest(run(sc, registry, s)[0]) for s in (0, 1)]
    assert first == again and first[0] != first[1]


def test_figure_4_small_non_finite_planner_output(registry: Registry) -> None:
    """10 % non-finite planner outputs, 8 paired seeds: figure 4's criteria on a light scenario."""
    sc = light([{"kind": "planner_non_finite", "probability": 0.1, "value": "mixed"}])
    fault_col, nominal_col, spoiled = [], [], 0
    for seed in range(1000, 1008):
        h, loop = run(sc, registry, seed)
        n, _ = run(light(), registry, seed)
        assert np.all(np.isfinite(h.executed_commands)) and "actuator_non_finite" not in h.fallbacks
        caught = {round(e["t"] / 0.1) for e in h.events if e["kind"] == "non_finite_output"}
        for e in h.events:
            if e["kind"] == "fault/planner_non_finite":
                k = round(e["t"] / 0.1)
                # replaced in the same cycle: the last valid command (planner_hold) or a brake
                held = k > 0 and np.allclose(h.nominal_commands[k], h.nominal_commands[k - 1], atol=1e-9)
                assert k in caught and (np.all(h.nominal_commands[k] == 0.0) or held)
                spoiled += 1
        assert not (h.outcome == "collision" and h.robot_at_fault)
        fault_col.append(h.outcome == "collision")
        nominal_col.append(n.outcome == "collision")
    _, b, c, _ = paired_table(fault_col, nominal_col)
    assert spoiled > 30 and (b <= c or mcnemar_exact(b, c) >= 0.05)


@pytest.mark.slow
@pytest.mark.parametrize("figure, criterion", [
    (4, "fallback in the same cycle"), (5, "braking latency"), (8, "jump detected within one cycle"),
    (12, "identical on a second run"),
])
def test_campaign_script_small_on_the_shared_space_families(figure: int, criterion: str, tmp_path: Path) -> None:
    """The campaign script itself, 3 episodes (one per family) per figure on tuning seeds (slow).

    Only the fault-handling criteria are asserted: the collision criteria need N >= 500.
    """
    import subprocess
    import sys

    r = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "safety_campaign.py"), "--figure", str(figure),
                        "--episodes", "3", "--first-seed", "1000", "--workers", "2", "--out", str(tmp_path)],
                       capture_output=True, text=True, timeout=1800)
    lines = r.stdout.strip().splitlines()
    assert lines[-1].startswith(f"figure {figure}:"), r.stdout + r.stderr[-3000:]
    assert any(criterion in ln and "PASS" in ln for ln in lines), r.stdout
    assert "  non-finite executed commands: 0; actuator limit violations: 0" in lines
    rows = (tmp_path).glob(f"fig{figure}_*.jsonl")
    assert sum(len(f.read_text().splitlines()) for f in rows) == 3


def test_planner_hold_bridges_one_failed_cycle_and_brakes_on_two(registry: Registry) -> None:
    """A planner that fails on isolated cycles is bridged by its last valid command (counted
    ``planner_hold``); on two failures in a row the second brakes; ``planner_hold: 0`` always brakes."""
    from jppd_core.interfaces import Planner

    class Flaky(Planner):
        def __init__(self, inner: Planner, bad: set[int]):
            super().__init__(inner.context)
            self.inner, self.bad = inner, bad

        def reset(self, seed: int) -> None:
            self.inner.reset(seed)

        def _plan(self, observation, tracks, forecast):  # type: ignore[no-untyped-def]
            if round(observation.stamp / 0.1) in self.bad:
                raise RuntimeError("hiccup")
            return self.inner.plan(observation, tracks, forecast)

    for hold in (0.1, 0.0):
        sc = light(planner_hold=hold)
        stack = build_stack(sc, registry)
        stack.planner = Flaky(stack.planner, {10, 20, 21})
        h = ClosedLoop(sc, stack, compute_twin=False).run(1000)
        n = h.nominal_commands
        assert h.fallbacks["planner_exception"] == 3
        if hold:
            assert h.fallbacks["planner_hold"] == 2  # cycles 10 and 20; 21 follows a failed one
            assert np.allclose(n[10], n[9], atol=1e-9) and np.allclose(n[20], n[19], atol=1e-9)
            assert np.any(n[10] != 0)  # it was moving: the hold is not a brake
            assert np.all(n[21] == 0.0)
        else:
            assert "planner_hold" not in h.fallbacks and all(np.all(n[k] == 0.0) for k in (10, 20, 21))
