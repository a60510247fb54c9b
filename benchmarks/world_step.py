"""Cost of the simulator per control cycle: the participants' whole decision step and the cycle.

The decision step is what the issue budgets (about 3 ms for 16 participants): perception (range,
field of view, line of sight) + preferred velocities + ORCA / social force. The cycle adds the
physics substeps with the swept clearance checks and the robot's sensing (LiDAR, detections).

    python benchmarks/world_step.py [--participants 16] [--cycles 300] [--warmup 20]
"""

from __future__ import annotations

import os

for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[var] = "1"

import argparse  # noqa: E402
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
    print(f"participants: {world.specs.count} ({active} active at the end), cycles: {args.cycles}, "
          f"threads: 1, load average: {os.getloadavg()[0]:.2f}")
    for name, xs in (("decision step", decide), ("world.step (decision + 10 substeps)", cycle), ("observe (LiDAR 450 beams + detections)", sense)):
        ms = 1e3 * np.asarray(xs)
        print(f"{name:42s} median {np.median(ms):6.2f} ms   p95 {np.percentile(ms, 95):6.2f} ms")


if __name__ == "__main__":
    main()
