"""Geometry the schema accepts but no episode can use is refused (issue 20 items 8 and 12)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from jppd_core.cli import main

ROOT = Path(__file__).resolve().parents[1]
BASE = """\
name: geo
family: geo
world:
  size: [10, 6]
  walls: WALLS
  props:
    - {shape: disc, center: [5.0, 3.0], radius: 0.5}
    - {shape: box, min: [2.0, 0.5], max: [3.0, 1.5]}
robot:
  start: START
  goal: GOAL
participants:
  populations:
    - {name: walkers, class: pedestrian, count: 2, behaviour: crossing, start: SPAWN, goal: {min: [4, 4], max: [6, 5.5]}}
"""
OK = {"WALLS": "[]", "START": "{fixed: [1, 3]}", "GOAL": "{fixed: [9, 3]}",
      "SPAWN": "{min: [4, 0.5], max: [6, 1.5]}"}


def _file(tmp_path: Path, **changes: str) -> Path:
    text = BASE
    for key, value in {**OK, **changes}.items():
        text = text.replace(key, value)
    path = tmp_path / "geo.yaml"
    path.write_text(text)
    return path


def _refused(tmp_path: Path, capsys, **changes: str) -> str:
    path = _file(tmp_path, **changes)
    assert main(["validate", str(path)]) == 2
    (line,) = capsys.readouterr().err.strip().splitlines()  # one line, no traceback
    assert line.startswith(f"{path}: ")
    return line[len(f"{path}: "):]


def test_the_base_file_is_valid(tmp_path: Path, capsys) -> None:
    assert main(["validate", str(_file(tmp_path))]) == 0


@pytest.mark.parametrize("changes, where, found, expected", [
    # item 8: goals and starts no episode can reach
    ({"GOAL": "{fixed: [5.2, 3]}"}, "robot.goal.fixed", "(5.2, 3) inside or against world.props.0 (line 11)",
     "a place where the robot's disc (radius 0.2 m) fits"),
    ({"START": "{fixed: [2.5, 1.0]}"}, "robot.start.fixed", "(2.5, 1) inside or against world.props.1",
     "a place where the robot's disc"),
    ({"GOAL": "{fixed: [12, 3]}"}, "robot.goal.fixed", "a point reaching (12, 3), outside the world [0, 10] x [0, 6] m",
     "a point inside the world"),
    ({"GOAL": "{rect: {min: [4.6, 2.6], max: [5.4, 3.4]}}"}, "robot.goal.rect",
     "a rectangle where the robot fits nowhere", "a rectangle with a place where the robot's disc"),
    ({"WALLS": "[[[7, 0], [7, 6]]]"}, "robot.goal", "no path from robot.start for the robot's disc",
     "a goal the robot can reach from its start"),
    ({"WALLS": "[[[7, 0], [7, 6]]]", "GOAL": "{rect: {min: [6, 2], max: [8, 4]}}"}, "robot.goal.rect",
     "a rectangle split by a wall or prop: the part around", "a rectangle every free point of which joins robot.start"),
    # item 12: geometry outside the world
    ({"WALLS": "[]\n  boundary_walls: true"}, None, None, None),
    ({"SPAWN": "{min: [4, -1e9], max: [6, 1.5]}"}, "participants.populations.0.start",
     "a rectangle reaching (4, -1e+09), outside the world", "a rectangle wholly inside the world [0, 10] x [0, 6] m"),
], ids=["goal-in-disc", "start-in-box", "goal-outside", "goal-rect-covered", "walled-off", "goal-straddles-wall",
        "valid", "spawn-far-away"])
def test_unusable_geometry_is_one_line_naming_key_and_expectation(tmp_path, capsys, changes, where, found, expected) -> None:
    if where is None:
        assert main(["validate", str(_file(tmp_path, **changes))]) == 0
        return
    line = _refused(tmp_path, capsys, **changes)
    assert line.startswith(f"{where}: found ") and found in line and f"; expected {expected}" in line


def test_a_prop_outside_the_arena(tmp_path: Path, capsys) -> None:
    path = _file(tmp_path)
    path.write_text(path.read_text().replace("min: [2.0, 0.5]", "min: [-1.0, 0.5]"))
    assert main(["validate", str(path)]) == 2
    (line,) = capsys.readouterr().err.strip().splitlines()
    assert line == (f"{path}: world.props.1: found a prop reaching (-1, 0.5), outside the world [0, 10] x [0, 6] m "
                    f"(line 8); expected a prop wholly inside the world [0, 10] x [0, 6] m")


def test_run_refuses_it_too_before_any_episode(tmp_path: Path, capsys) -> None:
    path = _file(tmp_path, GOAL="{fixed: [5.2, 3]}")
    assert main(["run", str(path), "--planner", "straight", "--out", str(tmp_path / "out")]) == 2
    assert "robot.goal.fixed: found (5.2, 3) inside or against world.props.0" in capsys.readouterr().err
    assert not (tmp_path / "out" / "episodes.jsonl").exists()


def test_validate_takes_set_as_documented(tmp_path: Path) -> None:
    # docs/scenario_schema.md: jppd validate --set KEY=VALUE FILE; the command line refused --set
    path = _file(tmp_path)
    ok = subprocess.run([sys.executable, "-m", "jppd_core.cli", "validate", "--set", "robot.max_speed=1.2", str(path)],
                        capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert ok.returncode == 0 and ok.stdout.strip() == f"{path}: ok", ok.stderr
    bad = subprocess.run([sys.executable, "-m", "jppd_core.cli", "validate", str(path), "--set", "robot.goal={fixed: [12, 3]}"],
                         capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert bad.returncode == 2 and "Traceback" not in bad.stderr
    (line,) = bad.stderr.strip().splitlines()
    assert line.startswith(f"{path}: robot.goal.fixed: found a point reaching (12, 3), outside the world")
    assert "(from --set robot.goal={fixed: [12, 3]})" in line
