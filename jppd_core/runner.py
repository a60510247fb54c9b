"""Run a scenario for a number of episodes and write the results (``jppd run``).

Files in ``out``: ``episodes.jsonl`` (one object per episode, deterministic for a seed),
``timings.jsonl`` (wall-clock latencies, which legitimately vary), ``summary.json``, and with
``plot``/``record`` a PNG / rerun ``.rrd`` per episode. Files are written to a temporary name
and renamed, so an interrupted run never leaves a half-written file.
"""

from __future__ import annotations

import json
import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

from jppd_core import config
from jppd_core.history import EpisodeHistory
from jppd_core.loop import ClosedLoop, Stack, build_stack
from jppd_core.metrics import episode_metrics, latency_summary
from jppd_core.sim import simulator_fingerprint
from jppd_core.streams import episode_seed as derive_seed
from jppd_core.summary import summarize


def atomic_write_text(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` via a temporary file and a rename."""
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


def episode_record(history: EpisodeHistory, scenario: config.Scenario, seed: int, episode: int) -> dict[str, Any]:
    """The deterministic per-episode JSON object (metric names as in EVALUATION.md).

    ``simulator`` is ``simulator_fingerprint()``: the code of the simulator that played it.
    """
    record = {"scenario": scenario.name, "family": scenario.family, "planner": history.planner,
              "seed": seed, "episode": episode, "episode_seed": history.episode_seed,
              "simulator": simulator_fingerprint()}
    record.update(episode_metrics(history, scenario.metrics))
    return record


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
) -> RunResult:
    """Play ``episodes`` episodes of suite seed ``seed`` (episode seeds ``stride * seed + e``)."""
    loop = ClosedLoop(scenario, stack)
    records, timings, histories = [], [], []
    started = time.perf_counter()
    for e in range(episodes):
        es = derive_seed(seed, e, scenario.seeds.episode_stride)
        history = loop.run(es)
        record = episode_record(history, scenario, seed, e)
        records.append(record)
        timings.append({"episode_seed": es, "planner": history.planner, "stages": latency_summary(history)})
        if on_episode is not None:
            on_episode(e, history, record)
        if keep_histories:
            histories.append(history)
        if progress:
            done = e + 1
            elapsed = time.perf_counter() - started
            eta = elapsed / done * (episodes - done)
            print(f"  episode {done}/{episodes} seed {es}: {history.outcome:9s} "
                  f"({elapsed:.0f} s elapsed, about {eta:.0f} s left)", file=sys.stderr, flush=True)
    return RunResult(records, timings, summarize(records), histories)


def write_results(out: Path, result: RunResult) -> None:
    """Write episodes.jsonl, timings.jsonl and summary.json into ``out``."""
    out.mkdir(parents=True, exist_ok=True)
    atomic_write_text(out / "episodes.jsonl", "".join(json.dumps(r, sort_keys=True) + "\n" for r in result.episodes))
    atomic_write_text(out / "timings.jsonl", "".join(json.dumps(r, sort_keys=True) + "\n" for r in result.timings))
    atomic_write_text(out / "summary.json", json.dumps(result.summary, indent=2, sort_keys=True) + "\n")


def run_scenario(scenario: config.Scenario, registry: Any, episodes: int, seed: int, out: Path | None,
                 planner: str | None = None, record: bool = False, plot: bool = False,
                 progress: bool = True) -> RunResult:
    """Build the stack (optionally with another planner), run, and write everything to ``out``."""
    if (plot or record) and out is None:
        raise ValueError("run_scenario: plot and record write into out; give an output directory")
    overrides = None
    if planner:
        # The scenario's planner params apply when it names the same planner (--set can tune it).
        same = scenario.stack.planner.type == planner
        overrides = {"planner": config.ComponentSpec(type=planner, params=scenario.stack.planner.params if same else {})}
    stack = build_stack(scenario, registry, overrides=overrides)

    def side_files(e: int, history: EpisodeHistory, _: dict) -> None:
        if out is None or not (plot or record):
            return
        from jppd_core.record import plot_episode, record_episode

        out.mkdir(parents=True, exist_ok=True)
        stem = f"episode_{history.episode_seed:05d}"
        from jppd_core.sim.layout import build_static_map

        static_map = build_static_map(scenario.world)
        if plot:
            plot_episode(history, static_map, out / f"{stem}.png",
                         title=f"{scenario.name} / {history.planner} / seed {history.episode_seed}: {history.outcome}",
                         bounds=(0.0, 0.0, *scenario.world.size), near_miss_m=scenario.metrics.near_miss_m)
        if record:
            record_episode(history, static_map, out / f"{stem}.rrd", plans=history.planned_trajectories)

    result = run_episodes(scenario, stack, episodes, seed, on_episode=side_files, progress=progress)
    if out is not None:
        write_results(out, result)
    return result
