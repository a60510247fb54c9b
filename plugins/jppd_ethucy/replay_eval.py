"""Closed-loop replay sweep: one episode per (recording start time, planner) of a replay scenario.

``python -m jppd_ethucy.replay_eval --data DIR [--scenario scenarios/ethucy_replay.yaml]
[--scenes students003,students001] --start-times 20,60 --planners orca,mpc_cv,jppd@mmd --out rows.jsonl``
appends one JSON row per episode (resumable: rows already in ``--out`` are skipped). The recorded
people are the same for every planner at one (scene, start time) (they cannot react), so rows are
paired by it.

``jppd@<regime>`` is the native JPPD planner under a training regime (``native_regimes``):
``jppd@zero_shot`` is the shipped ``jppd.pt``; ``jppd@mmd`` and ``jppd@finetune`` load the
correction trained on the training scenes of the split whose test scenes hold the replayed scene
(UNIV for students001/students003), so the replayed people were never trained on.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from jppd_core import config
from jppd_core.errors import UserError
from jppd_core.loop import ClosedLoop, build_stack
from jppd_core.metrics import episode_metrics
from jppd_core.registry import Registry
from jppd_core.scenario_loading import load_scenario
from jppd_core.sim.recorded import load_recording

from .loader import ANNOTATION_PERIOD_S, SPLITS, split_files
from .native_regimes import planner_checkpoint

START_CLEARANCE_M = 0.1  # [m] edge-to-edge margin around the robot's start at t = 0
KEYS = ("success", "collision", "robot_at_fault", "time_to_goal_s", "min_clearance_m", "near_misses",
        "blockage_s", "induced_deviation_m", "pred_min_ade_m", "pred_mean_ade_m")


def planner_spec(name: str, data_dir: str | Path, scene: str) -> config.ComponentSpec:
    """``orca`` -> that planner; ``jppd@<regime>`` -> ``jppd`` with the regime's native checkpoint."""
    if "@" not in name:
        return config.ComponentSpec(type=name)
    model, _, regime = name.partition("@")
    if model != "jppd":
        raise UserError(f"--planners {name}: only jppd has training regimes (jppd@zero_shot|mmd|finetune)")
    split = next((s for s, tests in SPLITS.items() if scene in tests), None)
    if split is None:
        raise UserError(f"--planners {name}: {scene} is no split's test scene, so no training fold excludes it")
    _, train_files = split_files(data_dir, split)
    train = [load_recording(f, ANNOTATION_PERIOD_S) for f in train_files]
    return config.ComponentSpec(type="jppd", params={"checkpoint": str(planner_checkpoint(regime, train))})


def run_one(sc: config.Scenario, registry: Registry, planner: str | config.ComponentSpec, episode_seed: int = 0) -> dict:
    """Metrics of one replay episode with ``planner`` replacing the scenario's planner."""
    spec = planner if isinstance(planner, config.ComponentSpec) else config.ComponentSpec(type=planner)
    stack = build_stack(sc, registry, overrides={"planner": spec})
    loop = ClosedLoop(sc, stack)
    h = loop.run(episode_seed)
    # A recorded person within reach of the robot's start at t = 0 makes the episode degenerate:
    # the recording cannot be made to keep the start clear, so the row is flagged, not dropped.
    world = loop.world
    pos, _, act = world.recorded.state(0.0)
    reach = sc.robot.radius + sc.participants.recorded.radius + START_CLEARANCE_M
    occupied = bool(np.any(act & (np.linalg.norm(pos - world.route.start, axis=1) < reach)))
    m = episode_metrics(h, sc.metrics)
    return {k: m[k] for k in KEYS} | {
        "collision_time_s": h.collision_time, "collision_with": h.collision_with,
        "people": int(h.participants.active.any(axis=0).sum()),  # ever present during the episode
        "people_max": int(h.participants.active.sum(axis=1).max()),  # present at once
        "start_occupied": occupied,
        # tracks beyond the network's N_max slots, summed over the cycles (JPPD planners; None for others)
        "dropped_agents": getattr(stack.planner, "counts", {}).get("dropped_agents"),
    }


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m jppd_ethucy.replay_eval")
    p.add_argument("--data", required=True, help="ETH/UCY data directory")
    p.add_argument("--scenario", default="scenarios/ethucy_replay.yaml")
    p.add_argument("--scenes", default=None, help="comma-separated recorded scenes (default: the scenario's)")
    p.add_argument("--start-times", default="20", help="comma-separated recording start times [s]")
    p.add_argument("--planners", default="orca")
    p.add_argument("--out", type=Path, required=True)
    args = p.parse_args(argv)
    registry = Registry.load()
    done = set()
    if args.out.exists():
        for line in args.out.read_text().splitlines():
            r = json.loads(line)
            done.add((r.get("scene"), r["start_time"], r["planner"]))
    try:
        return _sweep(args, registry, done)
    except UserError as exc:  # a bad scenario, data directory or checkpoint: one line each, exit 2
        print("\n".join(exc.lines), file=sys.stderr)
        return 2


def _sweep(args: argparse.Namespace, registry: Registry, done: set) -> int:
    default_scene = load_scenario(args.scenario, [f"participants.recorded.data_dir={args.data}"]).participants.recorded.scene
    scenes = args.scenes.split(",") if args.scenes else [default_scene]
    specs = {(s, n): planner_spec(n, args.data, s) for s in scenes for n in args.planners.split(",")}
    for scene in scenes:
        for t0 in [float(x) for x in args.start_times.split(",")]:
            sc = load_scenario(args.scenario, [f"participants.recorded.start_time={t0}",
                                               f"participants.recorded.data_dir={args.data}",
                                               f"participants.recorded.scene={scene}"])
            for planner in args.planners.split(","):
                if (scene, t0, planner) in done:
                    continue
                row = {"scene": scene, "start_time": t0, "planner": planner} | run_one(sc, registry, specs[scene, planner])
                with args.out.open("a") as f:
                    f.write(json.dumps(row) + "\n")
                print(json.dumps(row), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
