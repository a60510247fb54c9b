"""Closed-loop data (DAgger): the learned planner drives, the rollout teacher labels where it went.

One DAgger episode: a scenario and randomisation drawn as ``generate.plan_episode`` draws them
(tuning episode seeds ``seed_base + i``, ``seed_base`` >= 1200), the learner (``jppd`` with a
checkpoint, ground-truth tracker, passthrough filter) in closed loop with DART-style Gaussian
noise of std ``noise`` [m/s] added to its command (drawn every cycle from the episode seed). At a
labelled cycle (every ``label_every`` cycles, and every cycle with a participant within the
teacher's conflict range) the ``World`` is snapshotted, a reset ``RolloutExpert`` drives from
that state for the model's horizon F, and the world is restored exactly before the learner goes
on. Each label is a short episode file in the ``recording.SCHEMA``: the learner's real last H
states (the current one last) and the teacher's F future states of robot and participants, so
the training dataset cuts exactly one window from it (at ``first_window``, the manifest says).
A label whose teacher future collides is dropped (counted), as the dataset drops collisions.

Files: ``DIR/labels/<index:06d>-<cycle:05d>.npz`` (atomic) and one fsynced line per episode in
``DIR/manifest.jsonl`` (docs/data.md, "DAgger"); a rerun skips episodes with a line and all files.
"""

from __future__ import annotations

import hashlib
import json
import math
import sys
import time
from collections import deque
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from jppd_core.checkpoints import find_checkpoint
from jppd_core.config import ComponentSpec
from jppd_core.errors import ComponentFailure, UserError
from jppd_core.interfaces import Planner
from jppd_core.loop import ClosedLoop, Stack, build_stack, component_context
from jppd_core.scenario_loading import load_scenario
from jppd_core.sim import simulator_fingerprint
from jppd_core.types import Command, Forecast, Observation, Plan, Tracks
from jppd_joint.ego_context import CLOCK_CLIP

from .generate import (FAMILIES, TIME_LIMIT_CAP_S, EpisodePlan, append_jsonl, plan_episode, read_manifest, run_jobs,
                       worker_registry)
from .recording import CLASS_CODES, SCRIPTED_CODE, write_episode
from .rollout_expert import RolloutExpert

DAGGER_MIN_SEED = 1200  # tuning seeds: suite seeds 6 and above (EVALUATION.md: episode seed 200 s + e)
CHECKPOINT_DIR = Path(__file__).resolve().parents[1] / "checkpoints"
NOISE_TAG = 0x44415254  # "DART": the noise stream of an episode, apart from every other stream


@dataclass(frozen=True)
class DaggerSettings:
    """What every episode of one DAgger round shares (recorded in each manifest line as ``dagger``)."""

    round: int
    planner: str
    checkpoint: str  # absolute path of the learner's checkpoint
    checkpoint_sha256: str
    noise: float  # [m/s] std of the Gaussian added to each linear command component
    label_every: int | None  # [cycles]; None: never label (noise only)
    seed_base: int
    time_limit_cap: float  # [s]
    families: list[str] | None = None
    planner_params: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class DaggerJob:
    plan: EpisodePlan
    settings: DaggerSettings
    command: str | None = None

    @property
    def index(self) -> int:
        return self.plan.index


def _frame(world: Any, visible_ids: np.ndarray | None) -> dict[str, Any]:
    """The recorded state of one cycle (world frame): robot, participants, who the robot sees."""
    n = world.specs.count
    visible = np.zeros(n, bool)
    if visible_ids is not None:
        visible[np.asarray(visible_ids, dtype=int)] = True
    return {"time": float(world.time), "rpos": world.robot_position.copy(), "rvel": world.robot_velocity.copy(),
            "rhead": float(world.robot_heading), "ppos": world.participant_positions().reshape(n, 2).copy(),
            "pvel": world.participant_velocities().reshape(n, 2).copy(), "pact": world.active.copy(),
            "vis": visible}


