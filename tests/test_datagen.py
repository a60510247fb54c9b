"""Training-data generation: the privileged expert, the npz format, the resumable campaign, the CLI."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from jppd_core.cli import main as jppd_main
from jppd_core.loop import ClosedLoop, Stack, build_stack, component_context
from jppd_core.registry import default_registry
from jppd_core.scenario_loading import load_scenario
from jppd_core.sim import simulator_fingerprint
from jppd_core.sim.world import World
from jppd_joint.datagen.expert import PrivilegedExpert
from jppd_joint.datagen.generate import MIN_SEED, generate, plan_episode, read_manifest
from jppd_joint.datagen.recording import SCHEMA, load_episode

HEAD_ON = """
name: head_on
family: head_on
world: {size: [12, 4]}
robot:
  radius: 0.2
  max_speed: 1.0
  start: {fixed: [1.0, 2.0]}
  goal: {fixed: [11.0, 2.0]}
  min_start_goal_distance: 5.0
  keep_clear_radius: 0.5
participants:
  populations:
    - {name: walker, class: pedestrian, count: 1, speed: [1.0, 1.0], radius: [0.25, 0.25],
       start: {min: [9.0, 1.95], max: [9.1, 2.05]}, goal: {min: [0.5, 1.95], max: [0.6, 2.05]},
       inattentive_share: 1.0, at_goal: leave, motion_model: orca}
stack:
  tracker: {type: ground_truth}
  predictor: {type: constant_velocity}
  planner: {type: straight}
  guidance: {type: none}
  safety_filter: {type: passthrough}
