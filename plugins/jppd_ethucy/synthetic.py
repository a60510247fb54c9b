"""Synthetic ETH/UCY-style windows from the simulator's recorded training episodes (issue 7, domain correction).

The recorded episodes (``jppd data generate``, docs/data.md: 0.1 s control period, every
participant's and the robot's ground-truth position per cycle) are turned into the protocol's
windows so that ``diffusion_rows``' adapter consumes them unchanged:

- **Rate.** Every participant's track is subsampled to 0.4 s: the cycles ``s`` with
  ``s % 4 == phase`` (one phase per episode-recording, the same for everybody, so co-present
  people share frames as in the annotations). A track is a contiguous run of ``part_active``
  cycles (the ground truth, not the robot's sensor: the annotations do not depend on who saw
  whom); a window is 20 consecutive subsampled frames of one track (8 observed + 12 future),
  sliding by one, built by ``windows.make_windows`` on a ``Recording`` per episode whose raw
  frame numbers are the cycle indices (``frame_step`` 4). Grouping by co-presence is therefore
  exactly the real one (``social_lstm.group_ids``: same scene = same episode, same last
  observed cycle).
- **Who.** Participants of the classes in ``classes`` (default pedestrians, wheelchairs and carts;
  the non-reactive scripted obstacles are left out). The adapter writes every one of them as a
  0.25 m pedestrian, as it does for the recordings (approximation: the recorded radius and class
  are dropped so that training and test conditions look alike).
- **The robot row** (for the ``jppd`` joint role only; the one real difference between the two
  rows): the robot's own track at the same cycles, in ``RobotRows``. ``robot_condition`` fills
  the ego features the way ``features.build_condition`` does natively, in the sample's canonical
  frame (see its docstring for what is approximated), and the robot's target row (displacements
  from its last observed position, the native convention). In episodes that ended in a
  collision, the robot row is not imitated (loss mask False) when its future reaches into the
  last ``COLLISION_CUT`` cycles, as ``training.dataset`` does natively.
- **Seeds.** Only episodes with episode seed >= 1000 (tuning/training seeds) are read; a manifest
  line with a smaller seed is refused (``UserError``): seeds 0-999 are evaluation seeds.
"""

from __future__ import annotations

import hashlib
import json
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from jppd_core.errors import UserError
from jppd_core.sim.recorded import Recording, Track
from jppd_joint.datagen.recording import load_episode
from jppd_joint.features import EGO_FEATURES, GOAL_CLIP, local_goal
from jppd_joint.training.dataset import COLLISION_CUT

from .windows import OBS_STEPS, PRED_STEPS, Windows, make_windows

MIN_SEED = 1000  # episode seeds 0-999 are evaluation seeds (EVALUATION.md)
PROTOCOL_DT = 0.4  # [s] the protocol's step
DEFAULT_CLASSES = (0, 1, 2)  # pedestrian, wheelchair, cart; 3 = scripted obstacle (non-reactive), left out


@dataclass(frozen=True)
class RobotRows:
    """The robot at each synthetic window's cycles (world frame, metres, seconds).

    position (W, 2): at the last observed cycle; future (W, K, 2): at the K future cycles;
    velocity (W, 2) [m/s] recorded at the last observed cycle; heading (W,) [rad]; goal (W, 2);
    radius (W,) [m]; max_speed (W,) [m/s]; holonomic (W,) bool; imitate (W,) bool (False: the
    future reaches into the last COLLISION_CUT cycles of a collision episode).
    """

    position: np.ndarray
    future: np.ndarray
    velocity: np.ndarray
    heading: np.ndarray
    goal: np.ndarray
    radius: np.ndarray
    max_speed: np.ndarray
    holonomic: np.ndarray
    imitate: np.ndarray

    def take(self, idx: np.ndarray) -> RobotRows:
        """The rows ``idx`` (window indices)."""
        return RobotRows(*(getattr(self, f)[idx] for f in self.__dataclass_fields__))


@dataclass(frozen=True)
class SyntheticSet:
    """Synthetic windows (the real windows' format), the robot at each, and where they came from."""

    windows: Windows
    robot: RobotRows
    episodes: int
    fingerprint: str  # sha256 over the episode files read and the subsampling settings


def _manifest(data_dir: Path) -> list[dict]:
    manifest = data_dir / "manifest.jsonl"
    if not manifest.is_file():
        raise UserError(f"{manifest}: not found; expected a `jppd data generate` output directory")
    lines = []
    for line in manifest.read_text().splitlines():
        try:
            rec = json.loads(line)
        except json.JSONDecodeError:
            continue  # a torn last line of an interrupted campaign (training.dataset does the same)
        lines.append(rec)
    return lines


