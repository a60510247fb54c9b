"""Per-stage latency of one JPPD control cycle (preprocessing, encoding, network, guidance,
selection, filter) at S = 10, M = 16, N_max = 12, K = 16.

Usage:
    python benchmarks/latency.py [--planner jppd] [--checkpoint PATH] [--cycles 200] [--threads 2]
        [--steps 10] [--samples 16] [--set key=value ...] [--profile out.txt] [--json out.json]

    python benchmarks/latency.py --planner blade_separate --steps 10 --set predictor_steps=5

For ``blade_separate`` the planner's diagnostics also carry ``predictor_network_s`` and
``planner_network_s`` (the two stages' network time, their sum is ``network_s``); they are
reported when present. ``--json`` writes ``{stage: {median_ms, p95_ms, p99_ms}}`` plus a
``meta`` entry (planner, steps per stage, samples, threads, cycles, seeds).

Cycles come from closed-loop plaza_crossing episodes (tuning seeds, ground-truth tracks, cbf_qp
filter); each cycle is timed by the planner's own stage clocks and the filter's latency. The
first 10 cycles (warm-up) are dropped. Prints median / p95 / p99 per stage in ms.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

STAGES = ("preprocess_s", "encode_s", "network_s", "guidance_s", "selection_s")
OPTIONAL_STAGES = ("predictor_network_s", "planner_network_s")  # blade_separate's two stages


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--planner", default="jppd")
    ap.add_argument("--checkpoint")
    ap.add_argument("--scenario", default="scenarios/plaza_crossing.yaml")
    ap.add_argument("--cycles", type=int, default=200)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--steps", type=int, default=10)
    ap.add_argument("--samples", type=int, default=16)
    ap.add_argument("--set", action="append", default=[], help="planner param key=value (YAML value)")
    ap.add_argument("--profile", help="write a torch/cProfile profile of the planner here")
    ap.add_argument("--json", help="also write the figures as JSON here")
    args = ap.parse_args()

    import yaml

    from jppd_core.config import ComponentSpec
    from jppd_core.loop import ClosedLoop, build_stack
    from jppd_core.registry import Registry
    from jppd_core.scenario_loading import load_scenario

    # short episodes: many different cycles quickly (the timing does not depend on the outcome)
    scenario = load_scenario(args.scenario, ["stack.safety_filter.type=cbf_qp", "episode.time_limit=8"])
    params = {"steps": args.steps, "samples": args.samples, "threads": args.threads}
    if args.checkpoint:
        params["checkpoint"] = args.checkpoint
    for item in args.set:
        k, _, v = item.partition("=")
        params[k] = yaml.safe_load(v)
    registry = Registry.load()
    stack = build_stack(scenario, registry, overrides={"planner": ComponentSpec(type=args.planner, params=params)})
    planner = stack.planner
    rows: dict[str, list[float]] = {s: [] for s in (*STAGES, *OPTIONAL_STAGES, "planner_s", "filter_s", "cycle_s")}
    original = planner.plan

    def timed_plan(obs, tracks, forecast):
        plan = original(obs, tracks, forecast)
        for s in STAGES:
            rows[s].append(float(plan.diagnostics.get(s, 0.0)))
        for s in OPTIONAL_STAGES:
            if s in plan.diagnostics:  # only planners that report the stage (else the row stays empty)
                rows[s].append(float(plan.diagnostics[s]))
        rows["planner_s"].append(planner.last_latency_s)
        return plan

    planner.plan = timed_plan  # type: ignore[method-assign]
    loop = ClosedLoop(scenario, stack, compute_twin=False, keep_predictions=False)
    profiler = None
    if args.profile:
        import cProfile

        profiler = cProfile.Profile()
        profiler.enable()
    seed = 1000
    while len(rows["planner_s"]) < args.cycles + 10:
        h = loop.run(seed)
        rows["filter_s"].extend(h.latencies["filter"].tolist())
        rows["cycle_s"].extend(h.latencies["cycle"].tolist())
        seed += 1
    if profiler is not None:
        import pstats

        profiler.disable()
        with open(args.profile, "w") as f:
            pstats.Stats(profiler, stream=f).sort_stats("cumulative").print_stats(40)
    out: dict = {}
    pred_steps = params.get("predictor_steps")
    steps_txt = f"S={args.steps}" + (f" predictor S={pred_steps or args.steps}" if args.planner == "blade_separate" else "")
    print(f"{args.planner}: {steps_txt} M={args.samples} threads={args.threads}, {args.cycles} cycles "
          f"(plaza_crossing, seeds 1000-{seed - 1})")
    print(f"{'stage':14s} {'median':>8s} {'p95':>8s} {'p99':>8s}  [ms]")
    for s, v in rows.items():
        x = np.array(v[10:10 + args.cycles]) * 1e3
        if not len(x):
            continue
        q = np.percentile(x, [50, 95, 99])
        out[s] = {"median_ms": q[0], "p95_ms": q[1], "p99_ms": q[2]}
        print(f"{s:14s} {q[0]:8.2f} {q[1]:8.2f} {q[2]:8.2f}")
    if args.json:
        out["meta"] = {"planner": args.planner, "steps": args.steps,
                       "predictor_steps": (pred_steps or args.steps) if args.planner == "blade_separate" else None,
                       "samples": args.samples, "threads": args.threads, "cycles": args.cycles,
                       "seeds": [1000, seed - 1], "set": list(args.set), "command": " ".join(sys.argv)}
        Path(args.json).write_text(json.dumps(out, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
