"""``jppd deploy CONFIG`` / ``jppd sim-serve CONFIG`` / ``jppd replay LOG.mcap`` (docs/deploy.md)."""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from jppd_core import errors


def add_parsers(sub: Any) -> None:
    dep = sub.add_parser("deploy", help="run a scenario's stack against a robot (default: the in-process simulator)")
    dep.add_argument("config", help="deploy YAML (a scenario plus topics/frames/transport), or a scenario YAML")
    dep.add_argument("--transport", choices=("sim", "ros2"), help="robot side: sim (in process) or ros2 (Cyclone DDS)")
    dep.add_argument("--mode", choices=("realtime", "lockstep"), help="realtime deadlines, or wait for each input")
    dep.add_argument("--log", help="write every cycle to this .mcap file")
    dep.add_argument("--seed", type=int, help="component streams (and the simulated episode)")
    dep.add_argument("--max-cycles", type=int, help="stop after this many control cycles")
    dep.add_argument("--input-timeout", type=float, default=30.0,
                     help="[s] stop when nothing arrived for this long (default 30)")
    dep.add_argument("--json", help="write the run's report (counts, overruns, latencies, commands) to this file")
    dep.add_argument("--set", action="append", metavar="KEY=VALUE", help="scenario override (repeatable)")
    dep.set_defaults(func=cmd_deploy)
    srv = sub.add_parser("sim-serve", help="play the robot side of a scenario over ROS 2 (scans, odometry, goal out; "
                                           "cmd_vel in)")
    srv.add_argument("config", help="the same deploy or scenario YAML as jppd deploy")
    srv.add_argument("--mode", choices=("realtime", "lockstep"), help="lockstep: wait for each command")
    srv.add_argument("--seed", type=int)
    srv.add_argument("--json", help="write the episode's outcome and transport latencies to this file")
    srv.add_argument("--drop-sensors", metavar="START[:CYCLES]",
                     help="sensor-side fault (realtime): publish no scan, odometry, pose or goal from cycle START "
                          "(0: the first) for CYCLES cycles (default: to the end); the world keeps stepping")
    srv.add_argument("--set", action="append", metavar="KEY=VALUE")
    srv.set_defaults(func=cmd_sim_serve)
    rep = sub.add_parser("replay", help="feed a deployment log's inputs through its stack; report differing commands")
    rep.add_argument("log", help="a .mcap written by jppd deploy --log")
    rep.add_argument("--tolerance", type=float, default=1e-9, help="[m/s, rad/s] largest difference counted equal")
    rep.add_argument("--json", help="write the comparison to this file")
    rep.set_defaults(func=cmd_replay)


def build(dc: Any) -> tuple[Any, Any, Any]:
    """(stack, ControlCycle, ObservationBuilder) of a deploy config."""
    from jppd_core.cycle import ControlCycle
    from jppd_core.deploy.messages import ObservationBuilder
    from jppd_core.layouts import episode_scenario
    from jppd_core.loop import build_stack
    from jppd_core.registry import Registry
    from jppd_core.sim.layout import build_static_map

    sc = dc.scenario
    registry = Registry.load(allow=list(dc.plugins) if dc.plugins is not None else None)
    if dc.plugins is not None:
        missing = [f"{dc.path}: stack.{kind}.type: {getattr(sc.stack, kind).type!r} is provided by none of the listed "
                   f"plugins ({', '.join(dc.plugins) or 'none'} and the built-in one); expected it in plugins"
                   for kind in ("tracker", "predictor", "planner", "guidance", "safety_filter")
                   if getattr(sc.stack, kind).type not in registry.names(kind)]
        if missing:
            raise errors.ConfigError(missing)
    stack = build_stack(sc, registry)
    cycle = ControlCycle(sc, stack)
    static_map = build_static_map(episode_scenario(sc, dc.seed).world)
    builder = ObservationBuilder(static_map, sc.robot.kinematics, sc.episode.goal_tolerance, sc.episode.stale_timeout)
    return stack, cycle, builder


def _config(args: argparse.Namespace) -> Any:
    from jppd_core.deploy.config import load_deploy

    cli = {"transport": getattr(args, "transport", None), "mode": args.mode, "seed": args.seed,
           "log": getattr(args, "log", None), "max_cycles": getattr(args, "max_cycles", None)}
    return load_deploy(args.config, tuple(args.set or ()), **cli)


