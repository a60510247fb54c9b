"""Per-stage latency of JPPD control cycles (preprocessing, encoding, network, guidance, selection,
filter) for one or several planners, interleaved cycle by cycle in one run.

Usage:
    python benchmarks/latency.py [--planner SPEC ...] [--cycles 200] [--threads 1] [--steps 10]
        [--samples 16] [--set key=value ...] [--checkpoint PATH] [--profile out.txt] [--json out.json]

    SPEC = [LABEL=]TYPE[@TREE][:{key: value, ...}]      (default: one planner, jppd)

    python benchmarks/latency.py --cycles 2000 --planner jppd \\
        --planner 'reference=jppd:{guide_grad: autograd, risk_over: all_exact}' \\
        --planner 'before=jppd@/tmp/jppd_old'            # a worktree of an older commit
    python benchmarks/latency.py --planner blade_separate --steps 10 --set predictor_steps=5

Every planner runs in its own worker process (``@TREE``: that tree's code first on the path, e.g.
``git worktree add /tmp/jppd_old <commit>``; its types must pickle into this tree's). The closed
loop runs here and is driven by the first planner's plans; at every cycle each worker plans on the
same observation and tracks, one after the other, the order rotating every cycle, so the planners
share the machine's load cycle by cycle. Each worker's planner is reset with the loop's episode
seeds and keeps its own state (its previous plan, its noise). The params of a SPEC (a YAML
mapping) go over ``--steps``, ``--samples``, ``--threads``, ``--checkpoint`` and ``--set``, which
apply to every planner.

Cycles come from closed-loop plaza_crossing episodes (tuning seeds 1000 on, ground-truth tracks,
cbf_qp filter, 8 s); each planner's cycle is timed by its own stage clocks and ``plan``'s wall
clock (``planner_s``); ``filter_s`` is the loop's filter on the first planner's plans. The first 10
cycles (warm-up) are dropped, then ``--cycles`` are kept. Prints median (p95) per stage in ms for
each planner, each median's ratio to the first planner's, and the load average every episode and
over the run. For ``blade_separate`` the diagnostics also carry ``predictor_network_s`` and
``planner_network_s`` (their sum is ``network_s``); they are reported when present. ``--json``
writes ``{label: {stage: {median_ms, p95_ms, p99_ms}}}`` plus ``meta`` (planners, params, cycles,
seeds, load averages, the command).
"""

from __future__ import annotations

import argparse
import json
import os
import pickle
import struct
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
STAGES = ("preprocess_s", "encode_s", "network_s", "guidance_s", "selection_s")
OPTIONAL_STAGES = ("predictor_network_s", "planner_network_s")  # blade_separate's two stages
ROWS = (*STAGES, *OPTIONAL_STAGES, "planner_s")
WARMUP = 10


def parse_spec(spec: str) -> dict:
    """``[LABEL=]TYPE[@TREE][:{yaml mapping}]`` -> {label, type, tree, params}."""
    import yaml

    label = None
    head, sep, mapping = spec.partition(":{")
    if "=" in head:
        label, _, head = head.partition("=")
    kind, _, tree = head.partition("@")
    params = yaml.safe_load("{" + mapping) if sep else {}
    if not isinstance(params, dict):
        raise SystemExit(f"latency: --planner {spec!r}: the params must be a YAML mapping")
    return {"label": label or kind, "type": kind, "tree": str(Path(tree).resolve()) if tree else None,
            "params": params}


def _send(stream, obj: Any) -> None:
    data = pickle.dumps(obj, protocol=pickle.HIGHEST_PROTOCOL)
    stream.write(struct.pack("<Q", len(data)) + data)
    stream.flush()


def _receive(stream) -> Any:
    head = stream.read(8)
    if len(head) < 8:
        raise EOFError
    return pickle.loads(stream.read(struct.unpack("<Q", head)[0]))


def worker() -> int:
    """One planner: a config message, then ("reset", seed) / ("plan", obs, tracks, forecast) / ("stop",)."""
    inp, out = sys.stdin.buffer, sys.stdout.buffer
    sys.stdout = sys.stderr  # anything printed goes to stderr, the pipe carries messages only
    config = _receive(inp)
    from jppd_core.config import ComponentSpec
    from jppd_core.loop import build_stack
    from jppd_core.registry import Registry
    from jppd_core.scenario_loading import load_scenario

    scenario = load_scenario(config["scenario"], config["overrides"])
    stack = build_stack(scenario, Registry.load(),
                        overrides={"planner": ComponentSpec(type=config["type"], params=config["params"])})
    planner = stack.planner
    profiler = None
    if config.get("profile"):
        import cProfile

        profiler = cProfile.Profile()
    _send(out, {"predicts_jointly": planner.predicts_jointly, "uses_predictions": planner.uses_predictions})
    while True:
        try:
            msg = _receive(inp)
        except EOFError:
            break
        if msg[0] == "stop":
            break
        if msg[0] == "reset":
            planner.reset(msg[1])
            _send(out, None)
            continue
        if profiler is not None:
            profiler.enable()
        plan, error = None, None
        try:
            plan = planner.plan(*msg[1:])
        except Exception as exc:  # noqa: BLE001 - reported to the driver, which decides
            error = (type(exc).__name__, str(exc))
        if profiler is not None:
            profiler.disable()
        diag = plan.diagnostics if plan is not None else {}
        timings = {s: float(diag[s]) for s in (*STAGES, *OPTIONAL_STAGES) if s in diag}
        timings["planner_s"] = planner.last_latency_s
        _send(out, (plan, timings, error))
    if profiler is not None:
        import pstats

        with open(config["profile"], "w") as f:
            pstats.Stats(profiler, stream=f).sort_stats("cumulative").print_stats(40)
    return 0


