"""jppd_hybrid: the samples plus deterministic candidates; without candidates it is jppd."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("torch")

from jppd_core.loop import ClosedLoop, build_stack  # noqa: E402
from jppd_core.registry import Registry  # noqa: E402
from jppd_core.scenario_loading import load_scenario  # noqa: E402
from jppd_joint.hybrid import route_path  # noqa: E402

PLAZA = Path(__file__).resolve().parents[1] / "scenarios" / "plaza_crossing.yaml"


def test_route_path_walks_the_polyline_from_the_closest_point():
    route = np.array([[0.0, 0.0], [2.0, 0.0], [2.0, 2.0]])
    pts = route_path(route, np.array([0.5, 0.3]), 0.5, 6)
    np.testing.assert_allclose(pts, [[1.0, 0], [1.5, 0], [2.0, 0], [2.0, 0.5], [2.0, 1.0], [2.0, 1.5]], atol=1e-12)
    end = route_path(route, np.array([2.1, 1.8]), 0.5, 3)  # stops at the last point
    np.testing.assert_allclose(end, [[2.0, 2.0]] * 3, atol=1e-12)


def _run(planner: str, params: dict, cycles: int = 12):
    items = [f'stack.planner={{"type": "{planner}", "params": {params!r}}}'.replace("'", '"'),
             f"episode.time_limit={cycles * 0.1}"]
    sc = load_scenario(PLAZA, items)
    stack = build_stack(sc, Registry.load())
    h = ClosedLoop(sc, stack, compute_twin=False).run(1200)
    return h, stack.planner


def test_without_candidates_it_is_jppd_and_with_them_they_compete():
    h_jppd, _ = _run("jppd", {})
    h_none, _ = _run("jppd_hybrid", {"candidates": []})
    np.testing.assert_array_equal(h_jppd.robot_positions, h_none.robot_positions)
    h_all, planner = _run("jppd_hybrid", {})
    chosen = {k: v for k, v in planner.counts.items() if k.startswith("chosen_")}
    assert set(chosen) == {"chosen_sample", "chosen_previous", "chosen_route", "chosen_mpc_cv"}
    assert sum(chosen.values()) == h_all.steps - planner.counts["no_feasible_sample"]
    assert chosen["chosen_previous"] + chosen["chosen_route"] + chosen["chosen_mpc_cv"] > 0


def test_unknown_candidate_is_refused():
    from jppd_core.errors import UserError

    with pytest.raises(UserError, match="candidates"):
        _run("jppd_hybrid", {"candidates": ["teleport"]}, cycles=1)


def test_keep_previous_puts_the_shifted_plan_beside_the_samples_of_jppd():
    h_prev, planner = _run("jppd", {"keep_previous": True})
    h_hyb, _ = _run("jppd_hybrid", {"candidates": ["previous"]})
    # the same candidate set, the same selector: the same episode
    np.testing.assert_array_equal(h_prev.robot_positions, h_hyb.robot_positions)
    # every cycle with a previous plan (all but the first) counts what won
    assert planner.counts.get("chosen_previous", 0) + planner.counts.get("chosen_sample", 0) == \
        h_prev.steps - 1 - planner.counts["no_feasible_sample"]
    assert planner.counts.get("chosen_previous", 0) > 0
