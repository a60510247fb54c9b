"""Closed-loop tuning of one planner parameter on tuning seeds (>= 1000), resumable.

Usage:
    python benchmarks/tune_planner.py OUT.jsonl KEY VALUES SEED [SEED ...]
        e.g. python benchmarks/tune_planner.py /tmp/jppd_runs/tune_wc/p0.jsonl w_consistency 0.0,1.0 1000 1001

VALUES are comma-separated JSON values; environment: PLANNER (default jppd), EXTRA (JSON of
further fixed params, e.g. '{"method": "midpoint"}'). One episode per (seed, family, value) of
corridor_bottleneck, blind_corner and plaza_crossing (ground-truth tracks, the scenario's own
filter), one JSON line each with the episode metrics; lines already in OUT are skipped.
"""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")

ROOT = Path(__file__).resolve().parents[1]
FAMILIES = ("corridor_bottleneck", "blind_corner", "plaza_crossing")
KEYS = ("success", "collision", "timeout", "hard_brakes", "near_misses", "min_clearance_m", "time_to_goal_s",
        "path_efficiency", "robot_at_fault")


def main() -> int:
    from jppd_core.config import ComponentSpec
    from jppd_core.loop import ClosedLoop, build_stack
    from jppd_core.metrics import episode_metrics
    from jppd_core.registry import Registry
    from jppd_core.scenario_loading import load_scenario

    if len(sys.argv) < 5:
        print(__doc__)
        return 2
    out, key, values = sys.argv[1], sys.argv[2], [json.loads(v) for v in sys.argv[3].split(",")]
    seeds = [int(s) for s in sys.argv[4:]]
    if min(seeds) < 1000:
        print("seeds: tune on episode seeds >= 1000 (0-999 are evaluation seeds)")
        return 2
    planner = os.environ.get("PLANNER", "jppd")
    extra = json.loads(os.environ.get("EXTRA", "{}"))
    done = {(r["value"], r["family"], r["seed"]) for r in map(json.loads, open(out))} if Path(out).exists() else set()
    registry = Registry.load()
    with open(out, "a") as f:
        for seed in seeds:
            for fam in FAMILIES:
                sc = load_scenario(ROOT / "scenarios" / f"{fam}.yaml")
                for v in values:
                    if (v, fam, seed) in done:
                        continue
                    spec = ComponentSpec(type=planner, params={key: v, **extra})
                    stack = build_stack(sc, registry, overrides={"planner": spec})
                    h = ClosedLoop(sc, stack, compute_twin=False).run(seed)
                    m = episode_metrics(h)
                    rec = {"value": v, "family": fam, "seed": seed, **{k: m.get(k) for k in KEYS}}
                    f.write(json.dumps(rec) + "\n")
                    f.flush()
                    print(rec, flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
