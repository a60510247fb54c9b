"""Guidance as a component the planner uses (issue 21): ``Planner.uses_guidance``, the planner's
declared default, the aliases ``jppd_fixedrep`` / ``jppd_noguide``, the build-time refusal, the
"guidance" latency; and the typed records (``Plan.fallback`` / ``robot_samples``, ``FilterStatus``,
the typed context fields) with their backward-compatible reading."""

from __future__ import annotations

import dataclasses
import typing
from typing import Any

import numpy as np
import pytest

from jppd_core.config import ComponentSpec, Scenario
from jppd_core.errors import UserError
from jppd_core.history import history_digest
from jppd_core.interfaces import ComponentContext, context_value
from jppd_core.loop import ClosedLoop, build_stack
from jppd_core.registry import Registry
from jppd_core.testing import make_context
from jppd_core.types import FILTER_STATUSES, Command, FilterStatus, Plan

torch = pytest.importorskip("torch")

FAST = {"samples": 4, "steps": 4}  # cheap, and guided (rho 0.75 > rho0); equal episodes, not good ones


def short(**stack: Any) -> Scenario:
    """The test_step scene, 1.5 s (15 cycles)."""
    return Scenario.model_validate({
        "name": "short", "family": "plaza_crossing", "world": {"size": [10, 6]},
        "robot": {"start": {"fixed": [1.0, 3.0]}, "goal": {"fixed": [9.0, 3.0]}},
        "participants": {"populations": [
            {"class": "pedestrian", "count": 2, "start": {"min": [3, 2.5], "max": [4, 3.5]},
             "goal": {"min": [0.5, 2.5], "max": [1, 3.5]}, "at_goal": "new_goal"}]},
        "sensors": {"lidar": {"beams": 90}},
        "episode": {"time_limit": 1.5},
        "stack": stack,
    })


@pytest.fixture(scope="module")
def registry() -> Registry:
    return Registry.load()


def played(registry: Registry, planner: str, params: dict[str, Any] | None = None,
           guidance: dict[str, Any] | None = None, seed: int = 3) -> tuple[str, list[Any], Any]:
    stack = {"planner": {"type": planner, "params": {**FAST, **(params or {})}}}
    if guidance is not None:
        stack["guidance"] = guidance
    built = build_stack(short(**stack), registry)
    loop = ClosedLoop(short(**stack), built, compute_twin=False)
    loop.reset(seed)
    steps = []
    while not loop.done:
        steps.append(loop.step())
    # the planner's registered name is recorded; everything else must match
    return history_digest(dataclasses.replace(loop.history(), planner="-")), steps, built


def test_the_planners_declared_default_guidance_is_built_and_handed_to_it(registry: Registry) -> None:
    from jppd_builtin.no_guidance import NoGuidance
    from jppd_joint.guidance import DspgGuidance, FixedRepulsionGuidance

    for name, kind in (("jppd", DspgGuidance), ("jppd_fixedrep", FixedRepulsionGuidance),
                       ("jppd_noguide", NoGuidance), ("blade_separate", FixedRepulsionGuidance)):
        stack = build_stack(short(planner={"type": name, "params": FAST}), registry)
        assert type(stack.guidance) is kind, name
        assert stack.planner.guidance is stack.guidance, name
    # a scenario's guidance replaces the default: the instance it builds is the one the planner uses
    stack = build_stack(short(planner={"type": "jppd", "params": FAST},
                              guidance={"type": "fixed_repulsion", "params": {"gain": 2.0}}), registry)
    assert type(stack.guidance) is FixedRepulsionGuidance and stack.planner.guidance is stack.guidance
    assert stack.planner.sampler.guidance.kind == "fixed_repulsion" and stack.planner.sampler.guidance.gain == 2.0
    assert stack.planner.selection.risk == "repulsion"
    # DSPG's weights come from the guidance's parameters
    stack = build_stack(short(planner={"type": "jppd", "params": FAST},
                              guidance={"type": "dspg", "params": {"delta": 0.3}}), registry)
    assert stack.planner.sampler.guidance.weights.delta == 0.3


def test_a_planner_that_ignores_guidance_refuses_one_at_build_time(registry: Registry) -> None:
    with pytest.raises(UserError, match=r"stack.guidance.type: 'fixed_repulsion', but planner 'orca' uses no guidance"):
        build_stack(short(planner={"type": "orca"}, guidance={"type": "fixed_repulsion"}), registry)
    build_stack(short(planner={"type": "orca"}, guidance={"type": "none"}), registry)  # none is fine


