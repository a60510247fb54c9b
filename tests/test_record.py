"""Episode figure (PNG) and rerun recording (.rrd) (jppd_core.record)."""

from __future__ import annotations

import socket
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from jppd_core.history import EpisodeHistory, ParticipantTrace, PredictionRecord
from jppd_core.types import StaticMap

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
RRD_MAGIC = b"RRF2"  # what rerun-sdk 0.41 writes at the head of an .rrd file


def make_history(collision: bool = True, with_twin: bool = True) -> EpisodeHistory:
    """A 12 s hand-made episode: the robot crosses a 10 m arena, three participants pass by."""
    dt, steps = 0.1, 120
    t = np.arange(steps + 1) * dt
    start, goal = np.array([1.0, 1.0]), np.array([9.0, 8.0])
    s = np.clip(t / t[-1], 0, 1)[:, None]
    robot = start + s * (goal - start) + np.c_[np.zeros_like(t), 0.6 * np.sin(np.pi * s[:, 0])]
    vel = np.gradient(robot, dt, axis=0)
    n = 3
    pos = np.zeros((steps + 1, n, 2))
    pos[:, 0] = np.c_[1.0 + 0.7 * t, np.full_like(t, 6.0)]
    pos[:, 1] = np.c_[np.full_like(t, 7.0), 9.0 - 0.6 * t]
    pos[:, 2] = np.c_[5.0 + 1.5 * np.cos(0.4 * t), 3.0 + 1.5 * np.sin(0.4 * t)]
    pvel = np.gradient(pos, dt, axis=0)
    active = np.ones((steps + 1, n), bool)
    active[:20, 1] = False  # spawns late
    radii = np.array([0.25, 0.4, 0.3])
    trace = ParticipantTrace(pos, pvel, active)
    twin = None
    if with_twin:
        tpos = pos.copy()
        tpos[:, 0, 1] += 0.3 * np.sin(0.3 * t)  # the twin drifts a little without the robot
        twin = ParticipantTrace(np.concatenate([tpos, tpos[-1:].repeat(30, 0)]),
                                np.concatenate([pvel, np.zeros((30, n, 2))]),
                                np.concatenate([active, active[-1:].repeat(30, 0)]))
    d = np.linalg.norm(robot[:-1, None] - pos[:-1], axis=-1) - 0.2 - radii
    d = np.where(active[:-1], d, np.inf)
    static = np.minimum(robot[:-1].min(axis=1), 10.0 - robot[:-1].max(axis=1)) - 0.2
    ct = 8.0 if collision else None
    cmd = np.c_[vel[:-1], np.zeros(steps)]
    preds = [PredictionRecord(step=k, ids=np.arange(n), trajectories=pos[None, k:k + 1].repeat(2, 0)
                              .transpose(0, 2, 1, 3).repeat(8, 2) + np.arange(8)[None, None, :, None] * 0.1,
                              weights=np.full(2, 0.5)) for k in (0, 50)]
    return EpisodeHistory(
        scenario="unit_test", family="random_dynamic", episode_seed=17, planner="orca",
        control_period=dt, substeps=10, time_limit=30.0,
        robot_radius=0.2, max_speed=1.0, max_accel=1.5,
        start=start, goal=goal, goal_tolerance=0.3, shortest_path_m=float(np.linalg.norm(goal - start)),
        times=t, robot_positions=robot, robot_velocities=vel, robot_headings=np.zeros(steps + 1),
        participant_radii=radii, participant_pref_speeds=np.array([0.7, 0.6, 0.6]),
        participant_classes=("pedestrian", "cart", "obstacle"),
        participant_reactive=np.array([True, True, False]),
        participants=trace, twin=twin,
        min_clearance_per_cycle=d, min_static_clearance_per_cycle=static,
        nominal_commands=cmd, executed_commands=cmd,
        filter_status=["pass"] * steps, filter_slack=np.zeros(steps),
        outcome="collision" if collision else "success",
        collision_time=ct, collision_with="participant:0" if collision else None,
        robot_at_fault=True if collision else None,
        predictions=preds,
    )


def make_map() -> StaticMap:
    box = np.array([[0, 0], [10, 0], [10, 10], [0, 10]], dtype=float)
    walls = np.stack([box, np.roll(box, -1, axis=0)], axis=1)
    inner = np.array([[[3.0, 4.5], [6.0, 4.5]]])
    return StaticMap(
        segments=np.concatenate([walls, inner]),
        discs=np.array([[8.0, 3.0, 0.4]]),
        polygons=(np.array([[2.0, 7.5], [3.0, 7.5], [3.0, 8.5], [2.0, 8.5]]),),
    )


