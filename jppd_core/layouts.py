"""Layout generators: a scenario whose geometry is drawn anew for each episode from its seed.

A scenario file with ``world.layout: {generator: gap_corridor, ...}`` is a template: for episode
seed ``s`` the generator draws the episode's geometry from the stream ``layout`` of ``s``
(``jppd_core.streams``: no other draw of the episode shifts), and ``episode_scenario(template, s)``
is the concrete scenario that episode plays. ``ClosedLoop.reset(s)`` and the counterfactual twin
build their world from it, so ``jppd run`` and ``jppd bench`` play one layout per episode seed, the
same one for every method and every rerun, and evaluation seeds 0-999 stay evaluation seeds.

Generator ``gap_corridor`` (params: ``config.GapCorridorLayout``; defaults in brackets):

* a corridor ``length`` [12-20] m long and ``width`` [1.6-3.2] m wide (boundary walls);
* ``narrowings`` [1-3] at least 2.5 m apart, each one of: a box from either wall leaving a gap of
  0.8-1.4 m; a pillar (disc) with room on both sides; a cross wall with an opening of 0.9-1.5 m;
* the template's first three populations play the oncoming walkers (``oncoming`` [1-5] of them,
  spawning at the far end), one walker the robot's way, and a cart at the far end in a share
  ``cart_share`` [0.5] of the layouts; their other settings (speeds, behaviours) are the template's.

It sets ``world.size``, ``world.props``, ``world.walls``, ``robot.start``, ``robot.goal``,
``robot.min_start_goal_distance`` and populations 0-2's ``start`` and ``goal`` and 0 and 2's
``count``; everything else comes from the template. Each narrowing leaves at least ``MIN_GAP``
(0.8 m), and ``episode_scenario`` redraws (from the same stream) any layout whose narrowings
together leave no way for a disc of ``MIN_GAP`` (less 1 mm of coordinate rounding) from the start
to the goal area (two boxes from opposite walls can overlap into a zigzag narrower than either gap:
3 in the first 200,000 raw draws; a 0.6 m disc still passes those).

``gap_corridor(rng)`` with default params is also the data campaign's ``gap_corridor`` family
(``jppd_joint.datagen``: the same draws, as ``--set`` overrides of ``corridor_bottleneck.yaml``).
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Any

import numpy as np

from jppd_core import config
from jppd_core.streams import stream

__all__ = ["MIN_GAP", "LAYOUT_CODE", "episode_scenario", "gap_corridor", "layout_digest", "layout_overrides",
           "layout_problems", "passable"]

MIN_GAP = 0.8  # [m] every narrowing leaves at least this (a 0.3 m robot passes with 0.1 m to spare)
PASS_RADIUS = MIN_GAP / 2 - 1e-3  # [m] the disc every layout lets through (coordinates are rounded to 1 mm)
MAX_DRAWS = 100  # draws per episode before giving up on a passable layout (about 1 in 60,000 needs two)
STREAM = "layout"
# sha256 (16 hex) of this file: part of the fingerprint of a scenario with a layout (suite.py), so
# a changed generator is another scenario to a resumed run or bench
LAYOUT_CODE = hashlib.sha256(Path(__file__).read_bytes()).hexdigest()[:16]
DEFAULT_GAP_CORRIDOR = config.GapCorridorLayout(generator="gap_corridor")
# the keys the generator sets that name the datagen family, not geometry: a template keeps its own
_IDENTITY_KEYS = ("name", "family")


# ----------------------------------------------------------------------------------- gap_corridor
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


def gap_corridor(rng: np.random.Generator, params: config.GapCorridorLayout | None = None) -> dict[str, Any]:
    """One raw layout as ``--set`` key -> value overrides of a corridor_bottleneck-like template.

    With ``params`` None (the defaults) these are exactly the data campaign's draws. The layout is
    not checked for the zigzag of two overlapping boxes (``episode_scenario`` redraws those).
    """
    p = params if params is not None else DEFAULT_GAP_CORRIDOR
    length = float(rng.uniform(*p.length))
    width = float(rng.uniform(*p.width))
    count = int(rng.integers(p.narrowings[0], p.narrowings[1] + 1))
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
        pr, w = _narrowing(rng, x, width)
        props += pr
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
        "participants.populations.0.count": int(rng.integers(p.oncoming[0], p.oncoming[1] + 1)),
        "participants.populations.0.start": {"min": [far[0], y_lo], "max": [far[1], y_hi]},
        "participants.populations.0.goal": {"min": [0.4, y_lo], "max": [1.0, y_hi]},
        "participants.populations.1.start": {"min": [3.0, y_lo], "max": [round(min(6.0, length / 2), 3), y_hi]},
        "participants.populations.1.goal": {"min": [round(length - 1.0, 3), y_lo], "max": [round(length - 0.4, 3), y_hi]},
        "participants.populations.2.count": int(rng.random() < p.cart_share),  # the cart: a share of layouts
        "participants.populations.2.start": {"min": [far[0], y_lo], "max": [far[1], y_hi]},
        "participants.populations.2.goal": {"min": [0.4, y_lo], "max": [1.0, y_hi]},
    }


def passable(world: config.World, start: np.ndarray, goal: np.ndarray, radius: float = PASS_RADIUS) -> bool:
    """Whether a disc of ``radius`` [m] gets from ``start`` to ``goal`` past the world's walls and props."""
    from jppd_core.scenario_geometry import static_map_of
    from jppd_core.shortest_path import shortest_path

    w, h = world.size
    return shortest_path(static_map_of(world), np.asarray(start, float), np.asarray(goal, float), radius,
                         (0.0, 0.0, float(w), float(h))) is not None


