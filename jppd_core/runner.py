"""Run a scenario for a number of episodes and write the results (``jppd run``).

Files in ``out``: ``episodes.jsonl`` (one object per episode, deterministic for a seed),
``timings.jsonl`` (wall-clock latencies, which legitimately vary), ``summary.json``, ``run.json``
(what the episodes are of: scenario fingerprint, planner, suite seed, simulator), and with
``plot``/``record`` a PNG / rerun ``.rrd`` per episode (named by ``episode_stem``), and what a
``cycle_log`` writes from each cycle (``jppd run --mcap``: an MCAP log per episode).

Each episode is appended to ``episodes.jsonl`` and ``timings.jsonl`` (flushed and fsynced) as it
finishes, after its PNG / ``.rrd``; a rerun of the same command into the same ``out`` keeps the
finished episodes, drops a torn last line, and plays only the rest, so an interrupted run ends
with the same ``episodes.jsonl`` as an uninterrupted one. ``summary.json`` is written (to a
temporary name, then renamed) at the end.
"""

from __future__ import annotations

import json
import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, TextIO

from jppd_core import config
from jppd_core.errors import ConfigError
from jppd_core.failure_context import failure_context
from jppd_core.history import EpisodeHistory
from jppd_core.layouts import episode_scenario, layout_digest
from jppd_core.loop import ClosedLoop, Stack, build_stack
from jppd_core.metrics import episode_metrics, latency_summary
from jppd_core.sim import simulator_fingerprint
from jppd_core.streams import episode_seed as derive_seed
from jppd_core.summary import summarize