def _read_png(path: Path) -> np.ndarray:
    """Decode with Pillow (a decoder independent of the matplotlib writer): (H, W, C) uint8."""
    from PIL import Image

    with Image.open(path) as im:
        im.verify()
    with Image.open(path) as im:
        return np.asarray(im.convert("RGB"))


@pytest.mark.parametrize("collision", [True, False])
def test_plot_episode_writes_a_readable_png(tmp_path, collision):
    from jppd_core.record import plot_episode

    out = plot_episode(make_history(collision=collision, with_twin=collision), make_map(),
                       tmp_path / "ep.png", bounds=(0, 0, 10, 10))
    assert out == tmp_path / "ep.png" and out.stat().st_size > 10_000
    data = out.read_bytes()
    assert data[:8] == PNG_MAGIC
    w, h = int.from_bytes(data[16:20], "big"), int.from_bytes(data[20:24], "big")
    assert 800 <= w <= 2000 and 800 <= h <= 2000  # sized from the (square) world, cropped to its content
    img = _read_png(out)
    assert img.shape[:2] == (h, w)
    assert img.std() > 20  # not blank
    top, bottom = img[: int(0.6 * h)], img[int(0.8 * h):]
    assert top.std() > 10 and bottom.std() > 10  # both panels drawn: the map on top, time below


def test_plot_without_participants(tmp_path):
    from jppd_core.record import plot_episode

    h = make_history(collision=False, with_twin=False)
    h.participant_radii = np.zeros(0)
    h.participant_classes = ()
    h.participants = ParticipantTrace(np.zeros((h.times.size, 0, 2)), np.zeros((h.times.size, 0, 2)),
                                      np.zeros((h.times.size, 0), bool))
    h.min_clearance_per_cycle = np.zeros((h.steps, 0))
    plot_episode(h, make_map(), tmp_path / "empty.png", title="no participants")
    assert (tmp_path / "empty.png").read_bytes()[:8] == PNG_MAGIC


def test_record_episode_writes_rrd_without_network(tmp_path, monkeypatch):
    import rerun  # noqa: F401  (imported before the socket ban: its import is not under test)
    from jppd_core.record import record_episode

    def no_socket(*args, **kwargs):
        raise AssertionError("record_episode opened a socket")

    monkeypatch.setattr(socket, "socket", no_socket)
    monkeypatch.setattr(socket, "create_connection", no_socket)
    before = _socket_fds()
    h = make_history()
    plans = {k: h.robot_positions[k + 1:k + 9] for k in range(0, h.steps, 5)}
    out = record_episode(h, make_map(), tmp_path / "ep.rrd", plans=plans)
    assert out.stat().st_size > 1000
    assert out.read_bytes()[:4] == RRD_MAGIC
    assert _socket_fds() <= before  # nothing below Python opened one either (Linux only)


def test_rrd_verifies_with_rerun_cli(tmp_path):
    from jppd_core.record import record_episode

    out = record_episode(make_history(), make_map(), tmp_path / "ep.rrd")
    res = subprocess.run([sys.executable, "-m", "rerun", "rrd", "verify", str(out)],
                         capture_output=True, text=True, timeout=60)
    assert res.returncode == 0, res.stderr[-2000:]


def test_importing_record_does_not_import_rerun_or_switch_backend():
    code = (
        "import sys; import jppd_core.record; "
        "assert 'rerun' not in sys.modules; assert 'matplotlib.pyplot' not in sys.modules; print('ok')"
    )
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60,
                         cwd=Path(__file__).resolve().parents[1])
    assert res.returncode == 0 and "ok" in res.stdout, res.stderr


def test_missing_rerun_names_the_install_command(tmp_path, monkeypatch):
    from jppd_core import record
    from jppd_core.errors import UserError

    monkeypatch.setitem(sys.modules, "rerun", None)  # makes `import rerun` raise ImportError
    with pytest.raises(record.MissingDependencyError, match="pip install rerun-sdk") as info:
        record.record_episode(make_history(), make_map(), tmp_path / "x.rrd")
    assert isinstance(info.value, UserError) and isinstance(info.value, ImportError)


def _socket_fds() -> int:
    import os

    fd_dir = Path("/proc/self/fd")
    if not fd_dir.exists():
        return 0
    n = 0
    for fd in fd_dir.iterdir():
        try:
            n += os.readlink(fd).startswith("socket:")
        except OSError:
            pass
    return n