def _world_of(ov: dict[str, Any]) -> config.World:
    return config.World(size=ov["world.size"], props=ov["world.props"], walls=ov["world.walls"])


def _ends(ov: dict[str, Any]) -> tuple[np.ndarray, np.ndarray]:
    """The centres of the drawn robot start and goal rectangles."""
    s, g = ov["robot.start"]["rect"], ov["robot.goal"]["rect"]
    return ((np.array(s["min"]) + np.array(s["max"])) / 2, (np.array(g["min"]) + np.array(g["max"])) / 2)


# ------------------------------------------------------------------------------------- episodes
def layout_overrides(layout: config.GapCorridorLayout, episode_seed: int) -> dict[str, Any]:
    """The key -> value overrides of episode ``episode_seed``'s layout: the first passable draw of
    the episode's ``layout`` stream (``name`` and ``family`` are left to the template)."""
    rng = stream(episode_seed, STREAM)
    for _ in range(MAX_DRAWS):
        ov = gap_corridor(rng, layout)
        if passable(_world_of(ov), *_ends(ov)):
            return {k: v for k, v in ov.items() if k not in _IDENTITY_KEYS}
    raise RuntimeError(f"layout {layout.generator}: no passable layout in {MAX_DRAWS} draws of episode seed "
                       f"{episode_seed} (a bug in the generator)")


def _set(data: dict[str, Any], dotted: str, value: Any) -> None:
    *head, last = dotted.split(".")
    cur: Any = data
    for seg in head:
        cur = cur[int(seg)] if isinstance(cur, list) else cur[seg]
    if isinstance(cur, list):
        cur[int(last)] = value
    else:
        cur[last] = value


def _apply(template: config.Scenario, ov: dict[str, Any]) -> config.Scenario:
    data = template.model_dump(mode="json", by_alias=True, exclude={"world": {"layout"}})
    for key, value in ov.items():
        _set(data, key, value)
    return config.Scenario.model_validate(data)


def episode_scenario(scenario: config.Scenario, episode_seed: int) -> config.Scenario:
    """The scenario episode ``episode_seed`` plays: ``scenario`` itself without ``world.layout``,
    else the template with that episode's drawn layout (and no ``world.layout``)."""
    layout = scenario.world.layout
    if layout is None:
        return scenario
    key = (scenario.model_dump_json(), int(episode_seed))  # an episode asks 3-4 times (loop, twin, record, plot)
    hit = _EPISODES.get(key)
    if hit is None:
        while len(_EPISODES) >= _EPISODES_KEPT:
            _EPISODES.pop(next(iter(_EPISODES)))
        hit = _EPISODES[key] = _apply(scenario, layout_overrides(layout, int(episode_seed)))
    return hit


_EPISODES: dict[tuple[str, int], config.Scenario] = {}  # frozen scenarios, so shared safely
_EPISODES_KEPT = 8


def layout_digest(scenario: config.Scenario) -> str:
    """sha256 (16 hex) of a scenario's geometry (size, walls, props, robot regions): one per layout."""
    geometry = {"world": scenario.world.model_dump(mode="json", exclude={"layout"}),
                "start": scenario.robot.start.model_dump(mode="json"), "goal": scenario.robot.goal.model_dump(mode="json")}
    return hashlib.sha256(json.dumps(geometry, sort_keys=True).encode()).hexdigest()[:16]


# ------------------------------------------------------------------------------- template checks
PROBE_SEED = 2**40  # an episode seed no suite plays (suites use 200 s + e): the load-time probe draw

Problem = tuple[tuple[Any, ...], str, str]  # (key path, found, expected), as scenario_geometry's


def layout_problems(sc: config.Scenario) -> list[Problem]:
    """What keeps a template with ``world.layout`` from playing its layouts (empty when none).

    The generator needs populations 0-2 and a robot that fits its narrowest gap; and one probe
    layout (episode seed ``PROBE_SEED``) must make a scenario without geometry problems.
    """
    from jppd_core.scenario_geometry import geometry_problems

    layout = sc.world.layout
    if layout is None:
        return []
    out: list[Problem] = []
    pops = sc.participants.populations
    if len(pops) < 3:
        out.append((("participants", "populations"), f"{len(pops)} population(s) beside world.layout",
                    f"at least 3: {layout.generator} draws the oncoming walkers (0), the walker going the robot's "
                    f"way (1) and the cart (2)"))
    if sc.robot.radius >= MIN_GAP / 2:
        out.append((("robot", "radius"), f"{sc.robot.radius:g} m beside world.layout",
                    f"a radius below {MIN_GAP / 2:g} m ({layout.generator} leaves gaps of {MIN_GAP:g} m)"))
    if out:
        return out
    probe = episode_scenario(sc, PROBE_SEED)
    for path, found, expected in geometry_problems(probe):
        out.append((("world", "layout"), f"a drawn layout (episode seed {PROBE_SEED}) where {_path(path)} is {found}",
                    f"a template whose layouts are usable ({expected})"))
    return out


def _path(path: tuple[Any, ...]) -> str:
    return ".".join(str(p) for p in path)
