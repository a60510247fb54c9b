"""How well does the selector's O(M log M) risk (``risk_over: all_quantiles``) agree with the exact
O(M^2) one (``all``), and how fast is each? Replayed closed-loop ``jppd`` cycles.

Usage:
    python benchmarks/risk_agreement.py [--scenario scenarios/plaza_crossing.yaml ...] [--seeds 1000-1003]
        [--samples 16] [--groups 2,4,8] [--time-limit 8] [--set key=value ...] [--json out.json]

The planner runs its own selector (``risk_over`` of ``--set``, default the exact ``all``); at every
cycle the same selector inputs (candidates, every sample's participant rows, occupancy, static
distances) are scored again by ``select`` with the exact risk and with ``all_quantiles`` at each
``--groups`` G, the calls interleaved (the order rotates per cycle) and timed. Per G it prints,
over the cycles with at least two feasible candidates: the Spearman rank correlation of the
candidates' total scores J and of their risks R with the exact ones (median and 5th percentile),
the share of cycles whose argmin (the selected plan) changes, the regret of the approximate
choice (its exact J minus the exact minimum, over the standard deviation of the exact J of the
feasible candidates; mean and 95th percentile), the median relative error of R, and the median
time of one ``select`` call against the exact one (ratio measured side by side; the load average
is printed with the timings).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def _seeds(text: str) -> list[int]:
    lo, _, hi = text.partition("-")
    return list(range(int(lo), int(hi or lo) + 1))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", action="append", help="scenario file (repeatable; default plaza_crossing)")
    ap.add_argument("--seeds", default="1000-1003", help="episode seeds, e.g. 1000-1003")
    ap.add_argument("--samples", type=int, default=16)
    ap.add_argument("--groups", default="2,4,8")
    ap.add_argument("--time-limit", type=float, default=8.0)
    ap.add_argument("--set", action="append", default=[], help="planner param key=value (YAML value)")
    ap.add_argument("--json", help="also write the figures as JSON here")
    args = ap.parse_args()

    import dataclasses

    import torch
    import yaml
    from scipy.stats import spearmanr

    import jppd_joint.planner as planner_module
    from jppd_core.config import ComponentSpec
    from jppd_core.loop import ClosedLoop, build_stack
    from jppd_core.registry import Registry
    from jppd_core.scenario_loading import load_scenario
    from jppd_joint.selection import select

    torch.set_num_threads(1)
    groups = [int(g) for g in args.groups.split(",")]
    params = {"samples": args.samples}
    for item in args.set:
        k, _, v = item.partition("=")
        params[k] = yaml.safe_load(v)
    modes = ["exact", *[f"G={g}" for g in groups]]
    times: dict[str, list[float]] = {m: [] for m in modes}
    rho_j: dict[str, list[float]] = {m: [] for m in modes[1:]}
    rho_r: dict[str, list[float]] = {m: [] for m in modes[1:]}
    flips: dict[str, list[bool]] = {m: [] for m in modes[1:]}
    rel: dict[str, list[float]] = {m: [] for m in modes[1:]}
    regret: dict[str, list[float]] = {m: [] for m in modes[1:]}
    cycle = [0]

    def replay(*a, **kw):
        base = kw.get("weights") if "weights" in kw else a[9]
        chosen = select(*a, **kw)
        rest = list(a)
        weights = {"exact": dataclasses.replace(base, risk_over="all"),
                   **{f"G={g}": dataclasses.replace(base, risk_over="all_quantiles", risk_groups=g) for g in groups}}
        order = modes[cycle[0] % len(modes):] + modes[:cycle[0] % len(modes)]
        cycle[0] += 1
        out = {}
        for m in order:
            rest[9] = weights[m]
            t0 = time.perf_counter()
            out[m] = select(*rest, **kw)
            times[m].append(time.perf_counter() - t0)
        ref = out["exact"]
        ok = np.isfinite(ref.scores)
        if ok.sum() >= 2:
            for m in modes[1:]:
                rho_j[m].append(float(spearmanr(ref.scores[ok], out[m].scores[ok]).statistic))
                r0, r1 = ref.parts["risk"][ok], out[m].parts["risk"][ok]
                if np.ptp(r0) > 0:
                    rho_r[m].append(float(spearmanr(r0, r1).statistic))
                flips[m].append(out[m].index != ref.index)
                regret[m].append(float((ref.scores[out[m].index] - ref.scores[ref.index])
                                       / max(float(np.std(ref.scores[ok])), 1e-12)))
                rel[m].append(float(np.median(np.abs(r1 - r0) / np.maximum(np.abs(r0), 1e-9))))
        return chosen

    planner_module.select = replay  # the planner module's name, so the planner's own call is replayed
    registry = Registry.load()
    scenarios = args.scenario or ["scenarios/plaza_crossing.yaml"]
    load0 = os.getloadavg()
    for path in scenarios:
        scenario = load_scenario(path, ["stack.safety_filter.type=cbf_qp", f"episode.time_limit={args.time_limit}"])
        stack = build_stack(scenario, registry, overrides={"planner": ComponentSpec(type="jppd", params=params)})
        loop = ClosedLoop(scenario, stack, compute_twin=False, keep_predictions=False)
        for seed in _seeds(args.seeds):
            loop.run(seed)
    load1 = os.getloadavg()
    n = len(times["exact"])
    print(f"risk_over all vs all_quantiles: M={args.samples}, {n} cycles, {', '.join(scenarios)}, "
          f"seeds {args.seeds}; load average {load0[0]:.2f} at start, {load1[0]:.2f} at end")
    t_exact = np.median(times["exact"]) * 1e3
    print(f"{'mode':8s} {'rho(J) med':>10s} {'rho(J) p5':>10s} {'rho(R) med':>10s} {'argmin changes':>17s} "
          f"{'regret mean':>11s} {'regret p95':>10s} {'rel err R':>10s} {'select ms':>10s} {'vs exact':>9s}")
    blank = f"{'':>10s} {'':>10s} {'':>10s} {'':>17s} {'':>11s} {'':>10s} {'':>10s}"
    print(f"{'exact':8s} {blank} {t_exact:10.3f} {1.0:9.2f}")
    out: dict = {"meta": {"samples": args.samples, "cycles": n, "scenarios": scenarios, "seeds": args.seeds,
                          "set": args.set, "load_start": load0, "load_end": load1},
                 "exact": {"select_ms": t_exact}}
    for m in modes[1:]:
        t = np.median(times[m]) * 1e3
        f = np.asarray(flips[m])
        row = {"rho_J_median": float(np.median(rho_j[m])), "rho_J_p5": float(np.percentile(rho_j[m], 5)),
               "rho_R_median": float(np.median(rho_r[m])), "argmin_changes": int(f.sum()), "cycles_scored": len(f),
               "regret_mean": float(np.mean(regret[m])), "regret_p95": float(np.percentile(regret[m], 95)),
               "rel_err_R_median": float(np.median(rel[m])), "select_ms": t, "ratio_to_exact": t / t_exact}
        out[m] = row
        print(f"{m:8s} {row['rho_J_median']:10.4f} {row['rho_J_p5']:10.4f} {row['rho_R_median']:10.4f} "
              f"{f'{f.sum()}/{len(f)} ({100 * f.mean():.1f} %)':>17s} {row['regret_mean']:11.4f} "
              f"{row['regret_p95']:10.4f} {row['rel_err_R_median']:10.4f} {t:10.3f} "
              f"{t / t_exact:9.2f}")
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