def episode_recording(ep: dict[str, np.ndarray], name: str, phase: int = 0, every: int = 4,
                      classes: Sequence[int] = DEFAULT_CLASSES) -> Recording:
    """Participants' tracks of one episode at ``every`` x the control period, as a ``Recording``.

    Raw frame numbers are the cycle indices ``s`` with ``s % every == phase``; one track per
    contiguous run of ``part_active`` cycles of a participant of ``classes`` (pid = its index).
    """
    pos = ep["part_pos"].astype(np.float64)
    act = ep["part_active"].astype(bool)
    cls = ep["part_class"].astype(int)
    tracks, rows = [], []
    for i in np.flatnonzero(np.isin(cls, list(classes))):
        # contiguous runs of active cycles at the full rate (a gap splits the track), then subsampled
        edges = np.flatnonzero(np.diff(np.concatenate([[0], act[:, i].astype(np.int8), [0]])))
        for lo, hi in zip(edges[::2], edges[1::2]):
            first = lo + (phase - lo) % every  # the first cycle of the run with s % every == phase
            run = np.arange(first, hi, every)
            if len(run) == 0:
                continue
            tracks.append(Track(float(i), run.astype(np.float64), pos[run, i].copy()))
            rows.append(np.column_stack([run, np.full(len(run), float(i)), pos[run, i]]))
    tracks.sort(key=lambda t: (t.frames[0], t.pid))
    period = float(ep["control_period"]) * every
    return Recording(name, np.concatenate(rows) if rows else np.zeros((0, 4)), float(every), period, tuple(tracks))


def load_synthetic(data_dir: str | Path, limit: int | None = None, phases: Sequence[int] = (0,),
                   classes: Sequence[int] = DEFAULT_CLASSES, every: int = 4) -> SyntheticSet:
    """Windows of the episodes listed in ``data_dir/manifest.jsonl`` (first ``limit`` by file).

    Args:
        phases: subsampling offsets (cycles) in [0, every); each gives its own windows.
        every: control cycles per protocol step (4 x 0.1 s = 0.4 s).
    Raises:
        UserError: no manifest, an episode seed below MIN_SEED, a control period that does not
            give PROTOCOL_DT, or no complete window.
    """
    data_dir = Path(data_dir)
    lines = sorted(_manifest(data_dir), key=lambda r: str(r.get("file")))
    low = [r for r in lines if int(r.get("episode_seed", -1)) < MIN_SEED]
    if low:
        raise UserError(f"{data_dir / 'manifest.jsonl'}: episode seed {low[0].get('episode_seed')} "
                        f"({low[0].get('file')}): synthetic training reads episode seeds >= {MIN_SEED} only "
                        f"(0-999 are evaluation seeds)")
    lines = [r for r in lines if (data_dir / str(r["file"])).is_file()][:limit]
    if any(not 0 <= p < every for p in phases) or not phases:
        raise UserError(f"phases {list(phases)}: expected offsets in [0, {every})")
    digest = hashlib.sha256(json.dumps({"phases": list(phases), "classes": list(classes), "every": every}).encode())
    recs, robots = [], []
    for rec in lines:
        path = data_dir / str(rec["file"])
        try:
            ep = load_episode(path)
        except ValueError as exc:
            raise UserError(str(exc)) from None
        dt = float(ep["control_period"]) * every
        if not math.isclose(dt, PROTOCOL_DT, rel_tol=1e-6):
            raise UserError(f"{path}: control period {float(ep['control_period'])} s x {every} = {dt} s; "
                            f"the protocol's step is {PROTOCOL_DT} s")
        digest.update(str(rec["file"]).encode())
        digest.update(path.read_bytes())
        collided = rec.get("outcome") == "collision"
        for phase in phases:
            r = episode_recording(ep, f"sim{int(rec['episode_seed']):06d}p{phase}", phase, every, classes)
            if r.tracks:
                recs.append(r)
                robots.append((ep, collided))
    if not recs:
        raise UserError(f"{data_dir}: no participant track of {OBS_STEPS + PRED_STEPS} subsampled steps")
    windows = make_windows(recs, OBS_STEPS, PRED_STEPS)
    if windows.observed.count == 0:
        raise UserError(f"{data_dir}: no complete {OBS_STEPS}+{PRED_STEPS} window in {len(recs)} episode recordings")
    by_name = {r.name: robots[j] for j, r in enumerate(recs)}
    robot = _robot_rows(windows, by_name, every)
    return SyntheticSet(windows, robot, len(lines), digest.hexdigest())


