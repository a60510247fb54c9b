"""world.layout: geometry drawn per episode from its seed (jppd_core/layouts.py, scenarios/gap_corridor.yaml)."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np
import pytest
from scipy import ndimage

from jppd_core import config
from jppd_core.cli import main
from jppd_core.layouts import (
    MIN_GAP,
    PASS_RADIUS,
    episode_scenario,
    gap_corridor,
    layout_digest,
    layout_overrides,
    passable,
)
from jppd_core.loop import ClosedLoop, build_stack, simulate_participants
from jppd_core.registry import Registry
from jppd_core.runner import episode_record
from jppd_core.scenario_geometry import geometry_problems
from jppd_core.scenario_loading import load_scenario
from jppd_core.suite import load_suite, scenario_fingerprint

ROOT = Path(__file__).resolve().parents[1]
GAP = ROOT / "scenarios" / "gap_corridor.yaml"
SEEDS = range(1000, 1060)  # tuning-range episode seeds: nothing here looks at evaluation seeds 0-999


@pytest.fixture(scope="module")
def template() -> config.Scenario:
    return load_scenario(GAP)


def _h(x: object) -> str:
    return hashlib.sha256(json.dumps(x, sort_keys=True).encode()).hexdigest()[:16]


# ----------------------------------------------------------------------------- one layout per seed
def test_same_seed_same_layout_other_seeds_other_layouts(template: config.Scenario) -> None:
    a = [episode_scenario(template, s) for s in SEEDS]
    b = [episode_scenario(template, s) for s in SEEDS]
    assert a == b  # the same seed draws the same scenario, whatever was drawn in between
    assert episode_scenario(template, 1003) == a[3]
    digests = [layout_digest(sc) for sc in a]
    assert len(set(digests)) == len(digests)
    sizes = {tuple(sc.world.size) for sc in a}
    assert len(sizes) == len(a)
    assert {len(sc.world.props) + len(sc.world.walls) for sc in a} >= {1, 2, 3}
    assert {sc.participants.populations[2].count for sc in a} == {0, 1}  # the cart in some layouts
    for sc in a:  # the drawn scenario is concrete, and keeps the template's identity and settings
        assert sc.world.layout is None and sc.name == "gap_corridor" and sc.family == "gap_corridor"
        assert sc.robot.radius == template.robot.radius and sc.episode == template.episode
        assert episode_scenario(sc, 7) is sc


def test_scenario_without_layout_is_its_own_episode_scenario() -> None:
    sc = load_scenario(ROOT / "scenarios" / "corridor_bottleneck.yaml")
    assert episode_scenario(sc, 3) is sc


def test_layout_stream_shifts_no_other_draw(template: config.Scenario) -> None:
    # the layout has its own stream: a fixed layout (the drawn scenario, layout removed) plays the
    # very same episode as the template does
    seed = 1007
    concrete = episode_scenario(template, seed)
    twin_t = simulate_participants(template, seed, until=3.0)
    twin_c = simulate_participants(concrete, seed, until=3.0)
    assert np.array_equal(twin_t.positions, twin_c.positions) and np.array_equal(twin_t.active, twin_c.active)


def test_closed_loop_plays_the_drawn_layout_and_records_it(template: config.Scenario) -> None:
    sc = load_scenario(GAP, ["episode.time_limit=1.5"])
    loop = ClosedLoop(sc, build_stack(sc, Registry.load()))
    seen = {}
    for seed in (1001, 1002, 1001):
        h = loop.run(seed)
        drawn = episode_scenario(sc, seed)
        assert tuple(loop.world.scenario.world.size) == tuple(drawn.world.size)
        rect = drawn.robot.start.rect
        assert rect.min[0] <= h.start[0] <= rect.max[0] and rect.min[1] <= h.start[1] <= rect.max[1]
        rec = episode_record(h, sc, 0, 0)
        assert rec["layout"]["digest"] == layout_digest(drawn)
        assert rec["layout"]["size"] == list(drawn.world.size)
        seen.setdefault(seed, []).append((rec["layout"]["digest"], h.start.tolist(), h.goal.tolist()))
    assert seen[1001][0] == seen[1001][1] and seen[1001][0][0] != seen[1002][0][0]
    # and a scenario without a layout records no "layout" key (its records are as before)
    plain = load_scenario(ROOT / "scenarios" / "corridor_bottleneck.yaml", ["episode.time_limit=0.5"])
    h = ClosedLoop(plain, build_stack(plain, Registry.load())).run(1001)
    assert "layout" not in episode_record(h, plain, 0, 0)


# ---------------------------------------------------------------------------------- passability
def _free_grid(world: config.World, r: float, cell: float = 0.02) -> tuple[np.ndarray, float]:
    """Cells whose centre a disc of radius ``r`` can occupy: an independent, brute-force check."""
    w, h = world.size
    xs = (np.arange(int(np.ceil(w / cell))) + 0.5) * cell
    ys = (np.arange(int(np.ceil(h / cell))) + 0.5) * cell
    px, py = np.meshgrid(xs, ys, indexing="ij")
    free = (px >= r) & (px <= w - r) & (py >= r) & (py <= h - r)
    for prop in world.props:
        if isinstance(prop, config.DiscProp):
            free &= np.hypot(px - prop.center[0], py - prop.center[1]) >= prop.radius + r
        else:
            (x0, y0), (x1, y1) = prop.min, prop.max
            dx = np.maximum(np.maximum(x0 - px, px - x1), 0.0)
            dy = np.maximum(np.maximum(y0 - py, py - y1), 0.0)
            free &= np.hypot(dx, dy) >= r
    for (ax, ay), (bx, by) in world.walls:
        a, b = np.array([ax, ay]), np.array([bx, by])
        d = b - a
        t = np.clip(((px - ax) * d[0] + (py - ay) * d[1]) / max(float(d @ d), 1e-12), 0.0, 1.0)
        free &= np.hypot(px - (ax + t * d[0]), py - (ay + t * d[1])) >= r
    return free, cell


def _grid_passable(world: config.World, start: tuple[float, float], goal: tuple[float, float], r: float) -> bool:
    free, cell = _free_grid(world, r)
    labels, _ = ndimage.label(free)
    s = labels[int(start[0] / cell), int(start[1] / cell)]
    g = labels[int(goal[0] / cell), int(goal[1] / cell)]
    return bool(s) and s == g


def _centre(region: config.Region) -> tuple[float, float]:
    return ((region.rect.min[0] + region.rect.max[0]) / 2, (region.rect.min[1] + region.rect.max[1]) / 2)


def test_every_layout_leaves_a_min_gap_way_and_a_free_start_and_goal(template: config.Scenario) -> None:
    # the grid check is conservative by one cell's diagonal (shrink the disc by it)
    r = PASS_RADIUS - 0.015
    for seed in range(1000, 1040):
        sc = episode_scenario(template, seed)
        start, goal = _centre(sc.robot.start), _centre(sc.robot.goal)
        assert _grid_passable(sc.world, start, goal, r), seed
        assert geometry_problems(sc) == [], seed  # every robot start/goal point fits and joins the other end
        for region in (sc.robot.start, sc.robot.goal):  # the rectangles are wholly clear for the robot's disc
            world = sc.world.model_copy(update={"size": sc.world.size})
            free, cell = _free_grid(world, sc.robot.radius)
            lo, hi = region.rect.min, region.rect.max
            i0, i1 = int(np.ceil(lo[0] / cell)), int(hi[0] / cell)
            j0, j1 = int(np.ceil(lo[1] / cell)), int(hi[1] / cell)
            assert free[i0:i1, j0:j1].all(), seed


def test_a_zigzag_narrower_than_min_gap_is_redrawn() -> None:
    # two boxes from opposite walls overlapping in y, 0.756 m apart: each gap >= 0.8 m, the way between
    # them is not (a raw draw of the datagen stream; 3 in the first 200,000 raw draws look like this)
    raw = gap_corridor(np.random.default_rng([131158, 0x6A7]))
    world = config.World(size=raw["world.size"], props=raw["world.props"], walls=raw["world.walls"])
    s, g = raw["robot.start"]["rect"], raw["robot.goal"]["rect"]
    start = ((s["min"][0] + s["max"][0]) / 2, (s["min"][1] + s["max"][1]) / 2)
    goal = ((g["min"][0] + g["max"][0]) / 2, (g["min"][1] + g["max"][1]) / 2)
    assert not passable(world, np.array(start), np.array(goal))
    assert not _grid_passable(world, start, goal, MIN_GAP / 2 - 0.005)
    assert _grid_passable(world, start, goal, 0.3)  # a 0.6 m disc still gets through
    assert passable(world, np.array(start), np.array(goal), radius=0.3)


def test_layout_params_shape_the_family(template: config.Scenario) -> None:
    sc = load_scenario(GAP, ["world.layout.length=[14,14]", "world.layout.width=[2.0,2.0]",
                             "world.layout.narrowings=[0,0]", "world.layout.oncoming=[4,4]",
                             "world.layout.cart_share=1"])
    for seed in (1000, 1001):
        ep = episode_scenario(sc, seed)
        assert tuple(ep.world.size) == (14.0, 2.0) and not ep.world.props and not ep.world.walls
        assert ep.participants.populations[0].count == 4 and ep.participants.populations[2].count == 1
    assert scenario_fingerprint(sc) != scenario_fingerprint(template)  # the params are part of its identity


# ------------------------------------------------------------------------------------ bad input
def _validate(capsys, *sets: str, file: Path = GAP) -> tuple[int, list[str]]:
    args = ["validate"]
    for s in sets:
        args += ["--set", s]
    rc = main([*args, str(file)])
    return rc, [ln for ln in capsys.readouterr().err.splitlines() if ln.strip()]


def test_bad_layout_params_exit_2_one_line_each(capsys) -> None:
    rc, lines = _validate(capsys, "world.layout.generator=maze", "world.layout.length=[5,20]",
                          "world.layout.width=[3,2]", "world.layout.cart_share=2")
    assert rc == 2 and len(lines) == 4, lines
    assert all(ln.startswith(f"{GAP}: world.layout.") for ln in lines)
    text = "\n".join(lines)
    assert "world.layout.generator: found 'maze'" in text and "expected one of: gap_corridor" in text
    assert "world.layout.length.0: found 5" in text and "a number from 10 to 60" in text
    assert "world.layout.width: found [3.0, 2.0]" in text and "low <= high" in text
    assert "world.layout.cart_share: found 2" in text and "from 0 to 1" in text
    rc, lines = _validate(capsys, "world.layout.narrowings=3", "world.layout.oncoming=[1,2.5]")
    assert rc == 2 and len(lines) == 2, lines
    assert "world.layout.narrowings: found 3" in lines[0] and "a list of 2 integers from 0 to 10" in lines[0]
    assert "world.layout.oncoming.1: found 2.5" in lines[1]
    rc, lines = _validate(capsys, "world.layout.bogus=1")
    assert rc == 2 and len(lines) == 1 and "unknown key 'bogus' in world.layout" in lines[0]
    assert "known keys: generator, length, width, narrowings, oncoming, cart_share" in lines[0]


def test_templates_the_generator_cannot_use_exit_2(capsys, tmp_path: Path) -> None:
    rc, lines = _validate(capsys, "world.props=[{shape: disc, center: [5, 1], radius: 0.2}]")
    assert rc == 2 and len(lines) == 1 and "world.props: " in lines[0]
    assert "expected no props beside world.layout" in lines[0]
    rc, lines = _validate(capsys, "robot.radius=0.45", "participants.populations=[]")
    assert rc == 2 and len(lines) == 2, lines
    assert any("participants.populations: found 0 population(s)" in ln and "at least 3" in ln for ln in lines)
    assert any("robot.radius: found 0.45 m" in ln and "below 0.4 m" in ln for ln in lines)
    bad = tmp_path / "bad.yaml"  # in a file: lines name the file and the line
    bad.write_text("name: x\nfamily: x\nworld:\n  size: [16, 2.4]\n"
                   "  layout: {generator: gap_corridor, width: [1.0, 9], narrowings: 3}\n"
                   "robot: {start: {fixed: [1, 1]}, goal: {fixed: [14, 1]}}\n")
    rc, lines = _validate(capsys, file=bad)
    assert rc == 2 and len(lines) == 3, lines
    assert all(ln.startswith(f"{bad}: world.layout.") and "(line 5)" in ln for ln in lines)
    out = tmp_path / "out"
    assert main(["run", str(GAP), "--set", "world.layout.width=[1,2]", "--out", str(out)]) == 2
    assert "world.layout.width.0: found 1" in capsys.readouterr().err and not (out / "episodes.jsonl").exists()


# -------------------------------------------------------------------------- suites and identity
def test_gap_family_suite_loads_and_fingerprints_without_layout_are_unchanged() -> None:
    suite = load_suite(ROOT / "scenarios" / "suites" / "gap_family.yaml")
    assert [f.label for f in suite.families] == ["gap_corridor"]
    assert suite.families[0].scenario.world.layout is not None
    # a scenario without world.layout hashes as before the key existed (committed records resume)
    run = json.loads((ROOT / "docs" / "results" / "records" / "smoke" / "run.json").read_text())
    fam = run["families"]["plaza_crossing"]
    plaza = load_scenario(ROOT / "scenarios" / "plaza_crossing.yaml", fam["overrides"])
    assert scenario_fingerprint(plaza) == fam["fingerprint"]


# ---------------------------------------------------------------------- datagen draws unchanged
# Recorded at e2c5b6a from plugins/jppd_joint/datagen/gaps.py, before the generator moved here.
EVAL_DIGESTS = {1000: "a8496a4e65f9b4ad", 1001: "7a8f20d9a510f5cf", 1002: "caa32bc35b388d8d",
                1500: "8bb796e5e994d47c", 4242: "bb95f44e58c42ce5", 99999: "508115e5d73449e7"}
PLAN_DIGESTS = {4: "968330f1b5028019", 8: "9799006515b44766", 14: "fcdcdf1a6f37338e",
                15: "80a102550a7eee20", 17: "e6d47e127d31ac86", 21: "13d4aca730da1eac"}
EVAL_1000 = {  # the full draw of `jppd data expert-eval`'s gap_corridor episode seed 1000
    "name": "gap_corridor", "family": "gap_corridor", "world.size": [15.717, 2.831],
    "world.props": [{"shape": "box", "min": [5.485, 0.0], "max": [6.137, 1.445]},
                    {"shape": "disc", "center": [8.651, 1.582], "radius": 0.422}],
    "world.walls": [[[11.486, 0.0], [11.486, 1.233]], [[11.486, 2.529], [11.486, 2.831]]],
    "participants.populations.0.count": 3, "participants.populations.2.count": 0,
}


def test_datagen_layouts_are_the_ones_from_before_the_move() -> None:
    for seed, digest in EVAL_DIGESTS.items():
        assert _h(gap_corridor(np.random.default_rng([seed, 0x6A7]))) == digest, seed
    full = gap_corridor(np.random.default_rng([1000, 0x6A7]))
    assert {k: full[k] for k in EVAL_1000} == EVAL_1000
    assert list(full)[:5] == ["name", "family", "world.size", "world.props", "world.walls"]  # same order


def test_datagen_plans_are_the_ones_from_before_the_move() -> None:
    generate = pytest.importorskip("jppd_joint.datagen.generate")
    for index, digest in PLAN_DIGESTS.items():
        plan = generate.plan_episode(index, 1000)
        assert plan.family == "gap_corridor" and _h(plan.overrides) == digest, index


def test_episode_layouts_draw_from_their_own_stream(template: config.Scenario) -> None:
    # not the datagen stream: the same seed gives the scenario another layout than expert-eval
    raw = gap_corridor(np.random.default_rng([1000, 0x6A7]))
    assert layout_overrides(template.world.layout, 1000)["world.size"] != raw["world.size"]
