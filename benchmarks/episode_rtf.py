"""Real-time factor of whole closed-loop episodes: simulated time over wall time, old tree vs new.

Everything an episode costs is inside the timed span: the robot-free warm-up, sensing (LiDAR,
detections), the participants, the stack (tracker, predictor, planner, filter), the
counterfactual twin and the metrics (``runner.episode_record``). Start-up is not: imports, the
plugin registry, building the stack and one untimed warm-up episode (first-call costs).
Simulated time is the robot episode's length (t = 0 to its end: success, collision or timeout).

Scene: ``plaza_crossing`` with N participants (the first population takes N - 9), the chosen
planner, the scenario's stack otherwise. Episode seeds ``200 * seed + e`` as ``jppd run``.

    python benchmarks/episode_rtf.py --participants 16 --episodes 5 --old-tree /tmp/jppd_old

With ``--old-tree`` (a ``git worktree add /tmp/jppd_old 7130cfb``) each tree runs in its own
subprocess with that tree first on ``PYTHONPATH`` (core and plugins), alternating new/old for
``--repeats`` rounds so that both see the same machine load; the report gives each round and the
median new/old speed-up. Threads are pinned to 1. CPU time (``time.process_time``) is printed beside
wall time: on a shared machine it is the nearer of the two to what one idle core would take.
"""

from __future__ import annotations

import os

for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[var] = "1"

import argparse  # noqa: E402
import json  # noqa: E402
import statistics  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def worker(args: argparse.Namespace) -> None:
    """Play the episodes in this process (the tree on sys.path) and print one JSON line."""
    from jppd_core.loop import ClosedLoop, build_stack
    from jppd_core.registry import default_registry
    from jppd_core.runner import episode_record
    from jppd_core.scenario_loading import load_scenario
    from jppd_core.streams import episode_seed as derive_seed

    import jppd_core
    from jppd_core import config

    plaza = ROOT / "scenarios" / "plaza_crossing.yaml"
    sets = [f"participants.populations.0.count={args.participants - 9}"]
    scenario = load_scenario(plaza, sets)
    registry = default_registry()
    same = scenario.stack.planner.type == args.planner  # as `jppd run --planner`
    planner = config.ComponentSpec(type=args.planner, params=scenario.stack.planner.params if same else {})
    stack = build_stack(scenario, registry, overrides={"planner": planner})
    loop = ClosedLoop(scenario, stack)
    stride = scenario.seeds.episode_stride
    loop.run(derive_seed(args.seed + 1, 0, stride))  # untimed: first-call costs
    episodes = []
    for e in range(args.episodes):
        es = derive_seed(args.seed, e, stride)
        t0, c0 = time.perf_counter(), time.process_time()
        history = loop.run(es)
        record = episode_record(history, scenario, args.seed, e)
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        sim = float(history.times[-1] - history.times[0])
        episodes.append({"episode_seed": es, "sim_s": sim, "wall_s": wall, "cpu_s": cpu, "outcome": history.outcome, "success": record.get("success")})
    sim = sum(e["sim_s"] for e in episodes)
    wall = sum(e["wall_s"] for e in episodes)
    cpu = sum(e["cpu_s"] for e in episodes)
    print(json.dumps({"tree": str(Path(jppd_core.__file__).resolve().parents[1]), "sim_s": sim, "wall_s": wall,
                      "cpu_s": cpu, "rtf": sim / wall, "rtf_cpu": sim / cpu, "episodes": episodes}))


def run_tree(tree: Path, args: argparse.Namespace) -> dict:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(tree), str(tree / "plugins")])
    cmd = [sys.executable, str(Path(__file__).resolve()), "--worker", "--participants", str(args.participants),
           "--episodes", str(args.episodes), "--seed", str(args.seed), "--planner", args.planner]
    res = subprocess.run(cmd, env=env, cwd="/", capture_output=True, text=True)
    if res.returncode != 0:
        sys.exit(f"episode_rtf: the run in {tree} failed:\n{res.stderr[-3000:]}")
    out = json.loads(res.stdout.strip().splitlines()[-1])
    if Path(out["tree"]) != tree.resolve():
        sys.exit(f"episode_rtf: asked for {tree} but {out['tree']} was imported")
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--participants", type=int, default=16, help="participants (>= 9)")
    parser.add_argument("--episodes", type=int, default=5, help="timed episodes per round")
    parser.add_argument("--seed", type=int, default=0, help="suite seed (episode seeds 200 s + e)")
    parser.add_argument("--planner", default="orca")
    parser.add_argument("--old-tree", type=Path, default=None, help="worktree of the old commit to compare with")
    parser.add_argument("--repeats", type=int, default=1, help="alternating new/old rounds")
    parser.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.participants < 9:
        parser.error("--participants must be at least 9 (the other plaza populations)")
    if args.worker:
        worker(args)
        return
    trees = [("new", ROOT)] + ([("old", args.old_tree)] if args.old_tree is not None else [])
    rounds: dict[str, list[dict]] = {name: [] for name, _ in trees}
    print(f"plaza_crossing, {args.participants} participants, planner {args.planner}, {args.episodes} episodes "
          f"(suite seed {args.seed}) per round, threads 1, {os.cpu_count()} cores")
    for r in range(args.repeats):
        for name, tree in trees:
            load0 = os.getloadavg()[0]
            out = run_tree(tree, args)
            out["load"] = (load0, os.getloadavg()[0])
            rounds[name].append(out)
            outcomes = ",".join(e["outcome"][0] for e in out["episodes"])
            print(f"round {r + 1} {name:3s}: {out['sim_s']:7.1f} s simulated in {out['wall_s']:7.2f} s wall "
                  f"({out['cpu_s']:.2f} s CPU): RTF {out['rtf']:6.2f}x wall, {out['rtf_cpu']:6.2f}x CPU  "
                  f"(outcomes {outcomes}; load average {out['load'][0]:.2f} -> "
                  f"{out['load'][1]:.2f})  [{out['tree']}]", flush=True)
    for name, _ in trees:
        print(f"{name}: median RTF {statistics.median(o['rtf'] for o in rounds[name]):.2f}x wall, "
              f"{statistics.median(o['rtf_cpu'] for o in rounds[name]):.2f}x CPU over {args.repeats} round(s)")
    if args.old_tree is not None:
        # Both ratios: on a machine shared with other work, wall time is mostly the other work's
        # share of the cores, and CPU time is the nearer to what one idle core would take.
        for clock, key in (("wall", "rtf"), ("CPU", "rtf_cpu")):
            ratios = [n[key] / o[key] for n, o in zip(rounds["new"], rounds["old"])]
            print(f"new/old ({clock}): median {statistics.median(ratios):.2f}x (per round: "
                  + ", ".join(f"{x:.2f}" for x in ratios) + ")")
        print(f"load average at the end {os.getloadavg()[0]:.2f} ({os.cpu_count()} cores)")


if __name__ == "__main__":
    main()
