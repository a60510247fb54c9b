"""Solve time of the MPC baselines ``mpc_cv`` and ``sicnav`` over warm closed-loop cycles.

Plays ``plaza_crossing`` episodes (episode seeds from ``--seed``, >= 1000: tuning seeds) with each
planner in the closed loop and records, per control cycle after the first ``--warmup`` cycles of
each episode: the planner's whole ``plan()`` latency (what the loop records: slot selection,
parameters, ipopt, command) and the ipopt call alone, plus iterations and failures. Stops after
``--cycles`` warm cycles per planner. Threads are pinned to 1 before numpy loads.

    python benchmarks/mpc_solve_time.py                 # --cycles 300 --warmup 5 --seed 1000
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import platform  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

from jppd_core.config import ComponentSpec  # noqa: E402
from jppd_core.loop import ClosedLoop, build_stack  # noqa: E402
from jppd_core.registry import Registry  # noqa: E402
from jppd_core.scenario_loading import load_scenario  # noqa: E402


def measure(planner: str, cycles: int, warmup: int, seed: int, scenario_path: str) -> dict:
    """Warm per-cycle timings [ms] of one planner (see the module doc)."""
    scenario = load_scenario(scenario_path)
    stack = build_stack(scenario, Registry.load(), overrides={"planner": ComponentSpec(type=planner)})
    pl = stack.planner
    solve_ms: list[float] = []
    iterations: list[int] = []
    inner = pl.solver.solve

    def timed_solve(*args, **kwargs):  # type: ignore[no-untyped-def]
        t0 = time.perf_counter()
        out = inner(*args, **kwargs)
        solve_ms.append(1e3 * (time.perf_counter() - t0))
        iterations.append(out.iterations)
        return out

    pl.solver.solve = timed_solve  # type: ignore[method-assign]
    plan_ms: list[float] = []
    ipopt_ms: list[float] = []
    iters: list[int] = []
    episodes, failures, outcomes = 0, 0, []
    loop = ClosedLoop(scenario, stack, compute_twin=False, keep_predictions=False)
    while len(plan_ms) < cycles:
        per_cycle: list[tuple[float, list[float], list[int]]] = []
        original = pl._plan

        def recorded(obs, tracks, forecast):  # type: ignore[no-untyped-def]
            start = len(solve_ms)
            t0 = time.perf_counter()
            try:
                return original(obs, tracks, forecast)
            finally:
                per_cycle.append((1e3 * (time.perf_counter() - t0), solve_ms[start:], iterations[start:]))

        pl._plan = recorded  # type: ignore[method-assign]
        history = loop.run(seed + episodes)
        pl._plan = original  # type: ignore[method-assign]
        episodes += 1
        outcomes.append(history.outcome)
        failures += int(history.fallbacks.get("solver_failure", 0))
        for total, solves, its in per_cycle[warmup:]:
            plan_ms.append(total)
            ipopt_ms.append(sum(solves))
            iters.append(sum(its))
    plan = np.array(plan_ms[:cycles])
    ipopt = np.array(ipopt_ms[:cycles])
    it = np.array(iters[:cycles])
    return {
        "planner": planner, "cycles": len(plan), "episodes": episodes, "outcomes": outcomes,
        "plan_median": float(np.median(plan)), "plan_p95": float(np.percentile(plan, 95)),
        "plan_max": float(plan.max()),
        "ipopt_median": float(np.median(ipopt)), "ipopt_p95": float(np.percentile(ipopt, 95)),
        "iter_median": float(np.median(it)), "iter_p95": float(np.percentile(it, 95)),
        "solver_failures": failures,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cycles", type=int, default=300)
    ap.add_argument("--warmup", type=int, default=5)
    ap.add_argument("--seed", type=int, default=1000, help="first episode seed (>= 1000: tuning seeds)")
    ap.add_argument("--scenario", default="scenarios/plaza_crossing.yaml")
    ap.add_argument("--planners", nargs="+", default=["mpc_cv", "sicnav"])
    args = ap.parse_args()
    print(f"python {platform.python_version()}, {os.cpu_count()} cpus, load average before "
          f"{' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    print("| planner | cycles | episodes | plan() median [ms] | plan() p95 [ms] | max [ms] | ipopt median [ms] "
          "| ipopt p95 [ms] | iterations median / p95 | solver failures |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for name in args.planners:
        r = measure(name, args.cycles, args.warmup, args.seed, args.scenario)
        print(f"| `{name}` | {r['cycles']} | {r['episodes']} | {r['plan_median']:.2f} | {r['plan_p95']:.2f} | "
              f"{r['plan_max']:.1f} | {r['ipopt_median']:.2f} | {r['ipopt_p95']:.2f} | "
              f"{r['iter_median']:.0f} / {r['iter_p95']:.0f} | {r['solver_failures']} |", flush=True)
    print(f"load average after {' '.join(f'{x:.2f}' for x in os.getloadavg())}")


if __name__ == "__main__":
    main()
