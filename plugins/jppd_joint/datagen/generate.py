"""The resumable data campaign: episode plans, one worker episode, the process pool, the manifest.

Episode ``i`` of a campaign is a pure function of ``(seed_base, i)``: its scenario, robot policy,
domain-randomisation draws and episode seed ``seed_base + i`` (>= 1000: seeds 0-999 are for
evaluation only). Each finished episode is written atomically to ``episodes/<i:06d>.npz`` and then
a line is appended (and fsynced) to ``manifest.jsonl``; a rerun skips indices with both.
"""

from __future__ import annotations

import json
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np

from jppd_core import config
from jppd_core.errors import UserError
from jppd_core.layouts import gap_corridor
from jppd_core.loop import ClosedLoop, Stack, build_stack, component_context
from jppd_core.scenario_loading import load_scenario
from jppd_core.sim import simulator_fingerprint

from .expert import PrivilegedExpert
from .rollout_expert import RolloutExpert
from .recording import episode_arrays, write_episode

MIN_SEED = 1000  # evaluation owns episode seeds 0-999
SCENARIO_DIR = Path(__file__).resolve().parents[3] / "scenarios"
# family -> (file, share of episodes, typical start-goal distance [m]); gap_corridor draws a new
# layout per episode (jppd_core.layouts.gap_corridor) over the corridor file, its distance is the drawn length
FAMILIES = {
    "corridor_bottleneck": ("corridor_bottleneck.yaml", 0.2, 18.0),
    "blind_corner": ("blind_corner.yaml", 0.2, 11.7),
    "plaza_crossing": ("plaza_crossing.yaml", 0.25, 13.4),
    "random_dynamic": ("random_dynamic.yaml", 0.15, 12.0),
    "gap_corridor": ("corridor_bottleneck.yaml", 0.2, 16.0),
}
# robot policy -> share: the rollout teacher (rollout_expert.py) labels most episodes; orca and
# mpc_cv add other ways through (mpc_cv costs about 3 s per episode)
POLICIES = (("teacher", 0.8), ("orca", 0.1), ("mpc_cv", 0.1))
PRIVILEGED = {"expert": PrivilegedExpert, "teacher": RolloutExpert}  # read the live World
UNICYCLE_SHARE = 0.25
TIME_LIMIT_CAP_S = 40.0  # [s] the teacher resolves a corridor jam in 30-50 s (docs/data.md)
LIDAR_DROPOUT_SHARE = 0.3
DRIFT_SHARE = 0.2


@dataclass(frozen=True)
class EpisodePlan:
    """Everything that defines one campaign episode."""

    index: int
    family: str
    scenario_file: str
    expert: str
    episode_seed: int
    holonomic: bool
    overrides: dict[str, Any]  # key -> value, applied as "key=value" --set items

    def override_items(self) -> list[str]:
        return [f"{k}={json.dumps(v)}" for k, v in self.overrides.items()]


def _pick(rng: np.random.Generator, table: tuple[tuple[str, float], ...]) -> str:
    names, shares = zip(*table)
    return str(rng.choice(names, p=np.array(shares) / sum(shares)))


