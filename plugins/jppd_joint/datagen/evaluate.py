"""The expert's reference row: closed-loop success / collision rates beside registered planners.

Nominal scenarios (no randomisation), ground-truth tracker, passthrough filter, tuning episode
seeds ``seed_start + e`` (>= 1000, never evaluation seeds). A planner is ``expert``, ``teacher``, a
registered name, or ``NAME:CHECKPOINT``: a learned planner (``jppd``) with that checkpoint file,
whose sha256 each record carries (a resumed run redoes records of another file at that path).
"""

from __future__ import annotations

import hashlib
import json
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

from jppd_core.errors import UserError
from jppd_core.layouts import gap_corridor
from jppd_core.metrics import episode_metrics
from jppd_core.scenario_loading import load_scenario
from jppd_core.sim import simulator_fingerprint

from .generate import FAMILIES, MIN_SEED, PRIVILEGED, SCENARIO_DIR, append_jsonl, privileged_loop, worker_registry
from .rollout_expert import RolloutExpert

STACK = ('stack={"tracker": {"type": "ground_truth"}, "predictor": {"type": "constant_velocity"}, '
         '"planner": {"type": "%s"}, "guidance": {"type": "none"}, "safety_filter": {"type": "passthrough"}}')


def split_planner(planner: str) -> tuple[str, str | None]:
    """``NAME:CHECKPOINT`` -> (NAME, CHECKPOINT); a plain name -> (name, None)."""
    name, sep, checkpoint = planner.partition(":")
    return name, (checkpoint if sep else None)


def _sha256(path: str) -> str:
    with open(path, "rb") as f:
        return hashlib.sha256(f.read()).hexdigest()


def _episode(args: tuple[str, str, int] | tuple[str, str, int, dict[str, Any]]) -> dict[str, Any]:
    """One tuning episode: (family, planner, seed[, parameters of a NAME:CHECKPOINT planner,
    e.g. {"brake_comfort": 0.5}])."""
    family, planner, seed = args[:3]
    params = dict(args[3]) if len(args) > 3 else {}
    name, checkpoint = split_planner(planner)
    path = SCENARIO_DIR / FAMILIES[family][0]
    layout = gap_corridor(np.random.default_rng([seed, 0x6A7])) if family == "gap_corridor" else {}
    items = [*(f"{k}={json.dumps(v)}" for k, v in layout.items()), STACK % ("orca" if name in PRIVILEGED else name)]
    if checkpoint is not None:
        items.append(f"stack.planner.params={json.dumps({**params, 'checkpoint': checkpoint})}")
    sc = load_scenario(path, items)
    loop = privileged_loop(sc, worker_registry(), name)
    stack = loop.stack
    start = time.perf_counter()
    h = loop.run(seed)
    wall = time.perf_counter() - start
    m = episode_metrics(h, sc.metrics)
    rec = {"family": family, "planner": planner, "seed": seed, "outcome": h.outcome,
           "time": round(float(h.duration), 3), "robot_at_fault": m["robot_at_fault"],
           "near_misses": m["near_misses"], "hard_brakes": m["hard_brakes"],
           "min_clear": None if m["min_clearance_m"] is None else round(float(m["min_clearance_m"]), 4),
           "steps": int(h.steps), "wall_s": round(wall, 2), "simulator": simulator_fingerprint()}
    if checkpoint is not None:
        rec["checkpoint_sha256"] = _sha256(checkpoint)
    if params and checkpoint is not None:
        rec["params"] = params
    planner_obj = stack.planner
    if isinstance(planner_obj, RolloutExpert):
        rec["deliberations"] = planner_obj.deliberations
        rec["deliberation_s"] = round(planner_obj.deliberation_s, 3)
        rec["strategies"] = dict(planner_obj.counts)
    return rec


def _done(path: Path | None) -> dict[tuple[str, str, int], dict[str, Any]]:
    done: dict[tuple[str, str, int], dict[str, Any]] = {}
    if path is None or not path.is_file():
        return done
    for line in path.read_text().splitlines():
        try:
            r = json.loads(line)
            done[(r["family"], r["planner"], int(r["seed"]))] = r
        except (ValueError, KeyError, TypeError):
            continue  # a torn last line of an interrupted run: redone
    return done


