"""Recorded pedestrians as non-reactive participant streams: interpolation, activity, replay."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from jppd_core import config
from jppd_core.errors import UserError
from jppd_core.loop import ClosedLoop, build_stack, simulate_participants
from jppd_core.metrics import episode_metrics
from jppd_core.registry import Registry
from jppd_core.scenario_loading import load_scenario
from jppd_core.sim.recorded import RecordedStreams, Track, load_recording
from jppd_core.sim.world import World

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT.parent / "shared" / "data" / "ethucy"
SCENARIO = ROOT / "scenarios" / "ethucy_replay.yaml"


@pytest.fixture
def ethucy_dir() -> Path:
    if not (DATA / "students003.txt").is_file():
        pytest.skip(f"ETH/UCY data not found at {DATA}")
    return DATA


@pytest.fixture(scope="module")
def registry() -> Registry:
    return Registry.load(entry_points=False)


def _with_recorded(sc: config.Scenario, **update) -> config.Scenario:
    rec = sc.participants.recorded.model_copy(update=update)
    return sc.model_copy(update={"participants": sc.participants.model_copy(update={"recorded": rec})})


def _check_annotated_frames(times, positions, active, world: World) -> int:
    """Assert every recorded position at an annotated frame inside ``times`` is reproduced exactly."""
    streams = world.recorded
    rows0 = world.recorded_rows[0]
    dt = world.dt
    checked = 0
    for k, (tr, ts) in enumerate(zip(streams.tracks, streams.times)):
        for j, t in enumerate(ts):
            row = int(round((t - times[0]) / dt))
            if 0 <= row < len(times) and abs(times[row] - t) < 1e-9:
                assert active[row, rows0 + k]
                np.testing.assert_array_equal(positions[row, rows0 + k], tr.positions[j] + streams.offset)
                checked += 1
    return checked


def test_streams_interpolate_and_are_active_only_while_recorded() -> None:
    a = Track(1.0, np.array([100.0, 110.0, 120.0]), np.array([[0.0, 0.0], [0.4, 0.0], [0.4, 0.8]]))
    b = Track(2.0, np.array([130.0, 140.0]), np.array([[5.0, 5.0], [5.0, 5.0]]))
    s = RecordedStreams((a, b), seconds_per_frame=0.04, start_time=4.0, offset=(1.0, 2.0))  # frame 100 at t = 0
    pos, vel, act = s.state(0.0)
    np.testing.assert_array_equal(pos[0], [1.0, 2.0])
    assert act.tolist() == [True, False]
    pos, vel, act = s.state(0.2)  # halfway between frames 100 and 110
    np.testing.assert_allclose(pos[0], [1.2, 2.0])
    np.testing.assert_allclose(vel[0], [1.0, 0.0])
    pos, vel, _ = s.state(0.4 * 1.5)
    np.testing.assert_allclose(pos[0], [1.4, 2.4])
    np.testing.assert_allclose(vel[0], [0.0, 2.0])
    np.testing.assert_array_equal(s.state(0.8)[0][0], [1.4, 2.8])  # last annotated frame, exactly
    _, vel, act = s.state(0.9)
    assert act.tolist() == [False, False] and not vel.any()  # a's track ended, b starts at 1.2 s
    assert s.state(1.2)[2].tolist() == [False, True]
    assert s.state(0.1 * 12)[2].tolist() == [False, True]  # 1.2000000000000002 still counts


def test_scenario_validates_without_reading_data() -> None:
    sc = load_scenario(SCENARIO)
    assert sc.participants.recorded.scene == "students003"
    with pytest.raises(UserError):
        load_scenario(SCENARIO, ["participants.recorded.scene=../etc/passwd"])
    with pytest.raises(UserError, match="no such annotation file"):
        World(_with_recorded(sc, data_dir="/nonexistent/ethucy"), 0).reset()


def _synthetic_scene(tmp_path: Path) -> Path:
    """Two walkers heading south, one of them with an annotation gap (frames 700-790 missing)."""
    rows = []
    for f in range(500, 1100, 10):  # ped 1: 0.04 m per raw frame = 1 m/s along -y
        rows.append(f"{f:.1f}\t1.0\t0.65\t{2.0 - 0.04 * (f - 500):.6f}")
    for f in list(range(600, 700, 10)) + list(range(800, 900, 10)):  # ped 2, gap 700-800
        rows.append(f"{f}\t2.0\t-1.0\t{-8.0 + 0.03 * (f - 600):.6f}")
    (tmp_path / "synthetic.txt").write_text("\n".join(rows) + "\n")
    return tmp_path


def test_synthetic_replay_reproduces_recording_and_has_no_twin(tmp_path: Path, registry: Registry) -> None:
    sc = _with_recorded(load_scenario(SCENARIO, ["episode.time_limit=14.0"]), data_dir=str(_synthetic_scene(tmp_path)),
                        scene="synthetic", start_time=20.0)  # frame 500 at t = 0
    # The participants alone over the whole time limit (the robot parked far away).
    trace = simulate_participants(sc, 0, mode="robot", robot_parked=True)
    world = World(sc, 0)
    world.reset()
    assert world.recorded.count == 3  # ped 1 and the two runs of ped 2
    assert not world.specs.reactive[world.recorded_rows].any()
    times = np.arange(trace.positions.shape[0]) * world.dt
    # annotated frames in t = 0..14 s: ped 1 every 0.4 s (36), ped 2 at 4.0-7.6 s (10) and 12.0-14.0 s (6)
    assert _check_annotated_frames(times, trace.positions, trace.active, world) == 36 + 10 + 6
    r1, r2a, r2b = world.recorded_rows
    # ped 2 runs over frames 600-690 (t = 4.0-7.6 s) and 800-890 (t = 12.0-15.6 s): absent in the gap
    assert trace.active[:, r2a].tolist() == [4.0 - 1e-9 <= t <= 7.6 + 1e-9 for t in times]
    assert trace.active[:, r2b].tolist() == [t >= 12.0 - 1e-9 for t in times]
    assert trace.active[:, r1].all()
    # A closed-loop episode with orca: the planner only ever saw people who were there, no twin.
    h = ClosedLoop(sc, build_stack(sc, registry)).run(0)
    assert _check_annotated_frames(h.times, h.participants.positions, h.participants.active, world) > 10
    for step, ids in enumerate(h.visible_ids):
        assert h.participants.active[step, ids].all()
    assert h.twin is None
    m = episode_metrics(h, sc.metrics)
    assert m["induced_deviation_m"] is None and m["induced_deviation_count"] is None
    # A twin handed in (as the benchmark does) is dropped too: it would read as zero deviation.
    assert ClosedLoop(sc, build_stack(sc, registry)).run(0, twin=trace).twin is None


def test_replay_episode_with_orca_on_students003(ethucy_dir: Path, registry: Registry) -> None:
    sc = _with_recorded(load_scenario(SCENARIO, ["episode.time_limit=12.0"]), data_dir=str(ethucy_dir))
    loop = ClosedLoop(sc, build_stack(sc, registry))
    h = loop.run(0)
    world = loop.world
    rec = load_recording(ethucy_dir / "students003.txt")
    assert world.recorded.count > 5 and world.recorded.count < len(rec.tracks)  # the window only
    assert _check_annotated_frames(h.times, h.participants.positions, h.participants.active, world) > 50
    assert h.participants.active.any(axis=0)[world.recorded_rows].sum() >= 5
    assert h.outcome in ("success", "collision", "timeout") and h.steps > 0
    m = episode_metrics(h, sc.metrics)
    assert m["induced_deviation_m"] is None and h.twin is None
    assert m["min_clearance_m"] is not None  # people came into range of the robot


def _row(planner: str, start: float, success: bool, collision: bool = False, fault: bool | None = None,
         occupied: bool = False) -> dict:
    return {"scene": "students003", "start_time": start, "planner": planner, "success": success,
            "collision": collision, "robot_at_fault": fault, "time_to_goal_s": 12.0 if success else None,
            "min_clearance_m": 0.1, "near_misses": 1, "pred_min_ade_m": None, "pred_mean_ade_m": None,
            "start_occupied": occupied}


def test_replay_table_pairs_episodes_and_drops_occupied_starts(tmp_path: Path) -> None:
    from jppd_ethucy.replay_table import common_episodes, load_rows, table

    rows = [_row("orca", 10, True), _row("orca", 20, False, True, True), _row("orca", 30, True, occupied=True),
            _row("orca", 40, True),  # only orca ran start 40
            _row("jppd@zero_shot", 10, False, True, False), _row("jppd@zero_shot", 20, True),
            _row("jppd@zero_shot", 30, True, occupied=True)]
    path = tmp_path / "rows.jsonl"
    path.write_text("".join(json.dumps(r) + "\n" for r in rows))
    loaded = load_rows([path])
    assert common_episodes(loaded) == [("students003", 10.0), ("students003", 20.0)]
    lines = table(loaded, "jppd@zero_shot")
    orca = next(line for line in lines if line.startswith("| orca "))
    cells = [c.strip() for c in orca.strip("|").split("|")]
    assert cells[1] == "2" and cells[2].startswith("1/2") and cells[3] == "1 (1 / 0)"
    assert cells[9] == "n/a"  # no twin: induced deviation is not zero, it is not available
    assert cells[10].startswith("+0 pp")  # one win and one loss against the reference


@pytest.mark.needs("torch")  # replay_eval imports the learned planners' checkpoints (jppd[ethucy])
def test_replay_sweep_with_a_missing_scene_file_exits_2_without_writing(tmp_path: Path, capsys) -> None:
    from jppd_ethucy.replay_eval import main

    out = tmp_path / "rows.jsonl"
    rc = main(["--data", str(tmp_path), "--scenes", "students003", "--start-times", "20", "--planners", "orca",
               "--out", str(out)])
    err = capsys.readouterr().err
    assert rc == 2 and "students003.txt" in err and "Traceback" not in err
    assert not out.exists()
