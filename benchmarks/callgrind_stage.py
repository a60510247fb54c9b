"""Instructions per simulator stage, counted by valgrind's callgrind: a measure no other load moves.

Sets up the ``world_step.py`` scene (plaza_crossing, N participants, episode seed 1000, warm-up,
10 cycles driving), then runs one stage K times. The instructions of the stage are the total of a
run with K repetitions minus that of a run with K = 0, over K; run it under callgrind for each
tree (its core first on ``PYTHONPATH``):

    for K in 0 40; do PYTHONHASHSEED=0 PYTHONPATH=TREE:TREE/plugins valgrind --tool=callgrind \\
        --cache-sim=no --callgrind-out-file=/dev/null python benchmarks/callgrind_stage.py 16 $K step \\
        2>&1 | grep Collected; done

Stages: ``step`` (``World.step``: decision and 10 substeps), ``decide`` (the decision step
alone), ``observe``, ``snapshot``, ``restore`` (of one snapshot, repeatedly). Under callgrind a run
takes one to three minutes, mostly the imports and the set-up that K = 0 subtracts again.
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")

import sys  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

from jppd_core.scenario_loading import load_scenario  # noqa: E402
from jppd_core.sim.world import World  # noqa: E402

PLAZA = Path(__file__).resolve().parents[1] / "scenarios" / "plaza_crossing.yaml"


def main() -> None:
    n, k, stage = int(sys.argv[1]), int(sys.argv[2]), sys.argv[3]
    scenario = load_scenario(PLAZA, [f"participants.populations.0.count={n - 9}", "episode.time_limit=120"])
    world = World(scenario, 1000)
    world.reset()
    while world.cycle < 0:
        world.step(np.zeros(2), 0.0)
    for _ in range(10):
        world.step(np.array([0.8, 0.0]), 0.0)
    snap = world.snapshot()
    run = {"step": lambda: world.step(np.array([0.8, 0.0]), 0.0), "decide": world._decide_participants,
           "observe": world.observe, "snapshot": world.snapshot, "restore": lambda: world.restore(snap)}[stage]
    for _ in range(k):
        run()


if __name__ == "__main__":
    main()
