"""Cost of the simulator per control cycle: the participants' whole decision step and the cycle.

The decision step is what the issue budgets (about 3 ms for 16 participants): perception (range,
field of view, line of sight) + preferred velocities + ORCA / social force. The cycle adds the
physics substeps with the swept clearance checks and the robot's sensing (LiDAR, detections).

    python benchmarks/world_step.py [--participants 16] [--cycles 300] [--warmup 20] [--old-tree DIR]

With ``--old-tree`` (a worktree of an older commit, e.g. ``git worktree add /tmp/jppd_old 7130cfb``)
the same measurement runs in a subprocess on that tree's simulator (its core first on
``PYTHONPATH``) right after this one, and the report adds old / new per stage.
"""

from __future__ import annotations

import os

for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[var] = "1"

import argparse  # noqa: E402
import json  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

from jppd_core.scenario_loading import load_scenario  # noqa: E402
from jppd_core.sim.world import World  # noqa: E402

PLAZA = Path(__file__).resolve().parents[1] / "scenarios" / "plaza_crossing.yaml"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--participants", type=int, default=16, help="reactive participants (plaza populations scaled)")
    parser.add_argument("--cycles", type=int, default=300)
    parser.add_argument("--warmup", type=int, default=20)
    parser.add_argument("--seed", type=int, default=1000)
    parser.add_argument("--old-tree", type=Path, default=None, help="worktree of the old commit to compare with")
    parser.add_argument("--json", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args()
    n = args.participants
    # The plaza's populations are 6 + 5 + 2 + 1 + 1; the first one takes the difference.
    if n < 9:
        parser.error("--participants must be at least 9 (the other plaza populations)")
    scenario = load_scenario(PLAZA, [f"participants.populations.0.count={n - 9}", "episode.time_limit=120"])
    world = World(scenario, args.seed)
    world.reset()
    while world.cycle < 0:
        world.step(np.zeros(2), 0.0)
    decide, cycle, sense = [], [], []
    heading = 1.0
    for k in range(args.warmup + args.cycles):
        if not 1.0 < world.robot_position[0] < scenario.world.size[0] - 1.0:
            heading = -heading  # cross the plaza back and forth
        snap_t = time.perf_counter()
        world._decide_participants()  # the decision step alone (step() repeats it)
        t1 = time.perf_counter()
        world.step(np.array([0.8 * heading, 0.0]), 0.0)
        t2 = time.perf_counter()
        world.observe()
        t3 = time.perf_counter()
        if k >= args.warmup:
            decide.append(t1 - snap_t)
            cycle.append(t2 - t1)
            sense.append(t3 - t2)
    active = int(world.active.sum())
    stages = {"decision step": decide, "world.step (decision + 10 substeps)": cycle,
              "observe (LiDAR 450 beams + detections)": sense}
    medians = {k: float(np.median(1e3 * np.asarray(v))) for k, v in stages.items()}
    if args.json:
        print(json.dumps(medians))
        return
    print(f"participants: {world.specs.count} ({active} active at the end), cycles: {args.cycles}, "
          f"threads: 1, load average: {os.getloadavg()[0]:.2f}")
    old = None
    if args.old_tree is not None:
        env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(args.old_tree), str(args.old_tree / "plugins")]))
        cmd = [sys.executable, str(Path(__file__).resolve()), "--participants", str(n), "--cycles", str(args.cycles),
               "--warmup", str(args.warmup), "--seed", str(args.seed), "--json"]
        res = subprocess.run(cmd, env=env, cwd="/", capture_output=True, text=True)
        if res.returncode != 0:
            sys.exit(f"world_step: the run on {args.old_tree} failed:\n{res.stderr[-3000:]}")
        old = json.loads(res.stdout.strip().splitlines()[-1])
        print(f"old tree: {args.old_tree} (load average after it: {os.getloadavg()[0]:.2f})")
    for name, xs in stages.items():
        ms = 1e3 * np.asarray(xs)
        line = f"{name:42s} median {np.median(ms):6.2f} ms   p95 {np.percentile(ms, 95):6.2f} ms"
        if old is not None:
            line += f"   old median {old[name]:6.2f} ms   old/new {old[name] / np.median(ms):5.2f}x"
        print(line)


if __name__ == "__main__":
    main()
