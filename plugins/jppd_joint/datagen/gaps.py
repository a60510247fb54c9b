"""Procedurally varied corridors with gaps: so the planner learns to pass gaps, not three maps.

``gap_corridor(rng)`` draws one layout as ``--set`` overrides of ``scenarios/corridor_bottleneck.yaml``
(its three populations: oncoming walkers, one same-way walker, one service cart):

* a corridor 12-20 m long and 1.6-3.2 m wide (boundary walls);
* 1-3 narrowings at least 2.5 m apart, each one of: a box from either wall leaving a gap of
  0.8-1.4 m; a pillar (disc) with room on both sides; a cross wall with an opening of 0.9-1.5 m;
* 1-5 oncoming walkers spawning over 0-12 s at the far end, the same-way walker ahead of the
  robot, in half the layouts the cart at the far end; speed bands as the base file's.

Every gap is at least 0.8 m wide (a 0.3 m robot passes with 0.1 m to spare), so every layout is
passable for the robot alone; whether it passes with people in it is the point.
"""

from __future__ import annotations

from typing import Any

import numpy as np

MIN_GAP = 0.8  # [m]


def _narrowing(rng: np.random.Generator, x: float, width: float) -> tuple[list[dict], list[list]]:
    """(props, walls) of one narrowing centred at ``x`` [m] in a corridor ``width`` [m] wide."""
    kind = rng.choice(["box", "pillar", "cross_wall"], p=[0.5, 0.25, 0.25])
    if kind == "pillar" and width >= 2 * MIN_GAP + 0.4:
        r = float(rng.uniform(0.2, min(0.45, (width - 2 * MIN_GAP) / 2)))
        y = float(rng.uniform(MIN_GAP + r, width - MIN_GAP - r))
        return [{"shape": "disc", "center": [round(x, 3), round(y, 3)], "radius": round(r, 3)}], []
    gap = float(rng.uniform(MIN_GAP, min(1.4, width - 0.3)))
    if kind == "cross_wall":
        gap = float(rng.uniform(max(0.9, MIN_GAP), min(1.5, width - 0.3)))
        lo = float(rng.uniform(0.0, width - gap))
        walls = []
        if lo > 0.05:
            walls.append([[round(x, 3), 0.0], [round(x, 3), round(lo, 3)]])
        if lo + gap < width - 0.05:
            walls.append([[round(x, 3), round(lo + gap, 3)], [round(x, 3), round(width, 3)]])
        return [], walls
    length = float(rng.uniform(0.6, 1.8))
    depth = width - gap
    if rng.random() < 0.5:  # from the lower wall
        box = {"shape": "box", "min": [round(x - length / 2, 3), 0.0], "max": [round(x + length / 2, 3), round(depth, 3)]}
    else:
        box = {"shape": "box", "min": [round(x - length / 2, 3), round(width - depth, 3)],
               "max": [round(x + length / 2, 3), round(width, 3)]}
    return [box], []


def gap_corridor(rng: np.random.Generator) -> dict[str, Any]:
    """One random layout as ``--set`` key -> value overrides (see the module docstring)."""
    length = float(rng.uniform(12.0, 20.0))
    width = float(rng.uniform(1.6, 3.2))
    count = int(rng.integers(1, 4))
    xs: list[float] = []
    for _ in range(50):  # narrowings at least 2.5 m apart, clear of the start and goal areas
        if len(xs) == count:
            break
        x = float(rng.uniform(4.0, length - 4.0))
        if all(abs(x - o) >= 2.5 for o in xs):
            xs.append(x)
    props: list[dict] = []
    walls: list[list] = []
    for x in sorted(xs):
        p, w = _narrowing(rng, x, width)
        props += p
        walls += w
    y_lo, y_hi = 0.4, width - 0.4
    far = [round(length * 0.55, 3), round(length - 0.6, 3)]
    return {
        "name": "gap_corridor",
        "family": "gap_corridor",
        "world.size": [round(length, 3), round(width, 3)],
        "world.props": props,
        "world.walls": walls,
        "robot.start": {"rect": {"min": [0.6, y_lo], "max": [1.2, y_hi]}},
        "robot.goal": {"rect": {"min": [round(length - 1.2, 3), y_lo], "max": [round(length - 0.6, 3), y_hi]}},
        "robot.min_start_goal_distance": round(length - 4.0, 3),
        "participants.populations.0.count": int(rng.integers(1, 6)),
        "participants.populations.0.start": {"min": [far[0], y_lo], "max": [far[1], y_hi]},
        "participants.populations.0.goal": {"min": [0.4, y_lo], "max": [1.0, y_hi]},
        "participants.populations.1.start": {"min": [3.0, y_lo], "max": [round(min(6.0, length / 2), 3), y_hi]},
        "participants.populations.1.goal": {"min": [round(length - 1.0, 3), y_lo], "max": [round(length - 0.4, 3), y_hi]},
        "participants.populations.2.count": int(rng.random() < 0.5),  # the cart: half the layouts
        "participants.populations.2.start": {"min": [far[0], y_lo], "max": [far[1], y_hi]},
        "participants.populations.2.goal": {"min": [0.4, y_lo], "max": [1.0, y_hi]},
    }


__all__ = ["MIN_GAP", "gap_corridor"]
