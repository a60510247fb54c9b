"""What ``jppd run`` and ``jppd bench`` write per episode and in the summary (issue 20 items 7, 13)."""

from __future__ import annotations

import json
from pathlib import Path

from jppd_core.cli import main

POST = """\
name: post
family: post
world:
  size: [10, 6]
  props:
    - {shape: disc, center: [5.0, 3.0], radius: 0.3}
robot:
  start: {fixed: [1, 3]}
  goal: {fixed: [9, 3]}
episode: {time_limit: 12}
"""


def _post(tmp_path: Path) -> Path:
    path = tmp_path / "post.yaml"
    path.write_text(POST)
    return path


def test_run_records_what_the_at_fault_verdict_was_decided_on(tmp_path: Path) -> None:
    # issue 20 item 7: robot_at_fault was in the record, collision_with and the speed behind it were not
    out = tmp_path / "out"
    assert main(["run", str(_post(tmp_path)), "--planner", "straight", "--out", str(out)]) == 0
    (row,) = [json.loads(line) for line in (out / "episodes.jsonl").read_text().splitlines()]
    assert row["collision"] is True and row["collision_with"] == "static"
    assert row["collision_toward_speed"] > row["at_fault_speed"] == 0.1
    assert row["robot_at_fault"] is (row["collision_toward_speed"] > row["at_fault_speed"])


def test_bench_records_what_the_at_fault_verdict_was_decided_on(tmp_path: Path) -> None:
    _post(tmp_path)
    suite = tmp_path / "s.yaml"
    suite.write_text("name: s\nseeds: [0]\nepisodes: 1\nmethods: [straight]\nfamilies:\n  - scenario: post.yaml\n")
    out = tmp_path / "out"
    assert main(["bench", str(suite), "--out", str(out), "--no-figures", "--n-boot", "10"]) == 0
    (row,) = [json.loads(line) for line in (out / "episodes.jsonl").read_text().splitlines()]
    assert row["method"] == "straight" and row["collision_with"] == "static"
    assert row["collision_toward_speed"] > row["at_fault_speed"]