def run_deploy(dc: Any, out: Any = None, input_timeout_s: float = 30.0) -> dict[str, Any]:
    """Play one deployment; its report as a dict (what --json writes)."""
    out = out if out is not None else sys.stderr
    from jppd_core.deploy.robot_sim import RobotSim
    from jppd_core.deploy.runtime import Runtime, SimTransport, latency_summary

    stack, cycle, builder = build(dc)
    ep = dc.scenario.episode
    sim = None
    if dc.transport == "sim":
        sim = RobotSim(dc.scenario, dc.seed, dc.frames)
        transport = SimTransport(sim, lockstep=dc.lockstep, realtime_period=None if dc.lockstep else ep.control_period)
        transport.lockstep = True if dc.lockstep else False
    else:
        from jppd_core.deploy.dds import DeployNode

        transport = DeployNode(dc)
    log = None
    if dc.log:
        from jppd_core.deploy.mcap_log import McapLog

        log = McapLog(dc.log, dc)
    rt = Runtime(cycle, builder, transport, ep.control_period, ep.history_steps, dc.seed, dc.goal, log,
                 dc.frames.map, dc.frames.odom, dc.frames.scan, input_timeout_s=input_timeout_s)
    print(f"{dc.scenario.name}: deploy over {dc.transport} ({dc.mode}), planner {stack.planner_name}, "
          f"tracker {stack.tracker_name}, filter {dc.scenario.stack.safety_filter.type}, "
          f"period {ep.control_period * 1e3:.0f} ms{', log ' + dc.log if dc.log else ''}", file=out)
    t0 = time.perf_counter()
    try:
        report = rt.run(dc.max_cycles)
    finally:
        transport.close()
    steps = [k for k in report.ticks if k.step is not None]
    summary = {
        "scenario": dc.scenario.name, "transport": dc.transport, "mode": dc.mode, "seed": dc.seed,
        "outcome": report.outcome, "cycles": len(report.ticks), "steps": report.steps,
        "wall_s": time.perf_counter() - t0,
        "counts": dict(sorted(report.counts.items())), "overruns_by_stage": dict(sorted(report.overruns.items())),
        "cycle_events": _event_counts(steps),
        "step_latency": latency_summary([k.cycle_s for k in steps]),
        "planner_latency": latency_summary([k.step.latencies.planner for k in steps]),
        "late_step_latency": latency_summary([c for c, _ in report.late]),  # finished past the deadline, not sent
        "late_planner_latency": latency_summary([p for _, p in report.late]),
        "commands": [[k.heartbeat, k.stamp, k.twist.vx, k.twist.vy, k.twist.wz, k.source] for k in report.ticks],
    }
    if sim is not None:
        summary["min_clearance_m"] = None if not np.isfinite(sim.min_clearance) else sim.min_clearance
        summary["min_static_clearance_m"] = (None if not np.isfinite(sim.min_static_clearance)
                                             else sim.min_static_clearance)
    if hasattr(transport, "latency_report"):
        summary["transport"] = dc.transport
        summary["transport_latency"] = transport.latency_report()
    return summary


def _event_counts(ticks: list[Any]) -> dict[str, int]:
    counts: dict[str, int] = {}
    for k in ticks:
        for e in k.step.events:
            counts[e.kind] = counts.get(e.kind, 0) + 1
    return dict(sorted(counts.items()))


def cmd_deploy(args: argparse.Namespace) -> int:
    dc = _config(args)
    summary = run_deploy(dc, input_timeout_s=args.input_timeout)
    lat = summary["step_latency"]
    print(f"outcome: {summary['outcome']} after {summary['cycles']} cycles ({summary['steps']} steps); "
          f"step median {lat.get('median_ms', float('nan')):.1f} ms, p95 {lat.get('p95_ms', float('nan')):.1f} ms; "
          f"overruns {summary['overruns_by_stage'] or 'none'}; runtime counts {summary['counts'] or 'none'}; "
          f"cycle events {summary['cycle_events'] or 'none'}")
    if "transport_latency" in summary:
        print(f"transport latency (robot side -> runtime): {summary['transport_latency']}")
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(summary, indent=1))
    return 0 if summary["outcome"] != "collision" else 1


def parse_drop(text: str | None, lockstep: bool) -> tuple[int, int | None] | None:
    """``--drop-sensors START[:CYCLES]`` as (start, cycles or None); one line per problem."""
    if text is None:
        return None
    problems = []
    start, _, count = text.partition(":")
    ok = start.isdigit() and (count == "" or (count.isdigit() and int(count) > 0))
    if not ok:
        problems.append(f"--drop-sensors: found {text!r}; expected START[:CYCLES], START >= 0 and CYCLES >= 1 "
                        f"(control cycles of the robot side)")
    if lockstep:
        problems.append("--drop-sensors: found mode lockstep; expected --mode realtime (in lockstep both sides "
                        "would wait for each other forever)")
    if problems:
        raise errors.UserError(problems)
    return int(start), (int(count) if count else None)


def cmd_sim_serve(args: argparse.Namespace) -> int:
    from jppd_core.deploy.dds import serve

    dc = _config(args)
    summary = serve(dc, drop_sensors=parse_drop(args.drop_sensors, dc.lockstep))
    print(f"sim-serve: {summary['outcome']} after {summary['cycles']} cycles; command latency {summary['latency']}"
          f"{'; fault ' + str(summary['fault']) if 'fault' in summary else ''}")
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(summary, indent=1))
    return 0


def cmd_replay(args: argparse.Namespace) -> int:
    from jppd_core.deploy.replay import replay

    result = replay(args.log, args.tolerance)
    print(f"replay {args.log}: {result['steps']} steps, {result['differ']} commands differ by more than "
          f"{args.tolerance:g} (largest {result['max_abs_diff']:.3g}){'; first at heartbeat ' + str(result['first_differ']) if result['differ'] else ''}")
    for line in result.get("notes", []):
        print(line, file=sys.stderr)
    if args.json:
        Path(args.json).write_text(json.dumps(result, indent=1))
    if result.get("truncated_at") is not None:
        return 2
    return 0 if result["differ"] == 0 else 1