def _robot_rows(windows: Windows, episodes: dict[str, tuple[dict[str, np.ndarray], bool]], every: int) -> RobotRows:
    """The robot at every window's last observed cycle and its K future cycles."""
    obs = windows.observed
    w = obs.count
    k = windows.future.shape[1]
    out = {f: [] for f in RobotRows.__dataclass_fields__}
    for j in range(w):
        ep, collided = episodes[obs.scene[j]]
        e = int(obs.frame[j])  # the last observed cycle
        fut = e + every * np.arange(1, k + 1)
        t_last = ep["robot_pos"].shape[0] - 1
        out["position"].append(ep["robot_pos"][e])
        out["future"].append(ep["robot_pos"][fut])
        out["velocity"].append(ep["robot_vel"][e])
        out["heading"].append(ep["robot_heading"][e])
        out["goal"].append(ep["goal"])
        out["radius"].append(ep["robot_radius"])
        out["max_speed"].append(ep["max_speed"])
        out["holonomic"].append(ep["holonomic"])
        out["imitate"].append(not (collided and fut[-1] > t_last - COLLISION_CUT))
    return RobotRows(*(np.asarray(out[f], dtype=bool if f in ("holonomic", "imitate") else np.float64)
                       for f in RobotRows.__dataclass_fields__))


def robot_condition(robot: RobotRows, rot: np.ndarray, horizon: int = PRED_STEPS,
                    dt: float = PROTOCOL_DT) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(ego (B, 11), robot target row (B, K, 2) [m], its loss mask (B, K)) in the samples' frames.

    ``rot`` (B, 2, 2) is the samples' canonical rotation (the centre person's frame,
    ``diffusion_rows.canonical_frames``; the robot's rows are relative to the robot, so the origin
    does not enter). The ego features follow
    ``features.build_condition`` term by term, with its canonical x-axis (natively the goal
    direction) replaced by the sample's x-axis:

    | ego | native | here |
    |---|---|---|
    | 0:2 | robot velocity, canonical axes | the same (recorded velocity at the last observed cycle) |
    | 2:4 | cos / sin of the heading relative to the x-axis | the same |
    | 4 | min(goal distance, 10 m) / 10 m | the same |
    | 5:7 | the goal relative to the robot, pulled within max_speed x K x dt | the same (K x dt = 4.8 s here) |
    | 7:11 | max_speed, radius, holonomic, 1 | the same |

    Approximated: natively the robot *is* the origin, so its position is implicit; here the
    origin is the centre person, and the condition has no field for the robot's position relative
    to it (the CDiT's robot token is the ego features alone), so the model sees the robot's
    velocity, heading, goal and size but not where it stands. The target row is exact: the
    robot's displacements from its last observed position over the K future steps, canonical axes.
    """
    b = robot.position.shape[0]
    ang = np.arctan2(rot[:, 0, 1], rot[:, 0, 0])  # the canonical x-axis' world angle
    v = np.einsum("bij,bj->bi", rot, robot.velocity)
    g = np.einsum("bij,bj->bi", rot, robot.goal - robot.position)
    ego = np.zeros((b, EGO_FEATURES))
    ego[:, 0:2] = v
    ego[:, 2] = np.cos(robot.heading - ang)
    ego[:, 3] = np.sin(robot.heading - ang)
    gd = np.hypot(g[:, 0], g[:, 1])
    ego[:, 4] = np.minimum(gd, GOAL_CLIP) / GOAL_CLIP
    for i in range(b):
        ego[i, 5:7] = local_goal(g[i], float(robot.max_speed[i]) * horizon * dt)
    ego[:, 7] = robot.max_speed
    ego[:, 8] = robot.radius
    ego[:, 9] = robot.holonomic.astype(float)
    ego[:, 10] = 1.0
    y0 = np.einsum("bij,bkj->bki", rot, robot.future[:, :horizon] - robot.position[:, None])
    mask = np.repeat(robot.imitate[:, None], horizon, axis=1)
    return ego, y0, mask


__all__ = ["DEFAULT_CLASSES", "MIN_SEED", "PROTOCOL_DT", "RobotRows", "SyntheticSet", "episode_recording",
           "load_synthetic", "robot_condition"]
