"""Training windows from recorded episodes (``jppd data generate`` output, docs/data.md).

A window at cycle t holds the condition (features.build_condition, exactly as at run time with
the ground-truth tracker: participants the robot detects at t, histories where they were detected)
and the joint target: rows of displacements from each agent's position at t over steps t+1..t+K,
in the canonical frame, in metres (normalised by sigma_data only in the training step). The
``loss_mask`` (A, K) is False for empty slots and for steps after a participant left. Beside the
model's FIELDS each window carries ``robot_rest_s`` (how long the robot has been at rest at t)
and ``robot_still`` (its future stays within STILL_M), which the training option
``drop_stalls_after_s`` uses to leave long deadlock waits out.

Windows are built once and cached beside the episodes (``windows-<spec>.npz``). A DAgger record
(``jppd data dagger``, datagen/dagger.py) lists its labelled samples under ``labels``: each a short
episode file (the learner's past, the teacher's future) whose one window starts at its
``first_window`` cycle.
"""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path

import numpy as np

from jppd_joint.ego_context import REST_SPEED, EgoContext
from jppd_joint.features import FeatureSpec, build_condition

FIELDS = ("ego", "agent_hist", "hist_valid", "agent_feat", "valid", "grid", "y0", "loss_mask")


COLLISION_CUT = 20  # cycles before a collision whose robot futures are not imitated
STILL_M = 0.1  # [m] a future whose end stays this close to the start keeps the robot still
EXTRA_FIELDS = ("robot_rest_s", "robot_still")


def rest_durations(robot_vel: np.ndarray, dt: float) -> np.ndarray:
    """(T,) [s] how long the robot has been at rest (speed < REST_SPEED) at each cycle; 0 when moving.

    A robot at rest since the first cycle counts from there (the recording shows no earlier motion).
    """
    rest = np.linalg.norm(robot_vel, axis=-1) < REST_SPEED
    run = np.zeros(len(rest))
    count = 0.0
    for t, r in enumerate(rest):
        count = count + dt if r else 0.0
        run[t] = count
    return run


def episode_windows(ep: dict[str, np.ndarray], spec: FeatureSpec, stride: int = 1,
                    cut_end: int = 0, first: int = 0) -> dict[str, np.ndarray]:
    """All windows of one episode (dict of arrays with a leading window axis).

    ``cut_end``: drop windows whose future reaches into the last ``cut_end`` cycles (used for
    episodes that end in a collision, so the robot row never imitates the approach to it).
    ``first``: the first window's cycle (a DAgger label: its cycles before are history only).
    """
    rpos, rvel, rhead = ep["robot_pos"].astype(float), ep["robot_vel"].astype(float), ep["robot_heading"].astype(float)
    ppos, pvel = ep["part_pos"].astype(float), ep["part_vel"].astype(float)
    act, vis = ep["part_active"].astype(bool), ep["part_visible"].astype(bool)
    radii, classes = ep["part_radii"].astype(float), ep["part_class"].astype(int)
    seen = act & vis
    t_count = rpos.shape[0] - 1 - cut_end
    h, k = spec.history, spec.horizon
    out: dict[str, list] = {f: [] for f in FIELDS + EXTRA_FIELDS}
    rest_s = rest_durations(rvel, spec.dt)
    extras = ego_extra_inputs(ep, spec, t_count) if spec.ego_extras else None
    for t in range(first, t_count - k + 1, stride):
        here = np.flatnonzero(seen[t])
        origin = rpos[t]
        idx = np.arange(t - h + 1, t + 1)
        ok = idx >= 0
        hist = np.zeros((len(here), h, 2))
        hval = np.zeros((len(here), h), bool)
        if len(here):
            hist[:, ok] = np.transpose(ppos[idx[ok]][:, here], (1, 0, 2)) - origin
            hval[:, ok] = seen[idx[ok]][:, here].T
        cond, rot = build_condition(
            spec, robot_velocity=rvel[t], robot_heading=float(rhead[t]), goal=ep["goal"].astype(float) - origin,
            robot_radius=float(ep["robot_radius"]), max_speed=float(ep["max_speed"]),
            holonomic=bool(ep["holonomic"]), positions=ppos[t, here] - origin, velocities=pvel[t, here],
            radii=radii[here], classes=classes[here], history=hist, history_valid=hval,
            segments=ep["static_segments"].astype(float) - origin if len(ep["static_segments"]) else ep["static_segments"],
            discs=_shift_discs(ep["static_discs"], origin),
            route_point=None if extras is None or extras[t][0] is None else extras[t][0] - origin,
            clocks=() if extras is None else extras[t][1])
        fut = slice(t + 1, t + k + 1)
        y0 = np.zeros((spec.n_max + 1, k, 2), np.float32)
        mask = np.zeros((spec.n_max + 1, k), bool)
        y0[0] = (rpos[fut] - origin) @ rot.T
        mask[0] = True
        for slot, src in enumerate(cond.slot_ids):
            if src < 0:
                continue
            i = here[src]
            y0[slot + 1] = (ppos[fut, i] - ppos[t, i]) @ rot.T
            mask[slot + 1] = act[fut, i]
        for name, val in (("ego", cond.ego), ("agent_hist", cond.agent_hist), ("hist_valid", cond.hist_valid),
                          ("agent_feat", cond.agent_feat), ("valid", cond.valid), ("grid", cond.grid),
                          ("y0", y0), ("loss_mask", mask), ("robot_rest_s", rest_s[t]),
                          ("robot_still", bool(np.linalg.norm(y0[0, -1]) < STILL_M))):
            out[name].append(val)
    if not out["ego"]:
        return {}
    return {f: np.stack(v) for f, v in out.items()}


