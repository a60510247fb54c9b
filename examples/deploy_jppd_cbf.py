"""A CBF-filtered JPPD receding-horizon loop, driven cycle by cycle as a deployment drives it.

    python examples/deploy_jppd_cbf.py [--scenario scenarios/jppd_cbf_deployment.yaml] [--seed 1000]
                                       [--plugins joint,cbf,kalman] [--set KEY=VALUE ...]

A deployment loads only the plugins its configuration lists (SAFETY.md rule 8): ``--plugins``
names them (the built-in plugin always loads), every other installed entry point is skipped
unimported, and a stack component that no listed plugin provides is refused before anything runs.

Each control period, ``ClosedLoop.step()``: sense (LiDAR + odometry; the simulator stands in for
the robot) -> track (Kalman filter on LiDAR clusters) -> plan (JPPD: M joint samples of the
robot's and the people's futures, DSPG-guided, risk-aware selection) -> filter (CBF-QP: the
closest command that keeps every barrier) -> watchdogs -> actuate the first segment -> replan.
It is the one control cycle (``jppd_core.cycle.ControlCycle.step``) that ``jppd run`` and
``jppd bench`` play, with every watchdog and fallback of ``jppd_core.watchdogs``; this file only
reads each cycle's ``StepResult`` (command, filter status, latencies, events) as it comes. A
runtime against a robot calls ``ControlCycle.step(observation)`` with the observations of its
transport instead.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

from jppd_core import errors
from jppd_core.loop import ClosedLoop, StepResult, build_stack
from jppd_core.registry import Registry
from jppd_core.scenario_loading import load_scenario

ROOT = Path(__file__).resolve().parents[1]
DEPLOY_PLUGINS = ("joint", "cbf", "kalman")  # jppd, cbf_qp, kalman; the rest is built in


def deployment_registry(scenario, plugins: tuple[str, ...]) -> Registry:
    """A registry of the built-in plugin and ``plugins`` only; every stack component must be there.

    Raises:
        errors.UserError: a component of the scenario's stack that none of them provides.
    """
    registry = Registry.load(allow=list(plugins))
    missing = []
    for kind in ("tracker", "predictor", "planner", "guidance", "safety_filter"):
        name = getattr(scenario.stack, kind).type
        if name not in registry.names(kind):
            missing.append(f"stack.{kind}.type: {name!r} is provided by none of the listed plugins "
                           f"({', '.join(plugins) or 'none'} and the built-in one); expected it in --plugins")
    if missing:
        raise errors.UserError(missing)
    return registry


def drive(loop: ClosedLoop, seed: int, out=sys.stdout) -> list[StepResult]:
    """Play episode ``seed`` through ``loop.step()``, printing one line per second and every
    watchdog or fallback as it fires; the steps' results, in order."""
    loop.reset(seed)
    steps: list[StepResult] = []
    while not loop.done:
        r = loop.step()
        steps.append(r)
        for e in r.events:
            print(f"  t={e.t:5.1f} s {e.kind}{': ' + e.detail if e.detail else ''}", file=out)
        world = loop.world
        if world is not None and world.cycle % 10 == 0:
            speed = float(np.linalg.norm(world.robot_velocity))
            print(f"  t={world.time:5.1f} s  speed {speed:4.2f} m/s  tracks {r.tracks.count:2d}  filter {r.status:9s}"
                  f"  plan {r.latencies.planner * 1e3:6.1f} ms  filter {r.latencies.filter * 1e3:5.2f} ms", file=out)
    return steps


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default=str(ROOT / "scenarios" / "jppd_cbf_deployment.yaml"))
    ap.add_argument("--seed", type=int, default=1000, help="episode seed (>= 1000: not an evaluation seed)")
    ap.add_argument("--plugins", default=",".join(DEPLOY_PLUGINS),
                    help="the only plugins to load besides the built-in one (comma-separated entry point names)")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="scenario override, as for jppd run (e.g. episode.time_limit=5)")
    args = ap.parse_args(argv)

    try:
        scenario = load_scenario(args.scenario, args.set)
        registry = deployment_registry(scenario, tuple(p for p in args.plugins.split(",") if p))
    except errors.UserError as exc:
        print("\n".join(exc.lines), file=sys.stderr)
        return 2
    print(f"plugins loaded: {', '.join(sorted(registry.loaded))}; skipped: {', '.join(sorted(registry.skipped)) or 'none'}",
          file=sys.stderr)
    stack = build_stack(scenario, registry)
    loop = ClosedLoop(scenario, stack, compute_twin=False, keep_predictions=False)
    print(f"{scenario.name}: seed {args.seed}, planner {stack.planner_name}, tracker {stack.tracker_name}, "
          f"filter {scenario.stack.safety_filter.type}; one line per second")
    steps = drive(loop, args.seed)
    status_counts: dict[str, int] = {}
    for r in steps:
        status_counts[r.status] = status_counts.get(r.status, 0) + 1
    plan_ms = [r.latencies.planner * 1e3 for r in steps]
    filter_ms = [r.latencies.filter * 1e3 for r in steps]
    outcome = steps[-1].outcome if steps else "timeout"
    t_end = loop.world.time if loop.world is not None else 0.0
    print(f"outcome: {outcome} after {t_end:.1f} s, {len(steps)} cycles; filter statuses {status_counts}")
    if steps:
        print(f"planner latency median {np.median(plan_ms):.1f} ms (p95 {np.percentile(plan_ms, 95):.1f}); "
              f"filter median {np.median(filter_ms):.2f} ms (p95 {np.percentile(filter_ms, 95):.2f})")
    return 0 if outcome != "collision" else 1


if __name__ == "__main__":
    t0 = time.perf_counter()
    rc = main()
    print(f"wall time {time.perf_counter() - t0:.1f} s")
    sys.exit(rc)
