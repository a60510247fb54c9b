"""The ``jppd`` command line as a user runs it."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from jppd_core.cli import main, run_scenario_file
from jppd_core.errors import ConfigError
from jppd_core.sim import simulator_fingerprint

ROOT = Path(__file__).resolve().parents[1]
PLAZA = str(ROOT / "scenarios" / "plaza_crossing.yaml")


def jppd(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "jppd_core.cli", *args], capture_output=True, text=True, cwd=ROOT, timeout=300)


def test_run_twice_gives_identical_episodes(tmp_path: Path) -> None:
    a, b = tmp_path / "a", tmp_path / "b"
    assert main(["run", PLAZA, "--episodes", "2", "--seed", "0", "--out", str(a)]) == 0
    assert main(["run", PLAZA, "--episodes", "2", "--seed", "0", "--out", str(b)]) == 0
    assert (a / "episodes.jsonl").read_bytes() == (b / "episodes.jsonl").read_bytes()
    rows = [json.loads(line) for line in (a / "episodes.jsonl").read_text().splitlines()]
    assert [r["episode_seed"] for r in rows] == [0, 1]
    for r in rows:
        assert r["success"] + r["collision"] + r["timeout"] == 1
        assert "latency_ms" not in r and "stages" not in r  # timings live in their own file
        assert r["simulator"] == simulator_fingerprint()  # the simulator that played it
    timings = [json.loads(line) for line in (a / "timings.jsonl").read_text().splitlines()]
    assert timings[0]["stages"]["planner"]["median_ms"] >= 0
    summary = json.loads((a / "summary.json").read_text())
    assert summary["n_episodes"] == 2


def test_seed_selects_episode_seeds(tmp_path: Path) -> None:
    assert main(["run", PLAZA, "--episodes", "1", "--seed", "3", "--out", str(tmp_path)]) == 0
    row = json.loads((tmp_path / "episodes.jsonl").read_text())
    assert row["episode_seed"] == 600  # 200 s + e


def test_plot_and_record_write_files(tmp_path: Path) -> None:
    assert main(["run", PLAZA, "--episodes", "1", "--out", str(tmp_path), "--plot", "--record", "--planner", "straight"]) == 0
    assert (tmp_path / "episode_00000.png").stat().st_size > 10_000
    assert (tmp_path / "episode_00000.rrd").stat().st_size > 1_000


def test_plot_without_out_writes_under_runs_and_says_where(tmp_path: Path, monkeypatch, capsys) -> None:
    monkeypatch.chdir(tmp_path)
    assert main(["run", PLAZA, "--episodes", "1", "--plot", "--planner", "straight"]) == 0
    assert (tmp_path / "runs" / "plaza_crossing" / "episode_00000.png").stat().st_size > 10_000
    assert "results in runs/plaza_crossing/" in capsys.readouterr().out


def test_override_and_unknown_planner(tmp_path: Path) -> None:
    r = jppd("run", PLAZA, "--planner", "strait", "--out", str(tmp_path))
    assert r.returncode == 2
    assert "straight" in r.stderr and "Traceback" not in r.stderr  # did you mean


def test_malformed_scenario_exit_2_one_line_per_problem(tmp_path: Path) -> None:
    bad = tmp_path / "bad.yaml"
    bad.write_text(
        "name: bad\nfamily: plaza_crossing\nworld: {size: [10, -8]}\n"
        "robot: {start: {fixed: [1, 4]}, goal: {fixed: [9, 4]}, max_speed: .nan, radius: -1}\n"
        "episode: {control_periodd: 0.1}\n"
    )
    for args in (("validate", str(bad)), ("run", str(bad))):
        r = jppd(*args)
        assert r.returncode == 2, r.stderr
        assert "Traceback" not in r.stderr
        lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
        assert len(lines) >= 4
        assert all(str(bad.name) in ln or ln.startswith("...") for ln in lines)
        assert any("world.size.1" in ln for ln in lines)
        assert any("robot.max_speed" in ln for ln in lines)
        assert any("control_periodd" in ln and "control_period" in ln for ln in lines)
    assert not (tmp_path / "episodes.jsonl").exists()


def test_validate_shipped_scenarios() -> None:
    files = sorted(str(p) for p in (ROOT / "scenarios").glob("*.yaml"))
    r = jppd("validate", *files)
    assert r.returncode == 0, r.stderr


def test_plugins_lists_builtins_with_provider() -> None:
    r = jppd("plugins", "--json")
    assert r.returncode == 0
    listing = json.loads(r.stdout)["components"]
    assert listing["planner"]["orca"] == listing["planner"]["straight"]
    assert {"ground_truth"} <= set(listing["tracker"])
    assert {"passthrough"} <= set(listing["safety_filter"])


@pytest.mark.needs("torch")
def test_planner_flag_passes_set_params_to_the_chosen_planner(tmp_path: Path) -> None:
    # issue 20 item 3: the params went to the scenario's planner (orca) and jppd ran its shipped checkpoint
    missing = tmp_path / "no_such_checkpoint.pt"
    r = jppd("run", PLAZA, "--planner", "jppd", "--set", f"stack.planner.params.checkpoint={missing}",
             "--set", "episode.time_limit=2", "--out", str(tmp_path / "out"))
    assert r.returncode == 2, r.stderr
    assert "Traceback" not in r.stderr and "checkpoint" in r.stderr and str(missing) in r.stderr
    assert not (tmp_path / "out" / "episodes.jsonl").exists()
    r = jppd("run", PLAZA, "--planner", "straight", "--set", "stack.planner.params.bogus=1",
             "--set", "episode.time_limit=2", "--out", str(tmp_path / "out"))
    assert r.returncode == 2 and "bogus" in r.stderr and "Traceback" not in r.stderr, r.stderr


def test_planner_flag_replaces_the_file_planner_and_says_what_is_dropped(tmp_path: Path, capsys) -> None:
    path = tmp_path / "s.yaml"
    path.write_text(Path(PLAZA).read_text().replace("planner: {type: orca}",
                                                    "planner: {type: orca, params: {time_horizon: 2.0}}"))
    chosen = run_scenario_file(str(path), ["stack.planner.params.checkpoint=x.pt"], "jppd")
    assert chosen.stack.planner.type == "jppd" and chosen.stack.planner.params == {"checkpoint": "x.pt"}
    assert "its params time_horizon are not applied" in capsys.readouterr().err
    same = run_scenario_file(str(path), ["stack.planner.params.time_horizon=3"], "orca")
    assert same.stack.planner.params == {"time_horizon": 3}
    with pytest.raises(ConfigError) as info:
        run_scenario_file(str(path), ["stack.planner.type=straight"], "jppd")
    (line,) = info.value.lines
    assert line.startswith(f"{path}: ") and "expected one" in line


def test_a_name_with_a_path_writes_nothing_anywhere(tmp_path: Path, monkeypatch, capsys) -> None:
    # issue 20 item 4: --set name=../../x --plot wrote runs/../../x/*.png, outside runs/
    cwd = tmp_path / "a" / "b"
    cwd.mkdir(parents=True)
    monkeypatch.chdir(cwd)
    absolute = Path("/tmp") / f"jppd_escape_{os.getpid()}"  # short: the name's length limit is 64
    for name in ("../../escaped", str(absolute)):
        assert main(["run", PLAZA, "--planner", "straight", "--plot", "--set", f"name={name}",
                     "--set", "episode.time_limit=2"]) == 2
        (line,) = capsys.readouterr().err.strip().splitlines()
        assert line.startswith(f"{PLAZA}: name: ") and "expected a name of letters" in line
    assert [p for p in tmp_path.rglob("*") if p.is_file()] == []
    assert not absolute.exists()


def _unwritable_outs(tmp_path: Path) -> list[str]:
    (tmp_path / "file").write_text("a file, not a folder\n")
    outs = [str(tmp_path / "file" / "sub"), str(tmp_path / "file"), "/proc/jppd_out"]
    if os.geteuid() != 0:  # root writes into a read-only folder anyway
        ro = tmp_path / "ro"
        ro.mkdir()
        ro.chmod(0o555)
        outs.append(str(ro / "out"))
    return outs


def test_unwritable_out_fails_before_the_first_episode(tmp_path: Path) -> None:
    # issue 20 item 11: a traceback (exit 1) after every episode had been simulated
    for out in _unwritable_outs(tmp_path):
        r = jppd("run", PLAZA, "--planner", "straight", "--episodes", "2", "--set", "episode.time_limit=2", "--out", out)
        assert r.returncode == 2, (out, r.stderr)
        lines = [ln for ln in r.stderr.splitlines() if ln.strip() and not ln.startswith("plaza_crossing: ")]
        assert len(lines) == 1 and lines[0].startswith(f"--out {out}: found "), (out, r.stderr)
        assert "expected a folder this user can create and write" in lines[0]
        assert "episode 1/2" not in r.stderr and "Traceback" not in r.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["file"] + (["ro"] if os.geteuid() != 0 else [])


def test_negative_seed_is_one_line_and_the_seeds_are_printed_first(tmp_path: Path) -> None:
    # issue 20 item 9: --seed -5 was numpy's ValueError (exit 1, traceback)
    r = jppd("run", PLAZA, "--seed", "-5", "--out", str(tmp_path / "neg"))
    assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr
    (line,) = r.stderr.strip().splitlines()
    assert line.startswith("--seed: found -5; expected a suite seed >= 0")
    assert not (tmp_path / "neg").exists()
    r = jppd("run", PLAZA, "--planner", "straight", "--seed", "3", "--episodes", "2", "--set", "episode.time_limit=1",
             "--out", str(tmp_path / "ok"))
    assert r.returncode == 0, r.stderr
    first = r.stderr.splitlines()[0]
    assert first == "plaza_crossing: 2 episode(s), suite seed 3: episode seeds 600-601, planner straight", first


def test_run_appends_each_episode_and_resumes_after_an_interruption(tmp_path: Path, monkeypatch, capsys) -> None:
    # issue 20 item 5: every episode was kept in memory and written at the end; a kill lost them all
    from jppd_core import runner

    args = ["run", PLAZA, "--planner", "straight", "--episodes", "3", "--set", "episode.time_limit=3"]
    whole, cut = tmp_path / "whole", tmp_path / "cut"
    assert main([*args, "--out", str(whole)]) == 0
    real_run, calls = runner.ClosedLoop.run, []

    def interrupted(self, seed):
        calls.append(seed)
        if len(calls) == 3:
            raise KeyboardInterrupt  # Ctrl-C during the third episode
        return real_run(self, seed)

    monkeypatch.setattr(runner.ClosedLoop, "run", interrupted)
    assert main([*args, "--out", str(cut)]) == 130
    kept = (cut / "episodes.jsonl").read_text().splitlines()
    assert [json.loads(line)["episode"] for line in kept] == [0, 1]  # on disk as each finished
    assert not (cut / "summary.json").exists()
    with open(cut / "episodes.jsonl", "a") as fh:
        fh.write('{"episode": 2, "torn')  # and a kill in the middle of writing the third
    monkeypatch.setattr(runner.ClosedLoop, "run", real_run)
    capsys.readouterr()
    assert main([*args, "--out", str(cut)]) == 0
    assert f"resuming {cut}: 2 of 3 episode(s) already done" in capsys.readouterr().err
    assert (cut / "episodes.jsonl").read_bytes() == (whole / "episodes.jsonl").read_bytes()
    assert (cut / "summary.json").read_bytes() == (whole / "summary.json").read_bytes()
    assert len((cut / "timings.jsonl").read_text().splitlines()) == 3
    # another run into the same folder is refused, naming what differs
    assert main([*args[:3], "orca", *args[4:], "--out", str(cut)]) == 2
    (line,) = capsys.readouterr().err.strip().splitlines()[1:]
    assert line.startswith(f"{cut / 'run.json'}: found episodes of another run (its planner")
