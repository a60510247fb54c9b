"""The README's first command (issue 23, item 6): CBF-filtered JPPD with the kalman tracker on the
plaza writes the summary, the picture, the ``.rrd`` recording and the MCAP log.

The command is read from README.md (its first ``bash`` block, after ``scripts/setup.sh``) and run
in process on a 1 s episode (``--set episode.time_limit=1`` after the README's own): the pieces are
the README's, only shorter. No assertion on elapsed time (the README states the measured figure).
"""

from __future__ import annotations

import importlib.util
import json
import re
import shlex
from pathlib import Path

import pytest
import yaml

from jppd_core import cli

ROOT = Path(__file__).resolve().parents[1]


def first_command() -> list[str]:
    """The ``jppd`` arguments of the README's first command."""
    block = re.search(r"```bash\n(.*?)```", (ROOT / "README.md").read_text(), re.S).group(1)
    line = " ".join(block.replace("\\\n", " ").split())
    setup, sep, command = line.partition(" && .venv/bin/jppd ")
    assert setup == "bash scripts/setup.sh first" and sep, line
    return shlex.split(command)


def with_out(argv: list[str], out: Path) -> list[str]:
    """``argv`` writing into ``out`` instead of the README's folder."""
    i = argv.index("--out")
    return [*argv[:i + 1], str(out), *argv[i + 2:]]


def test_first_command_runs_the_product_stack() -> None:
    argv = first_command()
    assert argv[:2] == ["run", "scenarios/plaza_crossing.yaml"]
    assert {"--plot", "--record", "--mcap", "--out"} <= set(argv)
    assert argv[argv.index("--planner") + 1] == "jppd"
    sets = [argv[i + 1] for i, a in enumerate(argv) if a == "--set"]
    assert "stack.tracker.type=kalman" in sets and "stack.safety_filter.type=cbf_qp" in sets


@pytest.mark.needs("torch", "filterpy", "osqp", "mcap", "mcap_ros2", "rosbags")
def test_first_command_writes_every_promised_file(tmp_path, monkeypatch, capsys) -> None:
    from mcap.reader import make_reader
    from mcap_ros2.reader import read_ros2_messages

    monkeypatch.chdir(ROOT)  # the README's paths are relative to the clone
    out = tmp_path / "first"
    assert cli.main([*with_out(first_command(), out), "--set", "episode.time_limit=1"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    # simulated seconds, not wall time: the 1 s episode ran, not the README's 15 s one
    assert summary["duration_s_mean"] <= 1.0 + 1e-9
    episode = json.loads((out / "episodes.jsonl").read_text().splitlines()[0])
    stem = f"episode_{episode['episode_seed']:05d}"
    assert (out / f"{stem}.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert (out / f"{stem}.rrd").read_bytes()[:4] == b"RRF2"
    log = out / f"{stem}.mcap"
    with open(log, "rb") as f:  # a clean close: footer and summary
        reader = make_reader(f)
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
        counts = {reader.get_summary().channels[c].topic: n
                  for c, n in reader.get_summary().statistics.channel_message_counts.items()}
    played = yaml.safe_load(meta["jppd_deploy"]["scenario_text"])  # the scenario as it ran
    assert meta["jppd_deploy"]["writer"] == "jppd run"
    assert played["stack"]["planner"]["type"] == "jppd" and played["stack"]["tracker"]["type"] == "kalman"
    assert played["stack"]["safety_filter"]["type"] == "cbf_qp"
    steps = int(meta["jppd_report"]["steps"])
    assert steps >= 1 and episode[meta["jppd_report"]["outcome"]] is True  # success / collision / timeout
    for topic in ("/scan", "/odom", "/amcl_pose", "/goal_pose", "/cmd_vel", "/cmd_vel_heartbeat", "/plan",
                  "/jppd/cycle"):
        assert counts.get(topic) == steps, (topic, counts)
    twists = [m.ros_msg for m in read_ros2_messages(str(log), topics=["/cmd_vel"])]
    assert len(twists) == steps and all(abs(t.linear.x) <= 1.0 + 1e-6 for t in twists)  # max_speed 1 m/s
    capsys.readouterr()
    assert cli.main(["replay", str(log)]) == 2  # not a deployment's log: one line, no traceback
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "jppd run --mcap" in err[0]


def test_mcap_without_the_extra_is_one_line(tmp_path, monkeypatch, capsys) -> None:
    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec", lambda name, *a: None if name == "rosbags" else real(name, *a))
    rc = cli.main(["run", str(ROOT / "scenarios" / "plaza_crossing.yaml"), "--mcap", "--out", str(tmp_path / "x")])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1, err
    assert err[0].startswith("--mcap: needs the [mcap] extra") and "pip install 'jppd[mcap]'" in err[-1]
    assert not (tmp_path / "x").exists()  # refused before any file