def label_arrays(frames: list[dict[str, Any]], world: Any, holonomic: bool) -> dict[str, np.ndarray]:
    """One label as an episode of ``recording.SCHEMA``: ``frames`` (T+1 states, world frame)."""
    sc, sp = world.scenario, world.specs
    codes = np.array([SCRIPTED_CODE if not sp.reactive[i] else CLASS_CODES.get(c, 0)
                      for i, c in enumerate(sp.classes)], dtype=np.int8).reshape(sp.count)
    stack = {k: np.stack([f[k] for f in frames]) for k in ("rpos", "rvel", "rhead", "ppos", "pvel", "pact", "vis")}
    return {
        "times": np.array([f["time"] for f in frames], np.float64),
        "control_period": np.float64(sc.episode.control_period),
        "robot_pos": stack["rpos"].astype(np.float32), "robot_vel": stack["rvel"].astype(np.float32),
        "robot_heading": stack["rhead"].astype(np.float32), "goal": np.asarray(world.route.goal, np.float32),
        "robot_radius": np.float32(sc.robot.radius), "max_speed": np.float32(sc.robot.max_speed),
        "max_accel": np.float32(sc.robot.max_accel), "holonomic": np.bool_(holonomic),
        "part_pos": stack["ppos"].astype(np.float32), "part_vel": stack["pvel"].astype(np.float32),
        "part_active": stack["pact"].astype(bool), "part_visible": stack["vis"] & stack["pact"],
        "part_radii": np.asarray(sp.radii, np.float32).reshape(sp.count), "part_class": codes,
        "static_segments": np.asarray(world.static_map.edges, np.float32).reshape(-1, 2, 2),
        "static_discs": np.asarray(world.static_map.discs, np.float32).reshape(-1, 3),
    }


def _carry_stall(teacher: RolloutExpert, stalled_s: float) -> None:
    """Tell a freshly reset teacher how long the robot has stood near people [s], so its deadlock
    breaker acts on a stall the learner started. Reaches into a private field (the teacher has no
    public setter yet); a teacher without it just starts unstalled."""
    if hasattr(teacher, "_stalled_s"):
        teacher._stalled_s = stalled_s