def atomic_write_text(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` via a temporary file (fsynced) and a rename."""
    tmp = path.with_name(f".{path.name}.tmp")
    with open(tmp, "w") as fh:
        fh.write(text)
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, path)


def engine_identity(scenario: config.Scenario) -> dict[str, str]:
    """What played ``scenario``'s episodes: ``simulator`` (the code's fingerprint) and, for an
    engine other than the 2D default, ``engine``; so 2D and MuJoCo results are never mixed
    (a 2D record stays as it was: no ``engine`` key means ``pymunk``)."""
    if scenario.world.engine == "pymunk":
        return {"simulator": simulator_fingerprint()}
    from jppd_core.sim3d import engine_fingerprint

    return {"simulator": engine_fingerprint(), "engine": scenario.world.engine}


def episode_record(history: EpisodeHistory, scenario: config.Scenario, seed: int, episode: int) -> dict[str, Any]:
    """The deterministic per-episode JSON object (metric names as in EVALUATION.md).

    ``simulator`` is ``simulator_fingerprint()``: the code of the simulator that played it
    (``engine_identity``: a MuJoCo episode's names that engine and adds ``engine``).
    """
    record = {"scenario": scenario.name, "family": scenario.family, "planner": history.planner,
              "seed": seed, "episode": episode, "episode_seed": history.episode_seed,
              **engine_identity(scenario)}
    record.update(episode_metrics(history, scenario.metrics))
    played = episode_scenario(scenario, history.episode_seed) if scenario.world.layout is not None else scenario
    if history.outcome != "success":  # how it failed (benchmarks/failure_cases.py); successes unchanged
        record["failure_context"] = failure_context(history, played.world.props)
    if scenario.world.layout is not None:  # the geometry this episode seed drew (jppd_core.layouts)
        record["layout"] = {"generator": scenario.world.layout.generator, "digest": layout_digest(played),
                            "size": list(played.world.size), "props": len(played.world.props),
                            "walls": len(played.world.walls)}
    return record


def episode_stem(episode_seed: int) -> str:
    """The name (no suffix) of an episode's files in ``out``: ``episode_00042`` for seed 42."""
    return f"episode_{episode_seed:05d}"


def _run_logged(loop: ClosedLoop, episode_seed: int, log: Any) -> EpisodeHistory:
    """``loop.run(episode_seed)`` cycle by cycle, each ``StepResult`` given to ``log.step``; ``log`` closed."""
    try:
        loop.reset(episode_seed)
        while not loop.done:
            log.step(loop.step())
        return loop.history()
    finally:
        log.close()


@dataclass
class RunResult:
    episodes: list[dict[str, Any]]
    timings: list[dict[str, Any]]
    summary: dict[str, Any]
    histories: list[EpisodeHistory]


def run_episodes(
    scenario: config.Scenario,
    stack: Stack,
    episodes: int,
    seed: int = 0,
    keep_histories: bool = False,
    on_episode: Callable[[int, EpisodeHistory, dict], None] | None = None,
    progress: bool = False,
    done: dict[int, tuple[dict[str, Any], dict[str, Any] | None]] | None = None,
    on_finished: Callable[[dict[str, Any], dict[str, Any]], None] | None = None,
    cycle_log: Callable[[int], Any] | None = None,
) -> RunResult:
    """Play ``episodes`` episodes of suite seed ``seed`` (episode seeds ``stride * seed + e``).

    Args:
        on_episode: called with (index, history, record) after each episode played.
        done: episode index -> (record, timing or None) of episodes finished by an earlier,
            interrupted run; they are not played again and take their place in the result.
        on_finished: called with (record, timing) after ``on_episode``, for each episode played.
        cycle_log: called with the episode seed before each episode played; what it returns gets
            ``step(result)`` for every control cycle and ``close()`` when the episode ends.
    """
    done = done or {}
    loop = ClosedLoop(scenario, stack) if len(done) < episodes else None
    records, timings, histories = [], [], []
    started = time.perf_counter()
    todo = sum(1 for e in range(episodes) if e not in done)
    played = 0
    for e in range(episodes):
        if e in done:
            record, timing = done[e]
            records.append(record)
            if timing is not None:
                timings.append(timing)
            continue
        es = derive_seed(seed, e, scenario.seeds.episode_stride)
        history = loop.run(es) if cycle_log is None else _run_logged(loop, es, cycle_log(es))
        record = episode_record(history, scenario, seed, e)
        timing = {"episode_seed": es, "planner": history.planner, "stages": latency_summary(history)}
        records.append(record)
        timings.append(timing)
        if on_episode is not None:
            on_episode(e, history, record)
        if on_finished is not None:
            on_finished(record, timing)
        if keep_histories:
            histories.append(history)
        played += 1
        if progress:
            elapsed = time.perf_counter() - started
            eta = elapsed / played * (todo - played)
            print(f"  episode {e + 1}/{episodes} seed {es}: {history.outcome:9s} "
                  f"({elapsed:.0f} s elapsed, about {eta:.0f} s left)", file=sys.stderr, flush=True)
    return RunResult(records, timings, summarize(records), histories)


def _read_jsonl(path: Path) -> list[dict[str, Any]]:
    """The complete lines of a JSON-lines file; a torn last line (a kill mid-write) is cut off."""
    if not path.exists():
        return []
    rows, good = [], 0
    with open(path, "rb") as fh:
        data = fh.read()
    for line in data.splitlines(keepends=True):
        if not line.endswith(b"\n"):
            break
        try:
            row = json.loads(line)
        except ValueError:
            break
        if not isinstance(row, dict):
            break
        rows.append(row)
        good += len(line)
    if good < len(data):
        with open(path, "r+b") as fh:
            fh.truncate(good)
            fh.flush()
            os.fsync(fh.fileno())
    return rows


class EpisodeLog:
    """``out/episodes.jsonl`` and ``out/timings.jsonl`` of one ``jppd run``, appended per episode.

    ``run.json`` names what the episodes are of; resuming into a folder whose ``run.json``
    describes another run (scenario, planner, suite seed or simulator) is refused.
    """

    def __init__(self, out: Path, identity: dict[str, Any], episodes: int, logged: dict[str, Any] | None = None):
        """``logged``: settings recorded in ``run.json`` (``sessions``) but not part of its identity."""
        self.out = out
        path = out / "run.json"
        old: Any = None
        if path.exists():
            try:
                old = json.loads(path.read_text())
            except ValueError:
                old = None
            same = isinstance(old, dict) and {k: v for k, v in old.items() if k != "sessions"} == identity
            if not same:
                what = (", ".join(k for k in identity if not isinstance(old, dict) or old.get(k) != identity[k])
                        or "the file")
                raise ConfigError(f"{path}: found episodes of another run (its {what} differ); expected the "
                                  f"same scenario, planner, seed and simulator to resume, or a fresh --out")
        elif (out / "episodes.jsonl").exists():
            raise ConfigError(f"{out / 'episodes.jsonl'}: found episodes without a run.json (an older jppd run); "
                              f"expected a fresh --out, or that folder's files removed")
        records = _read_jsonl(out / "episodes.jsonl")
        beyond = sorted({int(r.get("episode", -1)) for r in records} - set(range(episodes)))
        if beyond:
            raise ConfigError(f"{out / 'episodes.jsonl'}: found episode(s) up to {beyond[-1]}; expected "
                              f"--episodes {beyond[-1] + 1} or more to resume this run, or a fresh --out")
        by_seed = {int(t["episode_seed"]): t for t in _read_jsonl(out / "timings.jsonl") if "episode_seed" in t}
        self.done = {int(r["episode"]): (r, by_seed.get(int(r["episode_seed"]))) for r in records}
        out.mkdir(parents=True, exist_ok=True)
        sessions = list(old.get("sessions", [])) if isinstance(old, dict) else []
        if logged or sessions:
            sessions.append(dict(logged or {}))
        atomic_write_text(path, json.dumps({**identity, **({"sessions": sessions} if sessions else {})},
                                           indent=2, sort_keys=True) + "\n")
        # timings whose episode record never made it (a kill between the two appends) are dropped
        kept = [t for _, t in self.done.values() if t is not None]
        atomic_write_text(out / "timings.jsonl", "".join(json.dumps(t, sort_keys=True) + "\n" for t in kept))
        self._files: dict[str, TextIO] = {}

    def _append(self, name: str, row: dict[str, Any]) -> None:
        fh = self._files.get(name)
        if fh is None:
            fh = self._files[name] = open(self.out / name, "a")
        fh.write(json.dumps(row, sort_keys=True) + "\n")
        fh.flush()
        os.fsync(fh.fileno())

    def append(self, record: dict[str, Any], timing: dict[str, Any]) -> None:
        """Append one finished episode: its timing first, then its record (which marks it done)."""
        self._append("timings.jsonl", timing)
        self._append("episodes.jsonl", record)

    def close(self) -> None:
        for fh in self._files.values():
            fh.close()
        self._files.clear()


def write_results(out: Path, result: RunResult) -> None:
    """Write episodes.jsonl, timings.jsonl and summary.json into ``out``."""
    out.mkdir(parents=True, exist_ok=True)
    atomic_write_text(out / "episodes.jsonl", "".join(json.dumps(r, sort_keys=True) + "\n" for r in result.episodes))
    atomic_write_text(out / "timings.jsonl", "".join(json.dumps(r, sort_keys=True) + "\n" for r in result.timings))
    atomic_write_text(out / "summary.json", json.dumps(result.summary, indent=2, sort_keys=True) + "\n")


def run_scenario(scenario: config.Scenario, registry: Any, episodes: int, seed: int, out: Path | None,
                 planner: str | None = None, record: bool = False, plot: bool = False,
                 progress: bool = True, trust_checkpoint: bool = False,
                 cycle_log: Callable[[int], Any] | None = None) -> RunResult:
    """Build the stack (optionally with another planner), run, and write everything to ``out``.

    ``trust_checkpoint`` lets components load checkpoints without a recorded sha256 (they say so on
    stderr); it is logged in ``run.json``, as are the plugins loaded (``Registry.plugin_record``:
    every third-party provider by name and origin) in each session's entry. ``cycle_log``: as
    ``run_episodes`` (``jppd run --mcap`` passes one writing ``out/episode_SEED.mcap``).
    """
    if (plot or record) and out is None:
        raise ValueError("run_scenario: plot and record write into out; give an output directory")
    overrides = None
    if planner:
        # The scenario's planner params apply when it names the same planner (--set can tune it).
        same = scenario.stack.planner.type == planner
        overrides = {"planner": config.ComponentSpec(type=planner, params=scenario.stack.planner.params if same else {})}
    stack = build_stack(scenario, registry, overrides=overrides,
                        extras={"trust_checkpoint": True} if trust_checkpoint else None)

    def side_files(e: int, history: EpisodeHistory, _: dict) -> None:
        if out is None or not (plot or record):
            return
        from jppd_core.record import plot_episode, record_episode

        out.mkdir(parents=True, exist_ok=True)
        stem = episode_stem(history.episode_seed)
        from jppd_core.sim.layout import build_static_map

        world = episode_scenario(scenario, history.episode_seed).world  # a world.layout draws one per seed
        static_map = build_static_map(world)
        if plot:
            plot_episode(history, static_map, out / f"{stem}.png",
                         title=f"{scenario.name} / {history.planner} / seed {history.episode_seed}: {history.outcome}",
                         bounds=(0.0, 0.0, *world.size), near_miss_m=scenario.metrics.near_miss_m)
        if record:
            record_episode(history, static_map, out / f"{stem}.rrd", plans=history.planned_trajectories)

    if out is None:
        return run_episodes(scenario, stack, episodes, seed, on_episode=side_files, progress=progress,
                            cycle_log=cycle_log)
    from jppd_core.suite import scenario_fingerprint

    same = stack.planner_name == scenario.stack.planner.type
    planner_spec = {"type": stack.planner_name, "params": dict(scenario.stack.planner.params) if same else {}}
    identity = json.loads(json.dumps(  # as it reads back from run.json
        {"scenario": scenario.name, "scenario_fingerprint": scenario_fingerprint(scenario),
         "planner": planner_spec, "seed": seed, **engine_identity(scenario)}, sort_keys=True))
    # SAFETY.md rule 8: the record names every third-party plugin provider loaded
    record_plugins = getattr(registry, "plugin_record", None)
    logged = {"plugins": record_plugins()} if record_plugins is not None else {}
    if trust_checkpoint:
        logged["trust_checkpoint"] = True
    log = EpisodeLog(out, identity, episodes, logged or None)
    if log.done and progress:
        print(f"resuming {out}: {len(log.done)} of {episodes} episode(s) already done", file=sys.stderr, flush=True)
    try:
        result = run_episodes(scenario, stack, episodes, seed, on_episode=side_files, progress=progress,
                              done=log.done, on_finished=log.append, cycle_log=cycle_log)
    finally:
        log.close()
    write_results(out, result)  # the same rows, in episode order: rewritten whole, then renamed
    return result