def test_dspg_must_read_the_planners_own_checkpoint(registry: Registry) -> None:
    with pytest.raises(UserError, match="occupancy head of its own checkpoint"):
        build_stack(short(planner={"type": "jppd_uni", "params": FAST},
                          guidance={"type": "dspg", "params": {"checkpoint": "jppd.pt"}}), registry)
    # unset: the planner's; named the same: fine
    build_stack(short(planner={"type": "jppd", "params": FAST},
                      guidance={"type": "dspg", "params": {"checkpoint": "jppd.pt"}}), registry)


def test_the_aliases_play_the_episodes_of_their_spelled_out_forms(registry: Registry) -> None:
    fixedrep, _, _ = played(registry, "jppd_fixedrep")
    assert played(registry, "jppd", guidance={"type": "fixed_repulsion"})[0] == fixedrep
    noguide, _, _ = played(registry, "jppd_noguide")
    assert played(registry, "jppd", params={"guidance": "none"})[0] == noguide
    dspg, steps, _ = played(registry, "jppd")
    assert played(registry, "jppd", guidance={"type": "dspg"})[0] == dspg
    assert played(registry, "jppd", guidance={"type": "none"})[0] == dspg  # none: the planner's default
    assert len({fixedrep, noguide, dspg}) == 3  # the three guidance kinds do differ
    # the guidance's parameters reach the sampler
    assert played(registry, "jppd", guidance={"type": "fixed_repulsion", "params": {"gain": 50.0}})[0] != fixedrep
    # the "guidance" latency is the time the planner spent in it, a part of the planner's
    lat = [s.latencies for s in steps]
    assert any(x.guidance > 0 for x in lat) and all(0 <= x.guidance <= x.planner for x in lat)
    _, unguided, _ = played(registry, "jppd_noguide")
    assert all(s.latencies.guidance == 0.0 for s in unguided)


def test_a_planner_without_guidance_records_no_guidance_time(registry: Registry) -> None:
    scenario = short(planner={"type": "orca"})
    loop = ClosedLoop(scenario, build_stack(scenario, registry), compute_twin=False)
    loop.reset(0)
    steps = [loop.step() for _ in range(3)]
    assert all(s.latencies.guidance == 0.0 for s in steps)


# ------------------------------------------------------------------------------ typed records
def test_filter_status_is_a_literal_of_the_four_statuses() -> None:
    assert typing.get_args(FilterStatus) == FILTER_STATUSES == ("pass", "corrected", "released", "brake")


def test_plan_fallback_and_samples_are_fields_with_the_older_keys_still_read() -> None:
    traj = np.zeros((4, 2))
    assert Plan(0.0, traj, 0.1, Command.stop()).declared_fallback() is None
    assert Plan(0.0, traj, 0.1, Command.stop(), fallback="stuck").declared_fallback() == "stuck"
    legacy = Plan(0.0, traj, 0.1, Command.stop(), diagnostics={"fallback": True, "robot_samples": [[[0.0, 1.0]]]})
    assert legacy.declared_fallback() == "True"  # what the cycle's event detail always said
    assert Plan(0.0, traj, 0.1, Command.stop(), diagnostics={"fallback": None}).declared_fallback() is None
    assert legacy.sampled_robot_paths().shape == (1, 1, 2)
    samples = np.ones((3, 4, 2))
    assert Plan(0.0, traj, 0.1, Command.stop(), robot_samples=samples).sampled_robot_paths() is samples


def test_context_fields_and_extras_agree(registry: Registry) -> None:
    stack = build_stack(short(planner={"type": "orca"}), registry, extras={"trust_checkpoint": True})
    ctx: ComponentContext = stack.planner.context
    assert ctx.faults is stack.faults and ctx.extras["faults"] is stack.faults
    assert ctx.guidance is stack.guidance and ctx.extras["guidance"] is stack.guidance
    assert ctx.trust_checkpoint is True and context_value(ctx, "trust_checkpoint") is True
    # a context built by hand with extras only (older code) is read the same way
    old = ComponentContext(ctx.control_period, ctx.horizon_steps, ctx.history_steps, ctx.robot,
                           np.random.default_rng(0), extras={"faults": "F", "trust_checkpoint": True})
    assert context_value(old, "faults") == "F" and context_value(old, "trust_checkpoint") is True
    assert context_value(old, "guidance") is None
    kit = make_context()
    assert kit.guidance is kit.extras["guidance"] and kit.guidance.is_zero


def test_a_jppd_plan_carries_its_samples_and_its_fallback_in_fields(registry: Registry) -> None:
    _, steps, _ = played(registry, "jppd")
    plan = steps[0].plan
    assert plan.robot_samples is not None and plan.robot_samples.shape == (FAST["samples"], 16, 2)
    assert plan.diagnostics["robot_samples"] is plan.robot_samples  # still there for older readers
    assert steps[0].robot_samples is plan.robot_samples
    assert ComponentSpec(type="none").type == "none"