def plan_episode(index: int, seed_base: int, scenario_dir: Path = SCENARIO_DIR,
                 time_limit_cap: float = TIME_LIMIT_CAP_S, families: Sequence[str] | None = None) -> EpisodePlan:
    """The deterministic plan of episode ``index`` (scenario, policy, randomisation, seed);
    ``time_limit_cap`` [s] bounds its time limit (a pilot or a test may ask for short episodes);
    ``families`` restricts the family draw to these (their shares renormalised; default all)."""
    if seed_base < MIN_SEED:
        raise UserError(f"--seed-base: {seed_base} is below {MIN_SEED} (seeds 0-999 are evaluation seeds)")
    rng = np.random.default_rng([seed_base, index, 0x4A505044])
    family = _pick(rng, tuple((f, s) for f, (_, s, _) in FAMILIES.items() if families is None or f in families))
    expert = _pick(rng, POLICIES)
    holonomic = bool(rng.random() >= UNICYCLE_SHARE)
    path = scenario_dir / FAMILIES[family][0]
    ov: dict[str, Any] = gap_corridor(rng) if family == "gap_corridor" else {}
    base = load_scenario(path, [f"{k}={json.dumps(v)}" for k, v in ov.items()])
    distance = ov["world.size"][0] - 2.4 if family == "gap_corridor" else FAMILIES[family][2]
    if not holonomic:
        ov["robot.kinematics"] = "unicycle"
    ov["robot.radius"] = round(float(rng.uniform(0.15, 0.3)), 3)
    ov["robot.max_speed"] = round(float(rng.uniform(0.6, 1.2)), 3)
    ov["robot.max_accel"] = round(float(rng.uniform(1.0, 2.0)), 3)
    # Time limit: 1.6 x the nominal route at the drawn speed + 8 s (the default, 2.5 x + 10 s,
    # spends most of a blocked episode's compute on standing still).
    ov["episode.time_limit"] = round(min(time_limit_cap, 1.6 * distance / ov["robot.max_speed"] + 8.0), 1)
    speed_scale = float(rng.uniform(0.8, 1.2))
    radius_scale = float(rng.uniform(0.9, 1.1))
    for i, pop in enumerate(base.participants.populations):
        lo, hi = pop.speed_band()
        ov[f"participants.populations.{i}.speed"] = [round(lo * speed_scale, 3), round(hi * speed_scale, 3)]
        lo, hi = pop.radius_band()
        ov[f"participants.populations.{i}.radius"] = [round(lo * radius_scale, 3), round(hi * radius_scale, 3)]
    if family == "random_dynamic":
        ov["participants.scripted.count"] = int(rng.integers(2, 17))
    faults: list[dict[str, Any]] = []
    if rng.random() < LIDAR_DROPOUT_SHARE:
        faults.append({"kind": "lidar_dropout", "rate": round(float(rng.uniform(0.1, 0.4)), 3),
                       "at": [0.0, 10.0], "duration": 4.0})
    if rng.random() < DRIFT_SHARE:
        faults.append({"kind": "localization_drift", "rate": round(float(rng.uniform(0.005, 0.03)), 4),
                       "yaw_rate_deg": round(float(rng.uniform(-0.5, 0.5)), 3),
                       "at": [0.0, 10.0], "duration": 5.0})
    ov["faults"] = faults
    ov["stack"] = {"tracker": {"type": "ground_truth"}, "predictor": {"type": "constant_velocity"},
                   "planner": {"type": "orca" if expert in PRIVILEGED else expert},
                   "guidance": {"type": "none"}, "safety_filter": {"type": "passthrough"}}
    return EpisodePlan(index, family, str(path), expert, seed_base + index, holonomic, ov)


def privileged_loop(scenario: config.Scenario, registry: Any, policy: str) -> ClosedLoop:
    """A ClosedLoop of ``scenario``'s stack whose planner is ``policy``: a privileged expert of
    ``PRIVILEGED`` (built here and attached to the loop's world) or the registered planner already
    in the scenario's stack."""
    stack = build_stack(scenario, registry)
    privileged = PRIVILEGED.get(policy)
    if privileged is not None:
        stack = Stack(tracker=stack.tracker, predictor=stack.predictor, planner=privileged(component_context(scenario)),
                      guidance=stack.guidance, safety_filter=stack.safety_filter,
                      planner_name=f"privileged_{policy}", tracker_name=stack.tracker_name, faults=stack.faults)
    loop = ClosedLoop(scenario, stack, compute_twin=False, keep_predictions=False)
    if privileged is not None:
        stack.planner.attach(loop)  # type: ignore[attr-defined]
    return loop


def build_episode(plan: EpisodePlan, registry: Any) -> tuple[config.Scenario, ClosedLoop]:
    """The scenario (overrides applied) and a ClosedLoop with the plan's robot policy attached."""
    scenario = load_scenario(plan.scenario_file, plan.override_items())
    return scenario, privileged_loop(scenario, registry, plan.expert)


def worker_registry() -> Any:
    """The registry of this worker process, loaded once (loading it imports every plugin)."""
    global _REGISTRY
    if _REGISTRY is None:
        from jppd_core.registry import default_registry

        _REGISTRY = default_registry()
    return _REGISTRY


_REGISTRY: Any = None


def run_episode(plan: EpisodePlan, out: str) -> dict[str, Any]:
    """Play one planned episode, write its npz atomically; returns its manifest record."""
    start = time.perf_counter()
    scenario, loop = build_episode(plan, worker_registry())
    history = loop.run(plan.episode_seed)
    arrays = episode_arrays(history, loop.world.static_map, plan.holonomic)
    name = f"episodes/{plan.index:06d}.npz"
    write_episode(Path(out) / name, arrays)
    return {"index": plan.index, "file": name, "scenario": scenario.name, "family": plan.family,
            "episode_seed": plan.episode_seed, "simulator": simulator_fingerprint(),
            "expert": plan.expert, "holonomic": plan.holonomic,
            "outcome": history.outcome, "steps": history.steps,
            "participants": int(arrays["part_radii"].shape[0]), "overrides": plan.overrides,
            "wall_s": round(time.perf_counter() - start, 3)}


