"""Are the scenarios genuinely interactive? The check behind the scenario design.

For each shared-space family it plays episodes with the ``straight`` planner (which ignores
everyone) and counts: episodes in which some participant comes within 1.5 m of the robot's
straight start-goal segment, and episodes that end in a collision with a participant (walls do
not count). ``python -m jppd_core.interactivity`` prints the table; a test asserts the figures.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import numpy as np

from jppd_core.loop import ClosedLoop, build_stack
from jppd_core.scenario_loading import load_scenario
from jppd_core.sim.geometry import point_segment_distance
from jppd_core.streams import episode_seed

SHARED_SPACE = ("corridor_bottleneck", "blind_corner", "plaza_crossing")
NEAR_PATH_M = 1.5


def check_family(scenario_path: Path, episodes: int, seed: int, registry: Any) -> dict[str, Any]:
    """Play ``episodes`` episodes with ``straight``; count near-path and participant collisions."""
    from jppd_core import config

    scenario = load_scenario(scenario_path)
    stack = build_stack(scenario, registry, overrides={"planner": config.ComponentSpec(type="straight")})
    loop = ClosedLoop(scenario, stack, compute_twin=False, keep_predictions=False)
    near, hits = 0, 0
    for e in range(episodes):
        h = loop.run(episode_seed(seed, e, scenario.seeds.episode_stride))
        p = h.participants.positions[h.participants.active]
        if len(p):
            d = point_segment_distance(p, h.start[None], h.goal[None])
            near += bool(np.min(d) <= NEAR_PATH_M)
        hits += bool(h.outcome == "collision" and (h.collision_with or "").startswith("participant"))
    return {"family": scenario.family, "episodes": episodes, "near_path": near,
            "near_path_share": near / episodes, "participant_collisions": hits,
            "participant_collision_share": hits / episodes}


def main(argv: list[str] | None = None) -> int:
    from jppd_core.registry import Registry

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenarios", default="scenarios", help="folder with the family YAML files")
    parser.add_argument("--episodes", type=int, default=20)
    # Scenario design is tuned on episode seeds >= 1000 (seed 5 x stride 200), never on 0-999.
    parser.add_argument("--seed", type=int, default=5)
    args = parser.parse_args(argv)
    registry = Registry.load()
    rows = [check_family(Path(args.scenarios) / f"{f}.yaml", args.episodes, args.seed, registry) for f in SHARED_SPACE]
    print(f"{'family':22s} {'near path':>10s} {'straight hits people':>21s}")
    for r in rows:
        print(f"{r['family']:22s} {r['near_path_share']:9.0%} {r['participant_collision_share']:20.0%}"
              f"   (n={r['episodes']})")
    print(json.dumps(rows))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