class DaggerPlanner(Planner):
    """The learner with DART noise on its command, and the teacher's future at labelled cycles.

    Args:
        learner: the planner that drives (its plans, then noise, reach the robot).
        teacher: a ``RolloutExpert`` of the same scenario; ``attach`` gives both the loop.
        noise: [m/s] std of the Gaussian added to vx (and vy on a holonomic base).
        label_every: [cycles] label every this many cycles, and every cycle in conflict; None: never.
        holonomic: the base's kinematics (a unicycle gets noise on its forward speed only).
        history, horizon: H past states (the current one included) and F teacher steps per label.
        time_limit: [s] where the episode ends (the world may be built with more time), or None.
    """

    def __init__(self, learner: Planner, teacher: RolloutExpert, noise: float, label_every: int | None,
                 holonomic: bool, history: int, horizon: int, time_limit: float | None = None):
        super().__init__(learner.context)
        self.learner, self.teacher = learner, teacher
        # the loop asks the planner whether it wants a predictor's forecast: as the learner does
        self.predicts_jointly = learner.predicts_jointly  # type: ignore[misc]
        self.uses_predictions = learner.uses_predictions  # type: ignore[misc]
        self.noise, self.label_every, self.holonomic = float(noise), label_every, holonomic
        self.history, self.horizon, self.time_limit = history, horizon, time_limit
        self._loop: Any = None
        self.reset(0)

    def attach(self, loop: Any) -> None:
        self._loop = loop
        self.teacher.attach(loop)

    def reset(self, seed: int) -> None:
        self.learner.reset(seed)  # the learner's own stream, as if it drove alone
        self._noise = np.random.default_rng([int(seed), NOISE_TAG])
        self._past: deque[dict[str, Any]] = deque(maxlen=self.history)
        self._stalled_s = 0.0
        self.labels: list[tuple[int, str, list[dict[str, Any]]]] = []  # (cycle, reason, frames)
        self.dropped = 0  # labels whose teacher future collided or failed
        self.label_s = 0.0  # [s] wall time spent labelling
        self.error: BaseException | None = None  # the first exception of a label

    def _plan(self, observation: Observation, tracks: Tracks, forecast: Forecast | None) -> Plan:
        world = self._loop.world
        if self.time_limit is not None:  # the loop reads it at the top of the next cycle
            world.time_limit = min(world.time_limit, self.time_limit)
        dt = self.context.control_period
        # drawn every cycle, labelled or not: labels never shift the noise of later cycles
        dv = self._noise.normal(0.0, self.noise, 2) if self.noise > 0 else np.zeros(2)
        self._past.append(_frame(world, observation.detections.ids))
        near = self.teacher.in_conflict(world)
        stalled_before = self._stalled_s  # the teacher's rule: standing below stall_speed near people
        slow = float(np.linalg.norm(world.robot_velocity)) < self.teacher.rollout.stall_speed
        self._stalled_s = stalled_before + dt if (slow and near) else 0.0
        if self.label_every is not None:
            reason = ("stall" if self._stalled_s > 0 else "conflict" if near
                      else "every" if world.cycle % self.label_every == 0 else None)
            if reason is not None:
                self._label(world, reason, stalled_before)
        plan = self.learner.plan(observation, tracks, forecast)
        c = plan.command
        if not self.holonomic:  # forward speed only (the planning frame's x is the heading)
            dv[1] = 0.0
        return replace(plan, command=Command(c.vx + float(dv[0]), c.vy + float(dv[1]), c.yaw_rate))

    def _label(self, world: Any, reason: str, stalled_before: float) -> None:
        start = time.perf_counter()
        snap = world.snapshot()
        try:
            future = self._teacher_future(world, stalled_before)
        except Exception as exc:
            self.error = self.error or exc  # raised after the episode (run_dagger_episode)
            raise
        finally:
            world.restore(snap)  # exact (World.restore): the learner's episode goes on untouched
        self.label_s += time.perf_counter() - start
        if future is None:
            self.dropped += 1
            return
        self.labels.append((int(world.cycle), reason, list(self._past) + future))

    def _teacher_future(self, world: Any, stalled_before: float) -> list[dict[str, Any]] | None:
        """F states of the teacher driving from the current state (changes ``world``); None when
        it collides or fails (a label the dataset would not imitate)."""
        teacher = self.teacher
        teacher.reset(int(world.cycle))
        _carry_stall(teacher, stalled_before)
        hist = self.context.history_steps
        frames: list[dict[str, Any]] = []
        for _ in range(self.horizon):
            obs = world.observe()  # true pose: the teacher drives from ground truth
            if frames:
                frames[-1]["vis"] = _frame(world, obs.detections.ids)["vis"]
            try:
                cmd = teacher.plan(obs, Tracks.empty(obs.stamp, hist, self.context.control_period), None).command
            except ComponentFailure:
                return None
            facts = world.step(obs.frame.vectors_to_world(np.array([cmd.vx, cmd.vy])), cmd.yaw_rate)
            clear = facts["min_clearance"]
            if (clear.size and float(np.min(clear)) < 0.0) or facts["min_static_clearance"] < 0.0:
                return None
            frames.append(_frame(world, None))
        # no sensing after the last step: its visibility copies the one before (as recording.py)
        frames[-1]["vis"] = (frames[-2] if len(frames) > 1 else self._past[-1])["vis"].copy()
        return frames


def learner_loop(plan: EpisodePlan, settings: DaggerSettings) -> tuple[ClosedLoop, DaggerPlanner]:
    """A ClosedLoop of ``plan``'s scenario driven by the DAgger-wrapped learner of ``settings``."""
    scenario = load_scenario(plan.scenario_file, plan.override_items())
    spec = ComponentSpec(type=settings.planner, params={**settings.planner_params, "checkpoint": settings.checkpoint})
    stack = build_stack(scenario, worker_registry(), overrides={"planner": spec})
    learner = stack.planner
    model_cfg = getattr(learner, "cfg", None)  # a JPPD planner: its checkpoint's H and K
    history = model_cfg.history if model_cfg is not None else scenario.episode.history_steps
    if model_cfg is not None and model_cfg.ego_extras:  # the rest / progress clocks need their past
        history = max(history, int(round(CLOCK_CLIP / scenario.episode.control_period)) + 1)
    horizon = model_cfg.horizon if model_cfg is not None else scenario.episode.horizon_steps
    teacher = RolloutExpert(component_context(scenario))
    ep = scenario.episode
    wrapped = DaggerPlanner(learner, teacher, settings.noise, settings.label_every, plan.holonomic, history, horizon,
                            time_limit=ep.time_limit)
    # The World's schedules end 2 cycles after its time limit, and a label near the learner's end
    # steps the teacher F cycles on, whose deliberations look further still: the world gets that
    # much more time, the wrapper ends the episode at the plan's limit.
    look_ahead = horizon + max(teacher.rollout.horizon, teacher.rollout.stall_horizon)
    roomy = scenario.model_copy(update={"episode": ep.model_copy(
        update={"time_limit": float(ep.time_limit) + look_ahead * ep.control_period})})
    stack = Stack(tracker=stack.tracker, predictor=stack.predictor, planner=wrapped, guidance=stack.guidance,
                  safety_filter=stack.safety_filter, planner_name=f"dagger_{settings.planner}",
                  tracker_name=stack.tracker_name, faults=stack.faults)
    loop = ClosedLoop(roomy, stack, compute_twin=False, keep_predictions=False)
    wrapped.attach(loop)
    return loop, wrapped