def reusable(records: Path | None, digest: dict[str, str], params: dict[str, Any]) -> dict[tuple[str, str, int], dict[str, Any]]:
    """The records of ``records`` a rerun keeps: played with the same checkpoint (``digest``:
    planner spec -> sha256) and, for a NAME:CHECKPOINT planner, the same ``params``."""
    def same_run(key: tuple[str, str, int], r: dict[str, Any]) -> bool:
        learned = split_planner(key[1])[1] is not None
        return r.get("checkpoint_sha256") == digest.get(key[1]) and r.get("params", {}) == (params if learned else {})

    return {k: r for k, r in _done(records).items() if same_run(k, r)}


def reference(families: list[str], planners: list[str], episodes: int, seed_start: int = MIN_SEED,
              workers: int = 2, records: Path | None = None,
              params: dict[str, Any] | None = None) -> list[dict[str, Any]]:
    """Rows {family, planner, episodes, success, collision, ...} over tuning seeds.

    ``records``: a JSONL file of per-episode records, appended (fsynced) as episodes finish; a
    rerun skips the episodes already there (resumable) that were played with the same checkpoint
    and ``params`` (parameters of the NAME:CHECKPOINT planners; kept in each of their records).
    """
    if seed_start < MIN_SEED:
        raise UserError(f"--seed-start: {seed_start} is below {MIN_SEED} (evaluation seeds)")
    missing = [p for p in planners if split_planner(p)[1] is not None and not Path(split_planner(p)[1]).is_file()]
    if missing:
        raise UserError([f"--planners: {p}: checkpoint file not found" for p in missing])
    digest = {p: _sha256(c) for p in planners for c in [split_planner(p)[1]] if c is not None}
    jobs = [(f, p, seed_start + e) for f in families for p in planners for e in range(episodes)]
    extra = dict(params or {})
    done = reusable(records, digest, extra)
    todo = [(*j, extra) for j in jobs if j not in done]
    results = [done[j] for j in jobs if j in done]
    with ProcessPoolExecutor(max_workers=workers) as pool:
        for rec in pool.map(_episode, todo, chunksize=1):
            results.append(rec)
            if records is not None:
                append_jsonl(records, rec)
    return [_row(f, p, [r for r in results if r["family"] == f and r["planner"] == p])
            for f in families for p in planners]


def _row(family: str, planner: str, rs: list[dict[str, Any]]) -> dict[str, Any]:
    n = len(rs)
    ok = [r for r in rs if r["outcome"] == "success"]
    row = {"family": family, "planner": planner, "episodes": n,
           "success": sum(r["outcome"] == "success" for r in rs) / n,
           "collision": sum(r["outcome"] == "collision" for r in rs) / n,
           "timeout": sum(r["outcome"] == "timeout" for r in rs) / n,
           "robot_at_fault": sum(r.get("robot_at_fault") is True for r in rs),
           "near_misses_per_100": 100.0 * sum(r.get("near_misses") or 0 for r in rs) / n,
           "hard_brakes_per_100": 100.0 * sum(r.get("hard_brakes") or 0 for r in rs) / n,
           "mean_time_s": float(np.mean([r["time"] for r in ok])) if ok else float("nan"),
           "wall_per_sim_s": sum(r.get("wall_s", 0.0) for r in rs) / max(sum(r["time"] for r in rs), 1e-9)}
    delib = [r for r in rs if r.get("deliberations")]
    if delib:
        row["ms_per_deliberation"] = 1e3 * sum(r["deliberation_s"] for r in delib) / sum(r["deliberations"] for r in delib)
    print(f"  {family:20s} {planner:8s} success {row['success']:.2f} collision {row['collision']:.2f} "
          f"(at fault {row['robot_at_fault']}) timeout {row['timeout']:.2f} time {row['mean_time_s']:.1f} s",
          file=sys.stderr, flush=True)
    return row


__all__ = ["reference"]