episode: {time_limit: 16.0}
"""


def _run(scenario, planner: str, seed: int):
    stack = build_stack(scenario, default_registry())
    if planner == "expert":
        stack = Stack(stack.tracker, stack.predictor, PrivilegedExpert(component_context(scenario)),
                      stack.guidance, stack.safety_filter, "privileged_expert", stack.tracker_name, stack.faults)
    loop = ClosedLoop(scenario, stack, compute_twin=False, keep_predictions=False)
    if planner == "expert":
        stack.planner.attach(loop)
    return loop.run(seed)


def test_expert_avoids_an_inattentive_head_on_walker_that_straight_hits(tmp_path: Path) -> None:
    path = tmp_path / "head_on.yaml"
    path.write_text(HEAD_ON)
    scenario = load_scenario(path)
    straight = _run(scenario, "straight", 1000)
    expert = _run(scenario, "expert", 1000)
    assert straight.outcome == "collision"
    assert expert.outcome == "success"
    assert float(np.min(expert.min_clearance_per_cycle)) > 0.1


def test_expert_without_attach_fails_as_a_planner_failure(tmp_path: Path) -> None:
    path = tmp_path / "head_on.yaml"
    path.write_text(HEAD_ON)
    scenario = load_scenario(path)
    stack = build_stack(scenario, default_registry())
    stack = Stack(stack.tracker, stack.predictor, PrivilegedExpert(component_context(scenario)),
                  stack.guidance, stack.safety_filter, "privileged_expert", stack.tracker_name, stack.faults)
    h = ClosedLoop(scenario, stack, compute_twin=False).run(1000)
    assert h.fallbacks.get("planner_failure", 0) == h.steps  # brakes every cycle, never moves
    assert not np.any(h.nominal_commands)  # the declared fallback: stop


def test_plans_are_deterministic_and_use_training_seeds_only() -> None:
    plans = [plan_episode(i, MIN_SEED) for i in range(40)]
    assert [p.episode_seed for p in plans] == list(range(1000, 1040))
    assert plans[7] == plan_episode(7, MIN_SEED)
    assert {p.family for p in plans} == {"corridor_bottleneck", "blind_corner", "plaza_crossing", "random_dynamic",
                                         "gap_corridor"}
    assert {p.expert for p in plans} <= {"teacher", "orca", "mpc_cv"} and "teacher" in {p.expert for p in plans}
    gaps = [p for p in plans if p.family == "gap_corridor"]
    assert len({json.dumps(p.overrides["world.props"]) + json.dumps(p.overrides["world.walls"]) for p in gaps}) == len(gaps)
    assert not all(p.holonomic for p in plans)
    for p in plans:
        if p.family == "random_dynamic":
            assert 2 <= p.overrides["participants.scripted.count"] <= 16
        sc = load_scenario(p.scenario_file, p.override_items())  # every drawn override is valid
        if p.family == "gap_corridor":  # a new layout, and the robot alone can always get through
            assert sc.name == "gap_corridor" and list(sc.world.size) == p.overrides["world.size"]
            world = World(sc, p.episode_seed)
            world.reset()
            assert math.isfinite(world.shortest_path_m)


CAP = 4.0  # [s] short episodes: the campaign's machinery, not its length, is under test


def test_generate_resume_and_torn_manifest(tmp_path: Path) -> None:
    out = tmp_path / "data"
    assert generate(out, 3, workers=1, progress=False, time_limit_cap=CAP) == {
        "planned": 3, "skipped": 0, "written": 3, "failed": 0}
    records = read_manifest(out / "manifest.jsonl")
    assert sorted(records) == [0, 1, 2]
    for rec in records.values():
        assert rec["episode_seed"] >= MIN_SEED
        assert set(rec) >= {"index", "file", "scenario", "family", "episode_seed", "expert", "holonomic",
                            "outcome", "steps", "participants", "overrides", "wall_s", "simulator"}
        assert rec["simulator"] == simulator_fingerprint()
        data = load_episode(out / rec["file"])
        assert set(data) == set(SCHEMA)
        t1, n = data["times"].shape[0], data["part_radii"].shape[0]
        assert t1 == rec["steps"] + 1 and n == rec["participants"]
        assert data["part_pos"].shape == (t1, n, 2) and data["part_visible"].shape == (t1, n)
        assert data["static_segments"].ndim == 3 and data["static_segments"].shape[1:] == (2, 2)
        assert np.all(data["part_visible"] <= data["part_active"])  # only active ones are detected
        assert np.allclose(np.diff(data["times"]), data["control_period"])
        assert bool(data["holonomic"]) == rec["holonomic"]
    # A rerun skips everything; a deleted file comes back byte-identical (same seed, same episode).
    first = (out / "episodes" / "000001.npz").read_bytes()
    assert generate(out, 3, workers=1, progress=False, time_limit_cap=CAP)["written"] == 0
    (out / "episodes" / "000001.npz").unlink()
    assert generate(out, 3, workers=1, progress=False, time_limit_cap=CAP) == {
        "planned": 3, "skipped": 2, "written": 1, "failed": 0}
    assert (out / "episodes" / "000001.npz").read_bytes() == first
    # A crash mid-append leaves a torn last line: it is ignored, and the next record still parses.
    manifest = out / "manifest.jsonl"
    lines = [ln for ln in manifest.read_text().splitlines() if json.loads(ln)["index"] != 2]
    manifest.write_text("\n".join(lines) + '\n{"index": 2, "fi')
    assert sorted(read_manifest(manifest)) == [0, 1]
    assert generate(out, 3, workers=1, progress=False, time_limit_cap=CAP)["written"] == 1
    assert sorted(read_manifest(manifest)) == [0, 1, 2]


def test_a_failing_episode_is_counted_and_retried_on_rerun(tmp_path: Path, monkeypatch) -> None:
    from jppd_joint.datagen import generate as gen

    real = gen.run_episode

    def flaky(plan, out):
        if plan.index == 0:
            raise RuntimeError("boom")
        return real(plan, out)

    monkeypatch.setattr(gen, "run_episode", flaky)
    out = tmp_path / "data"
    assert gen.generate(out, 2, workers=1, progress=False, time_limit_cap=CAP) == {
        "planned": 2, "skipped": 0, "written": 1, "failed": 1}
    assert sorted(read_manifest(out / "manifest.jsonl")) == [1]
    monkeypatch.setattr(gen, "run_episode", real)
    assert gen.generate(out, 2, workers=1, progress=False, time_limit_cap=CAP)["written"] == 1
    assert sorted(read_manifest(out / "manifest.jsonl")) == [0, 1]


def test_load_episode_names_file_and_key_of_a_malformed_file(tmp_path: Path) -> None:
    bad = tmp_path / "bad.npz"
    np.savez(bad, times=np.zeros(3))
    with pytest.raises(ValueError, match=r"bad\.npz: control_period: missing"):
        load_episode(bad)
    arrays = {k: np.zeros([2 if isinstance(s, str) else s for s in shape], dtype=d) for k, (d, shape) in SCHEMA.items()}
    arrays["part_vel"] = np.zeros((2, 3, 2), np.float32)  # N = 2 elsewhere
    np.savez(bad, **arrays)
    with pytest.raises(ValueError, match=r"bad\.npz: part_vel: shape"):
        load_episode(bad)


@pytest.mark.parametrize("extra", [
    ["--episodes", "0"],
    ["--seed-base", "5"],
    ["--workers", "0"],
    ["--bogus"],
])
def test_bad_arguments_exit_2(tmp_path: Path, extra: list[str], capsys) -> None:
    assert jppd_main(["data", "generate", "--out", str(tmp_path / "d"), *extra]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err and all(line for line in err)
    assert not (tmp_path / "d" / "manifest.jsonl").exists()


def test_out_that_is_a_file_exits_2(tmp_path: Path, capsys) -> None:
    f = tmp_path / "file"
    f.write_text("x")
    assert jppd_main(["data", "generate", "--out", str(f), "--episodes", "1"]) == 2
    assert "--out" in capsys.readouterr().err
