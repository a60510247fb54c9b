"""The expert's reference row: closed-loop success / collision rates beside registered planners.

Nominal scenarios (no randomisation), ground-truth tracker, passthrough filter, tuning episode
seeds ``seed_start + e`` (>= 1000, never evaluation seeds).
"""

from __future__ import annotations

import sys
from concurrent.futures import ProcessPoolExecutor
from typing import Any

import numpy as np

from jppd_core.errors import UserError
from jppd_core.loop import ClosedLoop, Stack, build_stack, component_context
from jppd_core.scenario_loading import load_scenario

from .expert import PrivilegedExpert
from .rollout_expert import RolloutExpert
from .generate import FAMILIES, MIN_SEED, SCENARIO_DIR

STACK = ('stack={"tracker": {"type": "ground_truth"}, "predictor": {"type": "constant_velocity"}, '
         '"planner": {"type": "%s"}, "guidance": {"type": "none"}, "safety_filter": {"type": "passthrough"}}')


def _episode(args: tuple[str, str, int]) -> dict[str, Any]:
    family, planner, seed = args
    from jppd_core.registry import default_registry

    path = SCENARIO_DIR / FAMILIES[family][0]
    privileged = {"expert": PrivilegedExpert, "teacher": RolloutExpert}.get(planner)
    sc = load_scenario(path, [STACK % ("orca" if privileged else planner)])
    stack = build_stack(sc, default_registry())
    if privileged:
        stack = Stack(stack.tracker, stack.predictor, privileged(component_context(sc)), stack.guidance,
                      stack.safety_filter, f"privileged_{planner}", stack.tracker_name, stack.faults)
    loop = ClosedLoop(sc, stack, compute_twin=False, keep_predictions=False)
    if privileged:
        stack.planner.attach(loop)  # type: ignore[attr-defined]
    h = loop.run(seed)
    clear = h.min_clearance_per_cycle
    return {"family": family, "planner": planner, "seed": seed, "outcome": h.outcome,
            "time": float(h.duration), "min_clear": float(np.min(clear)) if clear.size else float("inf")}


def reference(families: list[str], planners: list[str], episodes: int, seed_start: int = MIN_SEED,
              workers: int = 2) -> list[dict[str, Any]]:
    """Rows {family, planner, episodes, success, collision, timeout, mean_time_s} over tuning seeds."""
    if seed_start < MIN_SEED:
        raise UserError(f"--seed-start: {seed_start} is below {MIN_SEED} (evaluation seeds)")
    jobs = [(f, p, seed_start + e) for f in families for p in planners for e in range(episodes)]
    with ProcessPoolExecutor(max_workers=workers) as pool:
        results = list(pool.map(_episode, jobs, chunksize=2))
    rows = []
    for f in families:
        for p in planners:
            rs = [r for r in results if r["family"] == f and r["planner"] == p]
            n = len(rs)
            ok = [r for r in rs if r["outcome"] == "success"]
            rows.append({"family": f, "planner": p, "episodes": n,
                         "success": sum(r["outcome"] == "success" for r in rs) / n,
                         "collision": sum(r["outcome"] == "collision" for r in rs) / n,
                         "timeout": sum(r["outcome"] == "timeout" for r in rs) / n,
                         "mean_time_s": float(np.mean([r["time"] for r in ok])) if ok else float("nan")})
            print(f"  {f:20s} {p:8s} success {rows[-1]['success']:.2f} collision {rows[-1]['collision']:.2f} "
                  f"timeout {rows[-1]['timeout']:.2f} time {rows[-1]['mean_time_s']:.1f} s", file=sys.stderr, flush=True)
    return rows


__all__ = ["reference"]
