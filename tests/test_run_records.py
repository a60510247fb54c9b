"""What ``jppd run`` and ``jppd bench`` write per episode and in the summary (issue 20 items 7, 13)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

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


PLAZA = str(Path(__file__).resolve().parents[1] / "scenarios" / "plaza_crossing.yaml")
CROWD = ["--set", "participants.populations.1.count=30", "--set", "episode.time_limit=1.5"]


@pytest.mark.needs("casadi", "osqp")  # mpc_cv and cbf_qp
def test_participants_left_out_by_planner_and_filter_are_counted_recorded_and_flagged(tmp_path: Path, capsys) -> None:
    # issue 20 item 13: mpc_cv keeps 6 and cbf_qp 16 without a word; jppd's count reached no record
    out = tmp_path / "out"
    assert main(["run", PLAZA, "--planner", "mpc_cv", *CROWD, "--set", "stack.safety_filter.type=cbf_qp",
                 "--set", "stack.safety_filter.params.max_participants=4", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    (row,) = [json.loads(line) for line in (out / "episodes.jsonl").read_text().splitlines()]
    assert row["dropped_agents"]["planner"] > 0 and row["dropped_agents"]["safety_filter"] > 0
    assert 0 < row["dropped_agents_max"]["planner"] <= row["dropped_agents"]["planner"]
    summary = json.loads((out / "summary.json").read_text())
    assert summary["dropped_agents_episodes"] == 1 and summary["flagged_count"] == 1
    (flag,) = summary["flagged_episodes"]
    assert flag["episode"] == 0 and "planner dropped" in flag["why"][0] and "safety_filter dropped" in flag["why"][1]
    assert "warning: 1 of 1 episode(s) flagged (1 with dropped participants" in printed


@pytest.mark.needs("torch")
def test_jppd_dropped_count_reaches_the_record(tmp_path: Path) -> None:
    out = tmp_path / "out"
    assert main(["run", PLAZA, "--planner", "jppd", "--set", "participants.populations.1.count=30",
                 "--set", "episode.time_limit=0.3", "--out", str(out)]) == 0
    row = json.loads((out / "episodes.jsonl").read_text())
    assert row["dropped_agents"]["planner"] > 0


def test_a_planner_that_never_plans_is_flagged_not_a_plain_timeout() -> None:
    from jppd_core.errors import PlannerFailure
    from jppd_core.interfaces import Planner
    from jppd_core.loop import ClosedLoop, build_stack, component_context
    from jppd_core.registry import Registry
    from jppd_core.runner import episode_record
    from jppd_core.config import Scenario
    from jppd_core.summary import format_summary_table, summarize

    class BrokenPlanner(Planner):
        uses_predictions = False

        def _plan(self, observation, tracks, forecast):
            raise PlannerFailure("no plan")

    sc = Scenario.model_validate({"name": "empty", "family": "test", "world": {"size": [10, 6]},
                                  "robot": {"start": {"fixed": [1, 3]}, "goal": {"fixed": [9, 3]}},
                                  "episode": {"time_limit": 1.0}})
    stack = build_stack(sc, Registry.load(entry_points=False))
    stack.planner = BrokenPlanner(component_context(sc))
    h = ClosedLoop(sc, stack, compute_twin=False).run(0)
    record = episode_record(h, sc, 0, 0)
    assert record["timeout"] and record["planner_fallback_cycles"] == record["steps"] == 10
    summary = summarize([record])
    assert summary["planner_always_fell_back_episodes"] == 1
    assert summary["flagged_episodes"] == [{"family": "test", "seed": 0, "episode": 0, "episode_seed": 0,
                                            "why": ["the planner fell back on every one of its 10 cycles"]}]
    assert "where the planner fell back every cycle" in format_summary_table(summary)
