"""A CBF-filtered JPPD receding-horizon loop, written out as a deployment runs it.

    python examples/deploy_jppd_cbf.py [--scenario scenarios/jppd_cbf_deployment.yaml] [--seed 1000]
                                       [--plugins joint,cbf,kalman]

A deployment loads only the plugins its configuration lists (SAFETY.md rule 8): ``--plugins``
names them (the built-in plugin always loads), every other installed entry point is skipped
unimported, and a stack component that no listed plugin provides is refused before anything runs.

Each control period: sense (LiDAR + odometry; the simulator stands in for the robot) -> track
(Kalman filter on LiDAR clusters) -> plan (JPPD: M joint samples of the robot's and the people's
futures, DSPG-guided, risk-aware selection) -> filter (CBF-QP: the closest command that keeps
every barrier) -> actuate the first segment -> replan. Watchdogs brake on stale perception, a
planner failure brakes (the declared fallback) and nothing non-finite reaches the actuators.
``jppd_core.loop.ClosedLoop`` runs the same cycle with full recording; this file shows it bare.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

from jppd_core import errors
from jppd_core.interfaces import FilterInput, GuidanceContext
from jppd_core.loop import build_stack
from jppd_core.registry import Registry
from jppd_core.scenario_loading import load_scenario
from jppd_core.sim.world import World
from jppd_core.streams import stream_int
from jppd_core.types import Command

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


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default=str(ROOT / "scenarios" / "jppd_cbf_deployment.yaml"))
    ap.add_argument("--seed", type=int, default=1000, help="episode seed (>= 1000: not an evaluation seed)")
    ap.add_argument("--plugins", default=",".join(DEPLOY_PLUGINS),
                    help="the only plugins to load besides the built-in one (comma-separated entry point names)")
    args = ap.parse_args()

    scenario = load_scenario(args.scenario)
    try:
        registry = deployment_registry(scenario, tuple(p for p in args.plugins.split(",") if p))
    except errors.UserError as exc:
        print("\n".join(exc.lines), file=sys.stderr)
        return 2
    print(f"plugins loaded: {', '.join(sorted(registry.loaded))}; skipped: {', '.join(sorted(registry.skipped)) or 'none'}",
          file=sys.stderr)
    stack = build_stack(scenario, registry)
    for kind, comp in stack.components().items():
        comp.reset(stream_int(args.seed, f"component/{kind}"))
    world = World(scenario, args.seed, mode="robot")
    world.reset()
    ep = scenario.episode
    tracks = None
    while world.cycle < 0:  # robot-free warm-up: the tracker builds histories
        tracks = stack.tracker.update(world.observe())
        world.step(np.zeros(2), 0.0)

    status_counts: dict[str, int] = {}
    plan_ms, filter_ms = [], []
    outcome = "timeout"
    print(f"{scenario.name}: seed {args.seed}, planner {stack.planner_name}, tracker {stack.tracker_name}, "
          f"filter cbf_qp; one line per second")
    while world.time < world.time_limit - 1e-9:
        t = world.time
        obs = world.observe()  # planning frame: robot at the origin
        tracks = stack.tracker.update(obs)
        stack.guidance.prepare(GuidanceContext(stamp=t, tracks=tracks, static_map=obs.static_map,
                                               robot_radius=scenario.robot.radius, dt=ep.control_period, scan=obs.scan))
        try:
            plan = stack.planner.plan(obs, tracks, None)
            nominal = plan.command
        except errors.ComponentFailure as exc:  # declared planner failure: brake, keep going
            print(f"  t={t:5.1f} s planner failure ({exc.kind}): brake")
            plan, nominal = None, Command.stop()
        result = stack.safety_filter.filter(FilterInput(obs, tracks, nominal, plan))
        command = result.command
        if t - tracks.stamp > ep.stale_timeout + 1e-9:  # watchdog: perception too old
            command = Command.stop()
        if not command.is_finite():
            command = Command.stop()
        status_counts[result.status] = status_counts.get(result.status, 0) + 1
        plan_ms.append(stack.planner.last_latency_s * 1e3)
        filter_ms.append(stack.safety_filter.last_latency_s * 1e3)
        facts = world.step(obs.frame.vectors_to_world(np.array([command.vx, command.vy])), command.yaw_rate)
        if world.cycle % 10 == 0:
            speed = float(np.linalg.norm(world.robot_velocity))
            print(f"  t={world.time:5.1f} s  speed {speed:4.2f} m/s  tracks {tracks.count:2d}  filter {result.status:9s}"
                  f"  plan {plan_ms[-1]:6.1f} ms  filter {filter_ms[-1]:5.2f} ms")
        clear = facts["min_clearance"]
        if (clear.size and float(np.min(clear)) < 0.0) or facts["min_static_clearance"] < 0.0:
            outcome = "collision"
            break
        if np.linalg.norm(world.robot_position - world.route.goal) <= ep.goal_tolerance:
            outcome = "success"
            break
    cycles = sum(status_counts.values())
    print(f"outcome: {outcome} after {world.time:.1f} s, {cycles} cycles; filter statuses {status_counts}")
    print(f"planner latency median {np.median(plan_ms):.1f} ms (p95 {np.percentile(plan_ms, 95):.1f}); "
          f"filter median {np.median(filter_ms):.2f} ms (p95 {np.percentile(filter_ms, 95):.2f})")
    return 0 if outcome != "collision" else 1


if __name__ == "__main__":
    t0 = time.perf_counter()
    rc = main()
    print(f"wall time {time.perf_counter() - t0:.1f} s")
    sys.exit(rc)
