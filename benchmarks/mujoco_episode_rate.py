"""Control rate and real-time factor of a MuJoCo episode (issue 24 item 2, docs/simulator3d.md).

Plays one episode of ``scenarios/mujoco_arena.yaml`` (default: orca, 30 s simulated, no goal
stop) through ``ClosedLoop`` and prints cycles per wall second, the real-time factor (simulated
over wall seconds), the world's share of each cycle, and the load average before and after.

    OMP_NUM_THREADS=1 python benchmarks/mujoco_episode_rate.py [--planner orca] [--seconds 30] [--engine pymunk]
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

from jppd_core import config
from jppd_core.loop import ClosedLoop, build_stack
from jppd_core.registry import Registry
from jppd_core.scenario_loading import load_scenario

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default=str(ROOT / "scenarios" / "mujoco_arena.yaml"))
    ap.add_argument("--planner", default="orca")
    ap.add_argument("--seconds", type=float, default=30.0, help="simulated seconds (episode.time_limit)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--engine", choices=("mujoco", "pymunk"), default="mujoco",
                    help="pymunk: the same scenario on the 2D engine, for the cost beside it")
    args = ap.parse_args()
    sc = load_scenario(args.scenario)
    if args.engine == "pymunk":
        sc = sc.model_copy(update={"world": sc.world.model_copy(update={"engine": "pymunk", "mujoco": None})})
    # A goal tolerance of zero keeps the robot playing for the whole time limit (success needs 0 m).
    sc = sc.model_copy(update={"episode": sc.episode.model_copy(update={"time_limit": args.seconds,
                                                                         "goal_tolerance": 1e-9})})
    stack = build_stack(sc, Registry.load(), overrides={"planner": config.ComponentSpec(type=args.planner)})
    loop = ClosedLoop(sc, stack, compute_twin=False)
    load0 = os.getloadavg()
    loop.reset(args.seed)
    world, world_s, cycles = loop.world, 0.0, 0
    step = world.step

    def timed_step(*a, **k):  # the world's share of each cycle
        nonlocal world_s
        t = time.perf_counter()
        out = step(*a, **k)
        world_s += time.perf_counter() - t
        return out

    world.step = timed_step
    wall0, cpu0 = time.perf_counter(), time.process_time()
    while not loop.done:
        loop.step()
        cycles += 1
    wall, cpu = time.perf_counter() - wall0, time.process_time() - cpu0
    sim = cycles * sc.episode.control_period
    friction = f", wheel friction {world.wheel_friction:.3f}" if args.engine == "mujoco" else ""
    print(f"{sc.name} ({args.engine}) / {args.planner} / seed {args.seed}: {cycles} cycles, {sim:.1f} s simulated, "
          f"outcome {loop.history().outcome}{friction}")
    print(f"wall {wall:.2f} s (CPU {cpu:.2f} s): {cycles / wall:.1f} cycles/s, real-time factor {sim / wall:.2f} "
          f"(CPU-time RTF {sim / cpu:.2f}); world.step {1e3 * world_s / cycles:.2f} ms/cycle of "
          f"{1e3 * wall / cycles:.2f}")
    print(f"load average before {load0[0]:.2f} {load0[1]:.2f} {load0[2]:.2f}, after "
          + " ".join(f"{x:.2f}" for x in os.getloadavg()))


if __name__ == "__main__":
    main()