def ego_extra_inputs(ep: dict[str, np.ndarray], spec: FeatureSpec,
                     cycles: int) -> list[tuple[np.ndarray | None, tuple[float, ...]]]:
    """(route point (2,) [m, world] or None, clocks) at each of the first ``cycles`` cycles: the
    episode replayed through ``EgoContext`` from its first cycle, as the planner sees it live."""
    ctx = EgoContext(spec.ego_extras, float(ep["robot_radius"]), spec.dt)
    rpos, rvel = ep["robot_pos"].astype(float), ep["robot_vel"].astype(float)
    goal = ep["goal"].astype(float)
    geometry = (ep["static_segments"].astype(float).reshape(-1, 2, 2), ep["static_discs"].astype(float).reshape(-1, 3))
    return [ctx.update(rpos[t], rvel[t], goal, lambda: geometry) for t in range(cycles)]


def _shift_discs(discs: np.ndarray, origin: np.ndarray) -> np.ndarray:
    d = np.asarray(discs, float).reshape(-1, 3).copy()
    d[:, :2] -= origin
    return d


def _episode_files(data_dir: Path, drop_outcomes: tuple[str, ...] = ()) -> list[tuple[Path, bool, int]]:
    """(file, ended in a collision, first window's cycle) of every episode file listed in the
    manifest (a DAgger record's labels included), sorted by file; recorded episodes that ended in
    one of ``drop_outcomes`` are left out (their DAgger labels, the teacher's futures, stay)."""
    manifest = data_dir / "manifest.jsonl"
    files = []
    if manifest.is_file():
        for line in manifest.read_text().splitlines():
            try:
                rec = json.loads(line)
            except json.JSONDecodeError:
                continue  # a torn last line of an interrupted campaign
            if "file" in rec and rec.get("outcome") not in drop_outcomes and (data_dir / rec["file"]).is_file():
                files.append((data_dir / rec["file"], rec.get("outcome") == "collision", 0))
            for label in rec.get("labels", ()):  # the teacher's futures never collide (dagger.py)
                if (data_dir / label["file"]).is_file():
                    files.append((data_dir / label["file"], False, int(label["first_window"])))
    return sorted(set(files))


