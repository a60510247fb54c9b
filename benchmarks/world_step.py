"""Cost of the simulator per control cycle: the participants' whole decision step and the cycle.

The decision step is what the issue budgets (about 3 ms for 16 participants): perception (range,
field of view, line of sight) + preferred velocities + ORCA / social force. The cycle adds the
physics substeps with the swept clearance checks and the robot's sensing (LiDAR, detections).
After the cycles, ``World.snapshot`` and ``World.restore`` (the data teacher's look-ahead) are
timed on the final state, one cycle apart.

    python benchmarks/world_step.py [--participants 16] [--cycles 300] [--warmup 20] [--old-tree DIR] [--repeats R]

With ``--old-tree`` (a worktree of an older commit, e.g. ``git worktree add /tmp/jppd_old 7130cfb``)
the same measurement runs in subprocesses on this tree's and on that tree's simulator (each one's
core first on ``PYTHONPATH``), alternating for ``--repeats`` rounds so that both see the same
load. Both play the same cycles bit for bit in every round, so per cycle the fastest round is the
one least disturbed by other work: the report gives per stage the median over cycles of that best
round ("best") beside the plain median over all cycles and rounds, for each tree and old / new, in
wall time and in CPU time (``time.process_time``).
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


def measure(args: argparse.Namespace) -> tuple[dict[str, list[float]], dict[str, list[float]], int, int]:
    """The stages' wall and CPU times [s] of one run in this process, and the participants
    (all, active at the end)."""
    n = args.participants
    scenario = load_scenario(PLAZA, [f"participants.populations.0.count={n - 9}", "episode.time_limit=120"])
    world = World(scenario, args.seed)
    world.reset()
    while world.cycle < 0:
        world.step(np.zeros(2), 0.0)
    names = ("decision step", "world.step (decision + 10 substeps)", "observe (LiDAR 450 beams + detections)",
             "World.snapshot", "World.restore")
    stages: dict[str, list[float]] = {k: [] for k in names}
    cpu: dict[str, list[float]] = {k: [] for k in names}

    def clock() -> tuple[float, float]:
        return time.perf_counter(), time.process_time()

    def add(name: str, a: tuple[float, float], b: tuple[float, float]) -> None:
        stages[name].append(b[0] - a[0])
        cpu[name].append(b[1] - a[1])

    heading = 1.0
    for k in range(args.warmup + args.cycles):
        if not 1.0 < world.robot_position[0] < scenario.world.size[0] - 1.0:
            heading = -heading  # cross the plaza back and forth
        t0 = clock()
        world._decide_participants()  # the decision step alone (step() repeats it)
        t1 = clock()
        world.step(np.array([0.8 * heading, 0.0]), 0.0)
        t2 = clock()
        world.observe()
        t3 = clock()
        if k >= args.warmup:
            add(names[0], t0, t1)
            add(names[1], t1, t2)
            add(names[2], t2, t3)
    active = int(world.active.sum())
    for k in range(max(5, args.cycles // 15)):  # as the data teacher uses them: a snapshot, a restore
        t0 = clock()
        snap = world.snapshot()
        t1 = clock()
        world.restore(snap)
        t2 = clock()
        add(names[3], t0, t1)
        add(names[4], t1, t2)
        world.step(np.array([0.8 * heading, 0.0]), 0.0)
    return stages, cpu, world.specs.count, active


def run_tree(tree: Path, args: argparse.Namespace) -> dict[str, list[float]]:
    """Times [ms] per stage and cycle of one run in a subprocess with ``tree`` first on PYTHONPATH."""
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(tree), str(tree / "plugins")]))
    cmd = [sys.executable, str(Path(__file__).resolve()), "--participants", str(args.participants),
           "--cycles", str(args.cycles), "--warmup", str(args.warmup), "--seed", str(args.seed), "--json"]
    res = subprocess.run(cmd, env=env, cwd="/", capture_output=True, text=True)
    if res.returncode != 0:
        sys.exit(f"world_step: the run on {tree} failed:\n{res.stderr[-3000:]}")
    out = json.loads(res.stdout.strip().splitlines()[-1])
    if Path(out.pop("tree")) != tree.resolve():
        sys.exit(f"world_step: asked for {tree} but another tree was imported")
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--participants", type=int, default=16, help="reactive participants (plaza populations scaled)")
    parser.add_argument("--cycles", type=int, default=300)
    parser.add_argument("--warmup", type=int, default=20)
    parser.add_argument("--seed", type=int, default=1000)
    parser.add_argument("--old-tree", type=Path, default=None, help="worktree of the old commit to compare with")
    parser.add_argument("--repeats", type=int, default=1, help="with --old-tree: alternating new/old rounds")
    parser.add_argument("--json", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args()
    # The plaza's populations are 6 + 5 + 2 + 1 + 1; the first one takes the difference.
    if args.participants < 9:
        parser.error("--participants must be at least 9 (the other plaza populations)")
    if args.json:
        import jppd_core

        stages, cpu, _, _ = measure(args)
        times = {k: (1e3 * np.asarray(v)).tolist() for k, v in stages.items()}
        times.update({f"cpu {k}": (1e3 * np.asarray(v)).tolist() for k, v in cpu.items()})
        print(json.dumps({"tree": str(Path(jppd_core.__file__).resolve().parents[1]), **times}))
        return
    if args.old_tree is None:
        stages, cpu, count, active = measure(args)
        print(f"participants: {count} ({active} active at the end), cycles: {args.cycles}, "
              f"threads: 1, load average: {os.getloadavg()[0]:.2f}")
        for name, xs in stages.items():
            ms = 1e3 * np.asarray(xs)
            print(f"{name:42s} median {np.median(ms):6.2f} ms   p95 {np.percentile(ms, 95):6.2f} ms   "
                  f"CPU median {np.median(1e3 * np.asarray(cpu[name])):6.2f} ms")
        return
    # Both trees in subprocesses, alternating, so that they see the same load.
    root = Path(__file__).resolve().parents[1]
    rounds: dict[str, list[dict[str, float]]] = {"new": [], "old": []}
    print(f"participants: {args.participants}, cycles: {args.cycles}, threads: 1, {args.repeats} round(s) "
          f"new/old alternating; old tree {args.old_tree}")
    for r in range(args.repeats):
        for name, tree in (("new", root), ("old", args.old_tree)):
            load0 = os.getloadavg()[0]
            rounds[name].append(run_tree(tree, args))
            print(f"  round {r + 1} {name}: load average {load0:.2f} -> {os.getloadavg()[0]:.2f}", flush=True)
    # Both trees play the same cycles bit for bit, round after round: the fastest of the rounds for
    # each cycle is the least disturbed by other load ("best"); "median" is over all cycles and rounds.
    print("per stage: median over cycles of each cycle's best round, then the median over all cycles and rounds")
    for stage in rounds["new"][0]:
        new_c, old_c = (np.array([x[stage] for x in rounds[t]]) for t in ("new", "old"))  # (rounds, cycles)
        best_n, best_o = float(np.median(new_c.min(axis=0))), float(np.median(old_c.min(axis=0)))
        med_n, med_o = float(np.median(new_c)), float(np.median(old_c))
        label = stage.replace("cpu ", "CPU time: ", 1) if stage.startswith("cpu ") else f"wall: {stage}"
        print(f"{label:52s} best: new {best_n:6.2f} ms  old {best_o:6.2f} ms  old/new {best_o / best_n:5.2f}x   "
              f"median: new {med_n:6.2f} ms  old {med_o:6.2f} ms  old/new {med_o / med_n:5.2f}x")


if __name__ == "__main__":
    main()