def run_dagger_episode(job: DaggerJob, out: str) -> dict[str, Any]:
    """Play one DAgger episode, write its labels atomically; returns its manifest record.

    Raises:
        RuntimeError: labelling failed (a teacher bug: the loop would have hidden it as a held plan).
    """
    start = time.perf_counter()
    plan, st = job.plan, job.settings
    loop, wrapped = learner_loop(plan, st)
    history = loop.run(plan.episode_seed)
    if wrapped.error is not None:
        raise RuntimeError(f"labelling failed: {type(wrapped.error).__name__}: {wrapped.error}") from wrapped.error
    labels = []
    for cycle, reason, frames in wrapped.labels:
        name = f"labels/{plan.index:06d}-{cycle:05d}.npz"
        write_episode(Path(out) / name, label_arrays(frames, loop.world, plan.holonomic))
        labels.append({"file": name, "cycle": cycle, "reason": reason,
                       "first_window": len(frames) - wrapped.horizon - 1})
    return {"index": plan.index, "scenario": loop.scenario.name, "family": plan.family,
            "episode_seed": plan.episode_seed,
            "simulator": simulator_fingerprint(), "holonomic": plan.holonomic, "overrides": plan.overrides,
            "outcome": history.outcome, "steps": history.steps, "participants": int(loop.world.specs.count),
            "labels": labels, "labels_dropped": wrapped.dropped, "dagger": asdict(st), "command": job.command,
            "label_s": round(wrapped.label_s, 3), "wall_s": round(time.perf_counter() - start, 3)}


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _settings(checkpoint: str | Path, seed_base: int, noise: float, label_every: int | None, planner: str,
              families: Sequence[str] | None, round_: int, time_limit_cap: float,
              planner_params: dict[str, Any] | None, problems: list[str]) -> DaggerSettings | None:
    """The round's settings, checked; every problem appended to ``problems`` as one line."""
    if seed_base < DAGGER_MIN_SEED:
        problems.append(f"--seed-base: {seed_base} is below {DAGGER_MIN_SEED} (DAgger runs on tuning seeds only: "
                        f"suite seeds 6 and above, episode seeds {DAGGER_MIN_SEED} and up; 0-999 are evaluation seeds)")
    if not (math.isfinite(noise) and noise >= 0):
        problems.append(f"--noise: expected a non-negative speed [m/s], got {noise}")
    if label_every is not None and label_every < 1:
        problems.append(f"--label-every: expected a positive number of cycles, got {label_every}")
    if round_ < 1:
        problems.append(f"--round: expected a positive integer, got {round_}")
    if not time_limit_cap > 0:
        problems.append(f"--time-limit-cap: expected a positive number of seconds, got {time_limit_cap}")
    problems += [f"--families: unknown family {f!r}; known: {', '.join(FAMILIES)}"
                 for f in families or () if f not in FAMILIES]
    try:  # a bare name: a shipped checkpoint (JPPD_CHECKPOINT_DIR, then the clone's)
        ckpt = find_checkpoint(checkpoint, "jppd_joint", CHECKPOINT_DIR.parent, "--checkpoint")
    except UserError as e:
        problems.extend(e.lines)
        return None
    params = dict(planner_params or {})
    try:
        worker_registry().validate_params("planner", planner, {**params, "checkpoint": str(ckpt)}, key_path="--planner")
        from jppd_joint.checkpoint import verify_checkpoint  # torch: only once the cheap checks passed

        verify_checkpoint(ckpt, params.get("checkpoint_sha256"), bool(params.get("trust_checkpoint", False)))
    except UserError as exc:
        problems += [f"--checkpoint: {line}" if line.startswith(str(ckpt)) else line for line in exc.lines]
        return None
    return DaggerSettings(round_, planner, str(ckpt.resolve()), _sha256(ckpt), float(noise), label_every, seed_base,
                          float(time_limit_cap), sorted(families) if families else None, params)