def stale_episodes(data_dir: str | Path) -> tuple[int, int, list[str]]:
    """(episodes made on another simulator, episodes listed, their fingerprints) of a dataset.

    A manifest line without a ``simulator`` field predates the fingerprint and counts as stale; a
    simulator proven to play the same episodes (``jppd_core.simulator_identity``) does not;
    synthetic episodes (``jppd_joint.synthetic``) come from no simulator and never do.
    """
    from jppd_core.simulator_identity import same_episodes
    from jppd_joint.synthetic import SYNTHETIC

    manifest = Path(data_dir) / "manifest.jsonl"
    stale, total, seen = 0, 0, set()
    for line in (manifest.read_text().splitlines() if manifest.is_file() else []):
        try:
            rec = json.loads(line)
        except json.JSONDecodeError:
            continue
        total += 1
        fp = str(rec.get("simulator", "none"))
        if fp != SYNTHETIC and not same_episodes(fp):
            stale += 1
            seen.add(fp)
    return stale, total, sorted(seen)


def build_windows(data_dir: str | Path, spec: FeatureSpec, stride: int = 1, limit: int | None = None,
                  quiet: bool = False, drop_outcomes: tuple[str, ...] = ()) -> dict[str, np.ndarray]:
    """Windows of every episode listed in ``data_dir/manifest.jsonl`` (cached in ``data_dir``),
    less those that ended in one of ``drop_outcomes`` (``_episode_files``)."""
    data_dir = Path(data_dir)
    files = _episode_files(data_dir, tuple(drop_outcomes))[:limit]
    if not files:
        raise FileNotFoundError(f"{data_dir}: no episodes listed in manifest.jsonl")
    tag = f"c{COLLISION_CUT}n{spec.n_max}h{spec.history}k{spec.horizon}g{spec.grid}r{spec.grid_resolution}s{stride}e{len(files)}"
    if spec.ego_extras:  # other ego features, other windows (the tag of a spec without them is unchanged)
        tag += "x" + "-".join(spec.ego_extras)
    if spec.slot_rule != "clearance":  # other slots in crowded windows
        tag += "s" + spec.slot_rule
    if drop_outcomes:
        tag += "d" + "-".join(sorted(drop_outcomes))
    cache = data_dir / f"windows-{tag}.npz"
    if cache.is_file():
        with np.load(cache) as z:
            if all(f in z.files for f in FIELDS + EXTRA_FIELDS):  # an older cache lacks the extras: rebuilt
                return {f: z[f] for f in FIELDS + EXTRA_FIELDS}
    parts: dict[str, list] = {f: [] for f in FIELDS + EXTRA_FIELDS}
    for j, (f, collided, first) in enumerate(files):
        with np.load(f) as z:
            w = episode_windows({k: z[k] for k in z.files}, spec, stride, COLLISION_CUT if collided else 0, first)
        for name, val in w.items():
            parts[name].append(val)
        if not quiet and (j % 50 == 0 or j == len(files) - 1):
            print(f"\rwindows: {j + 1}/{len(files)} episodes", end="", file=sys.stderr)
    if not quiet:
        print(file=sys.stderr)
    data = {f: np.concatenate(v) for f, v in parts.items()}
    tmp = cache.with_suffix(".tmp.npz")
    np.savez(tmp, **data)
    os.replace(tmp, cache)
    return data


def stall_windows(windows: dict[str, np.ndarray], after_s: float) -> np.ndarray:
    """(W,) bool: windows whose robot has been at rest for at least ``after_s`` and stays still.

    These are the long waits of a deadlock (the privileged expert's in the corridor); the first
    ``after_s`` of every wait, and the window in which a wait ends, stay in the data.
    """
    return (windows["robot_rest_s"] >= after_s - 1e-9) & windows["robot_still"]


def sigma_data(windows: dict[str, np.ndarray]) -> float:
    """[m] root-mean-square of the present displacement coordinates (the target scale)."""
    y, m = windows["y0"], windows["loss_mask"]
    vals = y[m]
    return float(np.sqrt(np.mean(vals ** 2))) if vals.size else 1.0