class Worker:
    def __init__(self, spec: dict, config: dict):
        env = dict(os.environ)
        tree = Path(spec["tree"]) if spec["tree"] else ROOT
        env["PYTHONPATH"] = os.pathsep.join([str(tree), str(tree / "plugins"), env.get("PYTHONPATH", "")]).rstrip(
            os.pathsep)
        self.label = spec["label"]
        self.proc = subprocess.Popen([sys.executable, str(Path(__file__).resolve()), "--worker"], env=env,
                                     cwd=str(tree), stdin=subprocess.PIPE, stdout=subprocess.PIPE)
        self.send(config)
        self.info = self.receive()

    def send(self, obj: Any) -> None:
        _send(self.proc.stdin, obj)

    def receive(self) -> Any:
        try:
            return _receive(self.proc.stdout)
        except EOFError:
            raise SystemExit(f"latency: the worker of {self.label} stopped (its stderr is above)") from None

    def close(self) -> None:
        self.send(("stop",))
        self.proc.stdin.close()
        self.proc.wait()


def main() -> int:
    if "--worker" in sys.argv:
        return worker()
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--planner", action="append", help="SPEC (repeatable; module docstring); default jppd")
    ap.add_argument("--checkpoint")
    ap.add_argument("--scenario", default="scenarios/plaza_crossing.yaml")
    ap.add_argument("--cycles", type=int, default=200, help="timed cycles per planner")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--steps", type=int, default=10)
    ap.add_argument("--samples", type=int, default=16)
    ap.add_argument("--set", action="append", default=[], help="planner param key=value (YAML value), every planner")
    ap.add_argument("--profile", help="write a cProfile profile of each planner here (.LABEL appended with several)")
    ap.add_argument("--json", help="also write the figures as JSON here")
    args = ap.parse_args()

    import yaml

    sys.path.insert(0, str(ROOT))
    from jppd_core.config import ComponentSpec
    from jppd_core.errors import PlannerFailure
    from jppd_core.interfaces import Planner
    from jppd_core.loop import ClosedLoop, build_stack
    from jppd_core.registry import Registry
    from jppd_core.scenario_loading import load_scenario

    specs = [parse_spec(s) for s in (args.planner or ["jppd"])]
    labels = [s["label"] for s in specs]
    if len(set(labels)) != len(labels):
        raise SystemExit(f"latency: the planner labels must differ ({labels}); name them LABEL=TYPE")
    base: dict[str, Any] = {"steps": args.steps, "samples": args.samples, "threads": args.threads}
    if args.checkpoint:
        base["checkpoint"] = str(Path(args.checkpoint).resolve())
    for item in args.set:
        k, _, v = item.partition("=")
        base[k] = yaml.safe_load(v)
    scenario_path = str(Path(args.scenario).resolve())
    # short episodes: many different cycles quickly (the timing does not depend on the outcome)
    overrides = ["stack.safety_filter.type=cbf_qp", "episode.time_limit=8"]
    params = {s["label"]: {**base, **s["params"]} for s in specs}
    workers = []
    for s in specs:
        profile = (args.profile if len(specs) == 1 else f"{args.profile}.{s['label']}") if args.profile else None
        workers.append(Worker(s, {"type": s["type"], "params": params[s["label"]], "scenario": scenario_path,
                                  "overrides": overrides, "profile": profile}))

    rows = {lab: {r: [] for r in ROWS} for lab in labels}
    failures = {lab: 0 for lab in labels}
    turn = [0]

    class Interleaved(Planner):
        """The loop's planner: every worker plans each cycle (rotating order); the first one drives."""

        predicts_jointly = workers[0].info["predicts_jointly"]
        uses_predictions = workers[0].info["uses_predictions"]

        def reset(self, seed: int) -> None:
            for w in workers:
                w.send(("reset", seed))
                w.receive()

        def _plan(self, observation, tracks, forecast):
            k = turn[0] % len(workers)
            turn[0] += 1
            results = {}
            for w in workers[k:] + workers[:k]:
                w.send(("plan", observation, tracks, forecast))
                results[w.label] = w.receive()
            for lab, (_, timings, error) in results.items():
                if error is not None:
                    failures[lab] += 1
                    continue
                for r in ROWS:
                    if r in timings:
                        rows[lab][r].append(timings[r])
            plan, _, error = results[labels[0]]
            if error is not None:
                raise PlannerFailure(f"{labels[0]}: {error[0]}: {error[1]}")
            return plan

    scenario = load_scenario(scenario_path, overrides)
    stack = build_stack(scenario, Registry.load(), overrides={"planner": ComponentSpec(type="straight", params={})})
    stack.planner = Interleaved(stack.planner.context)
    loop = ClosedLoop(scenario, stack, compute_twin=False, keep_predictions=False)
    filter_s: list[float] = []
    loads: list[float] = []
    seed = 1000
    print(f"load average at start: {' '.join(f'{x:.2f}' for x in os.getloadavg())}", flush=True)
    while min(len(rows[lab]["planner_s"]) for lab in labels) < args.cycles + WARMUP:
        h = loop.run(seed)
        filter_s.extend(h.latencies["filter"].tolist())
        load = os.getloadavg()
        loads.append(load[0])
        done = ", ".join(f"{lab} {max(len(rows[lab]['planner_s']) - WARMUP, 0)}" for lab in labels)
        print(f"seed {seed}: {h.steps} cycles, load average {load[0]:.2f} {load[1]:.2f} {load[2]:.2f}; "
              f"timed so far: {done}", flush=True)
        seed += 1
    for w in workers:
        w.close()

    print()
    for s in specs:
        p = params[s["label"]]
        steps_txt = f"S={p['steps']}" + (f" predictor S={p.get('predictor_steps') or p['steps']}"
                                         if s["type"] == "blade_separate" else "")
        extra = {k: v for k, v in p.items() if k not in ("steps", "samples", "threads")}
        fails = f", {failures[s['label']]} failed cycles" if failures[s["label"]] else ""
        print(f"{s['label']}: {s['type']}{' @ ' + s['tree'] if s['tree'] else ''} {steps_txt} M={p['samples']} "
              f"threads={p['threads']}{' ' + json.dumps(extra) if extra else ''}{fails}")
    print(f"{args.cycles} cycles each (plaza_crossing, seeds 1000-{seed - 1}, interleaved cycle by cycle); "
          f"load average (1 min) after each episode: median {np.median(loads):.2f}, min {min(loads):.2f}, "
          f"max {max(loads):.2f}")
    width = max(16, *(len(lab) + 2 for lab in labels))
    header = "".join(f" {lab:>{width}s}" for lab in labels)
    rwidth = {lab: max(10, len(lab) + len(labels[0]) + 2) for lab in labels}
    ratio_hdr = "".join(f" {lab + '/' + labels[0]:>{rwidth[lab]}s}" for lab in labels[1:])
    print(f"{'stage [ms]':20s}{header}{ratio_hdr}   (median (p95); ratios of medians)")
    out: dict = {}
    for r in ROWS:
        cells, medians = [], []
        for lab in labels:
            x = np.array(rows[lab][r][WARMUP:WARMUP + args.cycles]) * 1e3
            if not len(x):
                cells.append(f" {'-':>{width}s}")
                medians.append(None)
                continue
            q = np.percentile(x, [50, 95, 99])
            out.setdefault(lab, {})[r] = {"median_ms": q[0], "p95_ms": q[1], "p99_ms": q[2]}
            cells.append(f" {f'{q[0]:.2f} ({q[1]:.2f})':>{width}s}")
            medians.append(q[0])
        if all(m is None for m in medians):
            continue
        ratios = "".join(f" {(f'{m / medians[0]:.3f}' if m is not None and medians[0] else '-'):>{rwidth[lab]}s}"
                         for lab, m in zip(labels[1:], medians[1:]))
        print(f"{r:20s}{''.join(cells)}{ratios}")
    f = np.array(filter_s) * 1e3
    cell = f"{np.median(f):.2f} ({np.percentile(f, 95):.2f})"
    print(f"{'filter_s':20s} {cell:>{width}s}   (the loop's, on {labels[0]}'s plans)")
    if args.json:
        out["filter_s"] = {"median_ms": float(np.median(f)), "p95_ms": float(np.percentile(f, 95))}
        out["meta"] = {"planners": [{**s, "params": params[s["label"]]} for s in specs], "cycles": args.cycles,
                       "seeds": [1000, seed - 1], "failed_cycles": failures, "load_average_episodes": loads,
                       "command": " ".join(sys.argv)}
        Path(args.json).write_text(json.dumps(out, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
