"""Bit-identity of whole episodes between this tree and an older one (a simulator speed-up's proof).

Plays closed-loop episodes (the robot run, its counterfactual twin and every recorded array:
``history_digest`` over each field of ``EpisodeHistory`` but the wall-clock latencies) and
teacher-like world segments (``World.step`` driven toward the goal with a snapshot, a branch,
``restore`` and a replay: every step's facts and the participants' states), in one subprocess
per tree with that tree first on ``PYTHONPATH``, and compares field by field.

    git worktree add /tmp/jppd_base HEAD          # before the change
    python benchmarks/sim_identity.py --old-tree /tmp/jppd_base [--seeds 3] [--planner orca]

Cases: plaza_crossing, corridor_bottleneck and blind_corner (``--seeds`` episodes each, the
scenario's stack with the ``--planner``), plaza_crossing with 64 participants and with a unicycle
robot, random_dynamic (scripted obstacles) and ethucy_replay (recorded pedestrians; the data from
../shared/data/ethucy beside the repository, skipped when absent), then the world segments at 16
and 64 participants. Exit status 1 when anything differs.
"""

from __future__ import annotations

import os

for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[var] = "1"

import argparse  # noqa: E402
import hashlib  # noqa: E402
import json  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def _digest(value) -> str:
    """``jppd_core.history.history_digest``'s hashing, of any value: written out here because this
    function also runs in the older tree, which may predate the one in history.py."""
    import numpy as np

    m = hashlib.sha256()

    def feed(v) -> None:
        if isinstance(v, np.ndarray):
            m.update(str((v.shape, v.dtype)).encode())
            m.update(np.ascontiguousarray(v).tobytes())
        elif isinstance(v, dict):
            for k in sorted(v, key=str):
                m.update(repr(k).encode())
                feed(v[k])
        elif isinstance(v, (list, tuple)):
            m.update(b"[")
            for x in v:
                feed(x)
            m.update(b"]")
        elif hasattr(v, "__dict__"):
            feed(vars(v))
        else:
            m.update(repr(v).encode())

    feed(value)
    return m.hexdigest()[:16]


def _episodes(args: argparse.Namespace) -> dict[str, dict[str, str]]:
    from jppd_core import config
    from jppd_core.loop import ClosedLoop, build_stack
    from jppd_core.registry import default_registry
    from jppd_core.scenario_loading import load_scenario
    from jppd_core.streams import episode_seed as derive_seed

    registry = default_registry()
    cases = [(name, [], args.seeds) for name in ("plaza_crossing", "corridor_bottleneck", "blind_corner")]
    ethucy = ROOT.parent / "shared" / "data" / "ethucy"
    cases += [("plaza_crossing", ["participants.populations.0.count=55"], 2),
              ("plaza_crossing", ["robot.kinematics=unicycle"], 1), ("random_dynamic", [], 1),
              ("ethucy_replay", [f"participants.recorded.data_dir={ethucy}"], 1)]
    out: dict[str, dict[str, str]] = {}
    for name, sets, seeds in cases:
        try:
            scenario = load_scenario(ROOT / "scenarios" / f"{name}.yaml", sets)
            same = scenario.stack.planner.type == args.planner
            planner = config.ComponentSpec(type=args.planner, params=scenario.stack.planner.params if same else {})
            loop = ClosedLoop(scenario, build_stack(scenario, registry, overrides={"planner": planner}))
        except Exception as exc:  # e.g. the recorded data set is not on this machine
            out[f"{name}{sets}"] = {"skipped": type(exc).__name__}
            continue
        for e in range(seeds):
            es = derive_seed(0, e, scenario.seeds.episode_stride)
            h = loop.run(es)
            fields = {k: _digest(v) for k, v in vars(h).items() if k != "latencies"}
            fields["outcome"] = h.outcome
            fields["steps"] = str(h.steps)
            out[f"{name}{sets} seed {es}"] = fields
    return out


def _segments() -> dict[str, dict[str, str]]:
    """World segments as the data teacher uses them: drive, snapshot, branch, restore, replay."""
    import numpy as np

    from jppd_core.scenario_loading import load_scenario
    from jppd_core.sim.world import World

    out = {}
    for n in (16, 64):
        sc = load_scenario(ROOT / "scenarios" / "plaza_crossing.yaml",
                           [f"participants.populations.0.count={n - 9}", "episode.time_limit=60"])
        w = World(sc, 1000 + n)
        w.reset()
        log: dict[str, list] = {}

        def drive(tag: str, steps: int, sign: float = 1.0) -> None:
            rows = log.setdefault(tag, [])
            for _ in range(steps):
                d = w.route.goal - w.robot_position
                facts = w.step(sign * 0.8 * d / max(float(np.hypot(*d)), 1e-9), 0.1 * sign)
                rows.append([facts, w.participant_positions(), w.participant_velocities(), w.active.copy(),
                             w.robot_position, w.robot_velocity, w.robot_heading, w.decided_velocities.copy()])
                w.observe()

        drive("warm-up and drive", sc.episode.history_steps + 40)
        snap = w.snapshot()
        drive("branch a", 30, -1.0)
        w.restore(snap)
        drive("branch b", 30)
        w.restore(snap)
        drive("branch b again", 30)
        out[f"world segments, {n} participants"] = {k: _digest(v) for k, v in log.items()}
    return out


def worker(args: argparse.Namespace) -> None:
    import jppd_core

    t0 = time.perf_counter()
    result = {"tree": str(Path(jppd_core.__file__).resolve().parents[1]), **_episodes(args), **_segments()}
    result["wall_s"] = time.perf_counter() - t0
    print(json.dumps(result))


def run_tree(tree: Path, args: argparse.Namespace) -> dict:
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(tree), str(tree / "plugins")]))
    cmd = [sys.executable, str(Path(__file__).resolve()), "--worker", "--seeds", str(args.seeds),
           "--planner", args.planner]
    res = subprocess.run(cmd, env=env, cwd="/", capture_output=True, text=True)
    if res.returncode != 0:
        sys.exit(f"sim_identity: the run in {tree} failed:\n{res.stderr[-3000:]}")
    out = json.loads(res.stdout.strip().splitlines()[-1])
    if Path(out["tree"]) != tree.resolve():
        sys.exit(f"sim_identity: asked for {tree} but {out['tree']} was imported")
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--old-tree", type=Path, required=False, help="worktree of the old commit")
    parser.add_argument("--seeds", type=int, default=3, help="episodes per scenario")
    parser.add_argument("--planner", default="orca")
    parser.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.worker:
        worker(args)
        return
    if args.old_tree is None:
        parser.error("--old-tree is required")
    new, old = run_tree(ROOT, args), run_tree(args.old_tree, args)
    differ = 0
    for key in [k for k in new if k not in ("tree", "wall_s")]:
        a, b = new[key], old.get(key, {})
        if "skipped" in a or "skipped" in b:
            print(f"{key}: skipped ({a.get('skipped') or b.get('skipped')})")
            continue
        bad = sorted(f for f in set(a) | set(b) if a.get(f) != b.get(f))
        differ += bool(bad)
        info = f" ({a['outcome']}, {a['steps']} steps)" if "outcome" in a else ""
        print(f"{key}{info}: {len(a)} fields, " + ("identical" if not bad else "DIFFER: " + ", ".join(bad)))
    print(f"new {new['wall_s']:.1f} s, old {old['wall_s']:.1f} s wall; load average {os.getloadavg()[0]:.2f}")
    print("all identical" if not differ else f"{differ} case(s) differ")
    sys.exit(1 if differ else 0)


if __name__ == "__main__":
    main()