def read_manifest(path: Path) -> dict[int, dict[str, Any]]:
    """Index -> record of every complete line; a torn or garbled line (a crash mid-write) is skipped."""
    done: dict[int, dict[str, Any]] = {}
    if not path.exists():
        return done
    for line in path.read_text(errors="replace").splitlines():
        try:
            rec = json.loads(line)
            done[int(rec["index"])] = rec
        except (ValueError, KeyError, TypeError):
            continue
    return done


def append_jsonl(path: Path, record: dict[str, Any]) -> None:
    with open(path, "ab+") as f:
        # A torn last line (no newline) from a crash must not swallow the next record.
        if f.tell() > 0:
            f.seek(-1, os.SEEK_END)
            if f.read(1) != b"\n":
                f.write(b"\n")
        f.write((json.dumps(record, sort_keys=True) + "\n").encode())
        f.flush()
        os.fsync(f.fileno())


def run_jobs(fn: Callable[[Any, str], dict[str, Any]], jobs: Sequence[Any], out: str, workers: int,
             report: Callable[[dict[str, Any]], None], fail: Callable[[int, BaseException], None]) -> None:
    """``fn(job, out)`` for every job (``job.index``), in a process pool when ``workers`` > 1;
    ``report(record)`` for each finished one, ``fail(index, exception)`` for each that raised."""
    if workers == 1 or len(jobs) <= 1:
        for job in jobs:
            try:
                rec = fn(job, out)
            except Exception as exc:  # noqa: BLE001 - reported and counted by fail()
                fail(job.index, exc)
                continue
            report(rec)
        return
    with ProcessPoolExecutor(max_workers=workers) as pool:
        futures = {pool.submit(fn, job, out): job.index for job in jobs}
        for fut in as_completed(futures):
            try:
                rec = fut.result()
            except Exception as exc:  # noqa: BLE001 - reported and counted by fail()
                fail(futures[fut], exc)
                continue
            report(rec)


def generate(out: Path, episodes: int, workers: int = 2, seed_base: int = MIN_SEED,
             progress: bool = True, time_limit_cap: float = TIME_LIMIT_CAP_S) -> dict[str, int]:
    """Run the campaign into ``out`` (resumable); returns counts {planned, skipped, written, failed}."""
    problems = []
    if episodes < 1:
        problems.append(f"--episodes: expected a positive integer, got {episodes}")
    if workers < 1:
        problems.append(f"--workers: expected a positive integer, got {workers}")
    if seed_base < MIN_SEED:
        problems.append(f"--seed-base: {seed_base} is below {MIN_SEED} (seeds 0-999 are evaluation seeds)")
    if not time_limit_cap > 0:
        problems.append(f"--time-limit-cap: expected a positive number of seconds, got {time_limit_cap}")
    if out.exists() and not out.is_dir():
        problems.append(f"--out: {out} exists and is not a directory")
    if problems:
        raise UserError(problems)
    try:
        (out / "episodes").mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UserError(f"--out: cannot create {out}: {exc.strerror}") from None
    manifest = out / "manifest.jsonl"
    done = read_manifest(manifest)
    todo = [i for i in range(episodes)
            if not (i in done and (out / "episodes" / f"{i:06d}.npz").exists())]
    plans = [plan_episode(i, seed_base, time_limit_cap=time_limit_cap) for i in todo]
    skipped = episodes - len(todo)
    started = time.perf_counter()
    written = 0

    def report(rec: dict[str, Any]) -> None:
        nonlocal written
        append_jsonl(manifest, rec)
        written += 1
        if progress:
            el = time.perf_counter() - started
            eta = el / written * (len(plans) - written)
            print(f"  data {written + skipped}/{episodes} (#{rec['index']} {rec['family']} {rec['expert']}: "
                  f"{rec['outcome']}, {rec['steps']} steps) {written / max(el, 1e-9) * 60:.1f} ep/min, "
                  f"about {eta / 60:.1f} min left", file=sys.stderr, flush=True)

    failed = 0

    def fail(index: int, exc: BaseException) -> None:
        # One broken episode must not stop a 30-minute campaign; it has no manifest line, so a
        # rerun tries it again.
        nonlocal failed
        failed += 1
        print(f"  data: episode {index} failed: {type(exc).__name__}: {exc}", file=sys.stderr, flush=True)

    run_jobs(run_episode, plans, str(out), workers, report, fail)
    return {"planned": episodes, "skipped": skipped, "written": written, "failed": failed}


__all__ = ["EpisodePlan", "FAMILIES", "MIN_SEED", "POLICIES", "append_jsonl", "build_episode", "generate",
           "plan_episode", "read_manifest", "run_episode", "run_jobs", "worker_registry"]
