"""One ``jppd bench`` session: one run per output folder, a Ctrl-C that keeps what finished, an
honest time-left estimate (issue 20 items 6 and 14)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from jppd_core.cli import main
from jppd_core.outputs import LOCK_NAME, OutputLock

ROOT = Path(__file__).resolve().parents[1]
QUICK = """\
name: quick
family: quick
world:
  size: [10, 6]
  props:
    - {shape: disc, center: [5.0, 3.0], radius: 0.3}
robot:
  start: {fixed: [1, 3]}
  goal: {fixed: [9, 3]}
episode: {time_limit: 12}
"""
# a robot at 1 cm/s with a day to arrive: an episode that would run for hours
SLOW = QUICK.replace("quick", "slow").replace("  props:\n    - {shape: disc, center: [5.0, 3.0], radius: 0.3}\n", "") \
    .replace("robot:\n", "robot:\n  max_speed: 0.01\n").replace("time_limit: 12", "time_limit: 86400")


def _suite(tmp_path: Path, families: list[str]) -> Path:
    (tmp_path / "quick.yaml").write_text(QUICK)
    (tmp_path / "slow.yaml").write_text(SLOW)
    suite = tmp_path / "suite.yaml"
    suite.write_text("name: s\nseeds: [0]\nepisodes: 1\nmethods: [straight]\nfamilies:\n"
                     + "".join(f"  - scenario: {f}.yaml\n" for f in families))
    return suite


def test_a_second_run_into_the_same_out_is_refused(tmp_path: Path, capsys) -> None:
    suite, out = _suite(tmp_path, ["quick"]), tmp_path / "out"
    out.mkdir()
    held = OutputLock(out, "jppd bench (the first run)")
    try:
        assert main(["bench", str(suite), "--out", str(out), "--no-figures", "--n-boot", "10"]) == 2
    finally:
        held.release()
    line = capsys.readouterr().err.strip().splitlines()[-1]
    assert line.startswith(f"--out {out}: found another run writing there (pid {os.getpid()}, "
                           f"jppd bench (the first run), since 20")
    assert line.endswith("); expected one run per output folder: wait for it to end, or give another --out")
    assert not (out / "episodes.jsonl").exists()  # nothing was run
    # the same for jppd run
    held = OutputLock(out, "jppd run (the first run)")
    try:
        assert main(["run", str(tmp_path / "quick.yaml"), "--planner", "straight", "--out", str(out)]) == 2
    finally:
        held.release()
    assert "found another run writing there" in capsys.readouterr().err


def test_a_lock_left_by_a_dead_process_is_taken_over(tmp_path: Path, capsys) -> None:
    suite, out = _suite(tmp_path, ["quick"]), tmp_path / "out"
    out.mkdir()
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    (out / LOCK_NAME).write_text(json.dumps({"pid": dead.pid, "command": "jppd bench killed"}) + "\n")
    assert main(["bench", str(suite), "--out", str(out), "--no-figures", "--n-boot", "10"]) == 0
    assert f"took over the lock of pid {dead.pid} (jppd bench killed), which is not running" in capsys.readouterr().err
    assert len((out / "episodes.jsonl").read_text().splitlines()) == 1
    assert (out / LOCK_NAME).read_text() == ""  # released at the end: the next run has nothing to take over


def test_one_ctrl_c_with_two_workers_keeps_finished_episodes_and_names_the_dropped(tmp_path: Path) -> None:
    suite, out = _suite(tmp_path, ["quick", "slow"]), tmp_path / "out"
    proc = subprocess.Popen([sys.executable, "-m", "jppd_core.cli", "bench", str(suite), "--workers", "2",
                             "--out", str(out), "--no-figures", "--n-boot", "10"],
                            cwd=ROOT, stderr=subprocess.PIPE, stdout=subprocess.PIPE, text=True,
                            start_new_session=True,  # its own group: the cleanup below ends the workers too
                            # a shell's background job (CI, nohup ... &) ignores SIGINT, and so would the
                            # child: Python then installs no KeyboardInterrupt at all
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    try:
        deadline = time.monotonic() + 240
        while not (out / "episodes.jsonl").exists() or not (out / "episodes.jsonl").read_text():
            assert proc.poll() is None and time.monotonic() < deadline, "the quick episode never finished"
            time.sleep(0.5)
        proc.send_signal(signal.SIGINT)  # the slow episode (or its twin) is still running
        # it would run for hours: ending before the timeout means it was not waited for
        _, err = proc.communicate(timeout=120)
    finally:
        try:
            os.killpg(proc.pid, signal.SIGKILL)  # whatever is left: the run and any worker it left behind
        except ProcessLookupError:
            pass
        proc.communicate()
    assert proc.returncode == 130
    (row,) = [json.loads(line) for line in (out / "episodes.jsonl").read_text().splitlines()]
    assert row["family"] == "quick"
    (line,) = [x for x in err.splitlines() if x.startswith("interrupted: ")]
    assert f"kept 1 episode(s) finished in this session (1 in {out / 'episodes.jsonl'}); dropped 1 running job(s): " in line
    assert "slow" in line.split("dropped", 1)[1] and "Traceback" not in err
    assert (out / LOCK_NAME).read_text() == ""


def test_time_left_is_estimated_per_method_from_finished_episodes() -> None:
    # issue 20 item 14: one mean over every job went from 58 min to 4 h as slow episodes came in
    import io

    from jppd_core.bench import Progress

    now = [0.0]
    out = io.StringIO()
    progress = Progress(10, out, {"fast": 5, "slow": 5}, clock=lambda: now[0])
    for _ in range(4):  # four 1 s episodes, then one of 10 s
        now[0] += 1.0
        progress.tick("fast", "fast", 1.0)
    now[0] += 10.0
    progress.tick("slow", "slow", 10.0)
    # left: 1 fast x 1 s + 4 slow x 10 s, at this session's pace (14 s elapsed for 14 s of episodes)
    assert out.getvalue().splitlines()[-1] == "[5/10] slow (14s elapsed, about 41s left)"
    # two workers: the same episodes in half the elapsed time give half the time left
    now2 = [0.0]
    two = Progress(10, io.StringIO(), {"fast": 5, "slow": 5}, {"slow": [10.0, 10.0]}, clock=lambda: now2[0])
    for _ in range(4):
        now2[0] += 0.5
        two.tick("fast", "fast", 1.0)
    assert two.left(now2[0]) == (1 * 1.0 + 5 * 10.0) * 2.0 / 4.0  # earlier sessions' slow mean counts


def test_bench_prints_the_per_method_estimate(tmp_path: Path, capsys) -> None:
    suite = _suite(tmp_path, ["quick"])
    assert main(["bench", str(suite), "--out", str(tmp_path / "out"), "--no-figures", "--n-boot", "10",
                 "--episodes", "2"]) == 0
    lines = [x for x in capsys.readouterr().err.splitlines() if x.startswith("[")]
    assert lines[0].startswith("[1/2] straight quick seed 0 episode 0") and lines[0].endswith(" left)")
