"""The scenario families: each runs in closed loop, and the shared-space ones are interactive."""

from __future__ import annotations

from pathlib import Path

import pytest

from jppd_core.interactivity import SHARED_SPACE, check_family
from jppd_core.loop import ClosedLoop, build_stack
from jppd_core.registry import Registry
from jppd_core.scenario_loading import load_scenario

SCENARIOS = Path(__file__).resolve().parents[1] / "scenarios"


@pytest.fixture(scope="module")
def registry() -> Registry:
    return Registry.load()


@pytest.mark.parametrize("family", ["corridor_bottleneck", "blind_corner", "plaza_crossing"])
def test_family_runs_with_orca(family: str, registry: Registry) -> None:
    scenario = load_scenario(SCENARIOS / f"{family}.yaml")
    history = ClosedLoop(scenario, build_stack(scenario, registry)).run(3)
    assert history.outcome in ("success", "collision", "timeout")
    assert history.steps > 10 and history.twin is not None
    assert history.participants.positions.shape[1] == len(history.participant_radii) > 0


@pytest.mark.parametrize("count", [2, 8, 16])
def test_random_dynamic_runs_at_obstacle_counts(count: int, registry: Registry) -> None:
    scenario = load_scenario(SCENARIOS / "random_dynamic.yaml", [f"participants.scripted.count={count}"])
    history = ClosedLoop(scenario, build_stack(scenario, registry), compute_twin=False).run(5)
    assert history.participants.positions.shape[1] == count
    assert not history.participant_reactive.any()
    assert history.steps > 10


@pytest.mark.parametrize("family", SHARED_SPACE)
def test_shared_space_families_are_interactive(family: str, registry: Registry) -> None:
    """Someone comes within 1.5 m of the straight route in >= half the episodes, and the
    straight planner (which ignores people) hits a participant in >= 20 % of them."""
    r = check_family(SCENARIOS / f"{family}.yaml", episodes=10, seed=5, registry=registry)
    assert r["near_path_share"] >= 0.5
    assert r["participant_collision_share"] >= 0.2