def dagger(out: Path, checkpoint: str | Path, episodes: int, workers: int = 2, seed_base: int = DAGGER_MIN_SEED,
           noise: float = 0.2, label_every: int | None = 5, planner: str = "jppd",
           families: Sequence[str] | None = None, round_: int = 1, time_limit_cap: float = TIME_LIMIT_CAP_S,
           planner_params: dict[str, Any] | None = None, progress: bool = True,
           command: str | None = None) -> dict[str, int]:
    """Collect one DAgger round into ``out`` (resumable).

    Returns counts {planned, skipped, written, failed, labels} (labels: written this run).
    Raises:
        UserError: one line per bad argument (naming its flag), or ``out`` holding another round's data.
    """
    problems: list[str] = []
    if episodes < 1:
        problems.append(f"--episodes: expected a positive integer, got {episodes}")
    if workers < 1:
        problems.append(f"--workers: expected a positive integer, got {workers}")
    if out.exists() and not out.is_dir():
        problems.append(f"--out: {out} exists and is not a directory")
    settings = _settings(checkpoint, seed_base, noise, label_every, planner, families, round_, time_limit_cap,
                         planner_params, problems)
    if problems or settings is None:
        raise UserError(problems)
    manifest = out / "manifest.jsonl"
    done = read_manifest(manifest)
    mine = json.loads(json.dumps(asdict(settings)))  # as a manifest line reads back
    for rec in done.values():  # one directory, one round: labels of two learners must not mix
        other = rec.get("dagger", {})
        if other != mine:
            diff = sorted(k for k in set(other) | set(mine) if other.get(k) != mine.get(k))
            raise UserError(f"--out: {out} holds DAgger data collected with other settings ({', '.join(diff)}: "
                            f"{', '.join(f'{k}={other.get(k)!r}' for k in diff)}); use a new --out")
    try:
        (out / "labels").mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UserError(f"--out: cannot create {out}: {exc.strerror}") from None
    todo = [i for i in range(episodes)
            if not (i in done and all((out / lb["file"]).is_file() for lb in done[i].get("labels", [])))]
    jobs = [DaggerJob(plan_episode(i, seed_base, time_limit_cap=time_limit_cap, families=families), settings, command)
            for i in todo]
    counts = {"planned": episodes, "skipped": episodes - len(todo), "written": 0, "failed": 0, "labels": 0}
    started = time.perf_counter()

    def report(rec: dict[str, Any]) -> None:
        append_jsonl(manifest, rec)
        counts["written"] += 1
        counts["labels"] += len(rec["labels"])
        if progress:
            el = time.perf_counter() - started
            eta = el / counts["written"] * (len(jobs) - counts["written"])
            print(f"  dagger {counts['written'] + counts['skipped']}/{episodes} (#{rec['index']} {rec['family']}: "
                  f"{rec['outcome']}, {rec['steps']} steps, {len(rec['labels'])} labels, {rec['labels_dropped']} "
                  f"dropped) {counts['written'] / max(el, 1e-9) * 60:.1f} ep/min, about {eta / 60:.1f} min left",
                  file=sys.stderr, flush=True)

    def fail(index: int, exc: BaseException) -> None:
        counts["failed"] += 1  # no manifest line: a rerun retries it
        print(f"  dagger: episode {index} failed: {type(exc).__name__}: {exc}", file=sys.stderr, flush=True)

    run_jobs(run_dagger_episode, jobs, str(out), workers, report, fail)
    return counts


__all__ = ["DAGGER_MIN_SEED", "DaggerPlanner", "DaggerSettings", "dagger", "label_arrays", "learner_loop",
           "run_dagger_episode"]
