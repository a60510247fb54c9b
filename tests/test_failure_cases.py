"""Failure-case families (scenarios/failure) and their classifier (benchmarks/failure_cases.py)."""

from __future__ import annotations

import copy
import gzip
import importlib.util
import json
from pathlib import Path

import numpy as np
import pytest

from jppd_core.config import Scenario
from jppd_core.failure_context import failure_context, reversal_before
from jppd_core.history import history_digest
from jppd_core.loop import ClosedLoop, build_stack
from jppd_core.registry import Registry
from jppd_core.runner import episode_record
from jppd_core.scenario_loading import load_scenario, validate_file

ROOT = Path(__file__).resolve().parents[1]
FAMILIES = ("dense_crowd", "lidar_occlusion", "sudden_reversal", "narrow_two_way", "box_obstacles")


def _classifier():
    spec = importlib.util.spec_from_file_location("failure_cases", ROOT / "benchmarks" / "failure_cases.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture(scope="module")
def registry() -> Registry:
    return Registry.load()


@pytest.mark.parametrize("family", FAMILIES)
def test_failure_family_validates_and_replays(family: str, registry: Registry) -> None:
    path = ROOT / "scenarios" / "failure" / f"{family}.yaml"
    assert validate_file(path) == []
    sc = load_scenario(path, overrides=["episode.time_limit=1.5"])
    loop = ClosedLoop(sc, build_stack(sc, registry))
    a, b = loop.run(1000), loop.run(1000)  # a tuning seed, twice on the same stack
    assert history_digest(a) == history_digest(b)
    assert a.outcome in ("collision", "timeout")  # 1.5 s is too short to arrive
    assert episode_record(a, sc, 5, 0)["failure_context"]["outcome"] == a.outcome


def test_suite_lists_every_family_and_the_shared_space_methods() -> None:
    from jppd_core.suite import load_suite

    suite = load_suite(ROOT / "scenarios" / "suites" / "failure_cases.yaml")
    assert [f.label for f in suite.families] == list(FAMILIES)
    assert suite.spec.episodes == 100
    assert suite.spec.method_names == ["orca", "mpc_cv", "blade_separate", "blade_separate+cbf_qp", "jppd_uni",
                                       "jppd_fixedrep", "jppd", "jppd+cbf_qp"]  # the shared-space table's


def _box_scenario(start_y: float) -> Scenario:
    """The robot drives straight east into a box at x 4 - 5, y 2 - 4 (face at y 3, corner at y 4.15)."""
    return Scenario.model_validate({
        "name": "box", "family": "test", "world": {"size": [10, 6], "props": [
            {"shape": "box", "min": [4.0, 2.0], "max": [5.0, 4.0]}]},
        "robot": {"start": {"fixed": [1.0, start_y]}, "goal": {"fixed": [9.0, start_y]},
                  "min_start_goal_distance": 1.0},
        "stack": {"planner": {"type": "straight"}}})


@pytest.mark.parametrize("start_y,corner", [(3.0, False), (4.15, True)])
def test_box_contact_is_a_face_or_a_corner(start_y: float, corner: bool, registry: Registry) -> None:
    sc = _box_scenario(start_y)
    h = ClosedLoop(sc, build_stack(sc, registry)).run(1000)
    assert h.outcome == "collision" and h.collision_with == "static"
    ctx = failure_context(h, sc.world.props)
    assert ctx["static"] == {"shape": "box", "prop": 0, "corner": corner}
    assert ctx["participant"] is None


def test_reversal_is_a_sharp_turn_within_the_window() -> None:
    t = np.arange(11) * 0.1
    vx = np.array([1.0] * 6 + [-1.0] * 5)  # turns round between 0.5 s and 0.6 s
    vel = np.stack([vx, np.zeros(11)], axis=1)
    assert reversal_before(t, vel, np.ones(11, bool)) == pytest.approx(0.4)
    slow = np.stack([np.linspace(1.0, -1.0, 11), np.zeros(11)], axis=1)  # 1 s through zero
    assert reversal_before(t, slow, np.ones(11, bool)) is None
    assert reversal_before(t, vel, np.zeros(11, bool)) is None


BASE = {"method": "jppd", "family": "dense_crowd", "success": False, "collision": True, "timeout": False,
        "duration_s": 12.0, "blockage_s": 1.0,
        "failure_context": {"outcome": "collision", "participant": 3, "relative_heading_deg": 90.0,
                            "visible_s": 5.0, "first_visible_s": 8.0, "lost_s": None,
                            "clearance_rank": [1, 2, 3, 4, 5, 6, 7], "reversal_s": None, "static": None}}


def _rec(method: str = "jppd", **ctx) -> dict:
    r = copy.deepcopy(BASE)
    r["method"] = method
    r["failure_context"].update(ctx)
    return r


@pytest.mark.parametrize("record,cause", [
    (_rec(reversal_s=0.8), "reversal"),
    (_rec(reversal_s=3.5), "participant_other"),  # turned too long ago to blame the horizon
    (_rec(clearance_rank=[1, 3, 13, 14, None, None, None]), "outside_slots"),  # rank 13 > 12 slots
    (_rec(clearance_rank=[1, 2, 3, 4, 5, 6, 20]), "participant_other"),  # dropped 3 s ago: outside the window
    (_rec("orca", clearance_rank=[1, 3, 13, 14, None, None, None]), "participant_other"),  # orca has no slots
    (_rec("mpc_cv+cbf_qp", clearance_rank=[1, 7, 2, 2, 2, 2, 2]), "outside_slots"),  # 6 slots
    (_rec(first_visible_s=0.4, visible_s=0.4), "late_detection"),
    (_rec(first_visible_s=None, visible_s=0.0), "late_detection"),
    (_rec(lost_s=0.3, visible_s=0.0), "track_loss"),
    (_rec(visible_s=0.5), "track_loss"),  # seen 8 s ago, back in sight 0.5 s before contact
    (_rec(relative_heading_deg=170.0), "head_on"),
    (_rec(participant=None, static={"shape": "box", "prop": 2, "corner": True}), "box_corner"),
    (_rec(participant=None, static={"shape": "polygon", "prop": 1, "corner": False}), "box_face"),
    (_rec(participant=None, static={"shape": "disc", "prop": 0, "corner": False}), "round_prop"),
    (_rec(participant=None, static={"shape": "wall", "prop": None, "corner": None}), "wall"),
])
def test_classifier_causes(record: dict, cause: str) -> None:
    assert _classifier().classify(record) == cause


def test_classifier_timeouts_and_table(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    fc = _classifier()
    stuck = dict(_rec(), collision=False, timeout=True, blockage_s=40.0, duration_s=60.0)
    moving = dict(stuck, blockage_s=5.0)
    ok = dict(_rec(), success=True, collision=False, failure_context=None)
    assert fc.classify(stuck) == "deadlock" and fc.classify(moving) == "timeout_moving" and fc.classify(ok) is None
    path = tmp_path / "episodes.jsonl.gz"
    with gzip.open(path, "wt", encoding="utf-8") as f:
        for r in (stuck, moving, ok, _rec(reversal_s=0.5), dict(ok, method="orca")):
            f.write(json.dumps(r) + "\n")
    assert fc.main([str(path)]) == 0
    out = capsys.readouterr().out
    assert "| dense_crowd | jppd | 4 | 3 (1 / 2) | reversal 1, deadlock 1, timeout_moving 1 | reversal |" in out
    assert "| dense_crowd | orca | 1 | 0 (0 / 0) (95 % upper bound 100 %) | - | - |" in out


def test_classifier_bad_input_exits_2_one_line_each(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    fc = _classifier()
    old = dict(_rec())
    del old["failure_context"]
    path = tmp_path / "episodes.jsonl"
    path.write_text("{not json\n" + json.dumps({"method": "orca"}) + "\n" + json.dumps(old) + "\n")
    assert fc.main([str(path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 3
    assert "invalid JSON" in err[0] and "without family" in err[1] and "without failure_context" in err[2]
    assert fc.main([str(tmp_path / "missing")]) == 2
    assert len(capsys.readouterr().err.strip().splitlines()) == 1
