"""The selector's O(M log M) risk over all samples (``risk_over: all_quantiles``) against the exact
O(M^2) one (``all`` / ``all_exact``), issue 22 item 2."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.stats import spearmanr

from jppd_joint.selection import SelectionWeights, _distance, select, summarize_samples


def _inputs(robot: np.ndarray, parts: np.ndarray, radii: np.ndarray) -> dict:
    m, k = robot.shape[:2]
    n = parts.shape[1]
    return dict(robot=robot, participants=parts, valid=np.ones(n, bool), radii=radii, robot_radius=0.3,
                goal=np.array([4.0, 0.0]), static_distance=np.full((m, k), 5.0),
                cv_positions=np.zeros((0, k, 2)), cv_radii=np.zeros(0))


def _candidates(m: int, k: int, rng: np.random.Generator) -> np.ndarray:
    """Straight-ish paths fanning out from the origin at 0.8 - 1.2 m/s."""
    heading = rng.uniform(-0.8, 0.8, m)
    speed = rng.uniform(0.8, 1.2, m)
    t = np.arange(1, k + 1) * 0.1
    return np.stack([np.cos(heading)[:, None] * speed[:, None] * t, np.sin(heading)[:, None] * speed[:, None] * t], -1)


def _risk(inputs: dict, mode: str, groups: int = 4) -> np.ndarray:
    w = SelectionWeights(risk_over=mode, risk_groups=groups)
    return select(weights=w, **inputs).parts["risk"]


def test_distance_has_the_bits_of_numpy_norm():
    rng = np.random.default_rng(0)
    a, b = rng.normal(size=(7, 1, 1, 5, 2)), rng.normal(size=(1, 6, 3, 5, 2))
    assert np.array_equal(_distance(a, b), np.linalg.norm(a - b, axis=-1))


def test_all_and_all_exact_are_the_same_selector():
    rng = np.random.default_rng(1)
    m, n, k = 12, 3, 8
    inputs = _inputs(_candidates(m, k, rng), rng.normal(1.0, 0.6, (m, n, k, 2)), rng.uniform(0.2, 0.35, n))
    a = select(weights=SelectionWeights(risk_over="all"), **inputs)
    b = select(weights=SelectionWeights(risk_over="all_exact"), **inputs)
    assert np.array_equal(a.scores, b.scores) and a.index == b.index


@pytest.mark.parametrize("groups", [1, 2, 4])
def test_identical_samples_give_the_exact_risk(groups):
    """Every sample with the same participant futures: the summary is those futures, exactly."""
    rng = np.random.default_rng(2)
    m, n, k = 32, 4, 10
    one = rng.normal(1.0, 0.5, (n, k, 2))
    inputs = _inputs(_candidates(m, k, rng), np.repeat(one[None], m, 0), rng.uniform(0.2, 0.35, n))
    np.testing.assert_allclose(_risk(inputs, "all_quantiles", groups), _risk(inputs, "all"), rtol=1e-12, atol=1e-12)


def test_few_samples_are_scored_exactly():
    rng = np.random.default_rng(3)
    m, n, k = 8, 2, 6  # M <= 2 G: the samples are their own summary
    inputs = _inputs(_candidates(m, k, rng), rng.normal(1.0, 0.6, (m, n, k, 2)), rng.uniform(0.2, 0.35, n))
    np.testing.assert_allclose(_risk(inputs, "all_quantiles", 4), _risk(inputs, "all"), rtol=1e-12)


def test_summary_keeps_the_weights_and_the_mean():
    rng = np.random.default_rng(4)
    p = rng.normal(0, 1, (37, 3, 5, 2))
    reps, w = summarize_samples(p, 4)
    assert reps.shape == (8, 3, 5, 2) and np.isclose(w.sum(), 1.0)
    np.testing.assert_allclose(np.einsum("g,gnkd->nkd", w, reps), p.mean(0), atol=1e-12)


def test_two_way_split_is_ranked_as_the_exact_risk():
    """People pass the robot's route either left or right across the samples (two modes), their
    spread growing to about 0.4 m at the horizon (the 90th percentile of the shipped model's
    spread on plaza_crossing): the approximate risk ranks the candidates as the exact one, picks
    the same candidate, is within 1 % of it, and gets closer with more groups."""
    rng = np.random.default_rng(5)
    m, n, k = 48, 3, 16
    t = np.arange(1, k + 1) * 0.1
    parts = np.zeros((m, n, k, 2))
    for i in range(n):
        start = np.array([1.0 + 0.5 * i, rng.uniform(-0.8, 0.8)])
        side = rng.choice([-1.0, 1.0], m)  # which way each sample's person goes
        vel = np.stack([rng.normal(-0.3, 0.1, m), side * rng.uniform(0.1, 0.35, m)], -1)
        parts[:, i] = start + vel[:, None] * t[:, None] + rng.normal(0, 0.03, (m, k, 2)) * np.sqrt(t)[:, None]
    inputs = _inputs(_candidates(m, k, rng), parts, rng.uniform(0.2, 0.35, n))
    exact = select(weights=SelectionWeights(risk_over="all"), **inputs)
    r0 = exact.parts["risk"]
    err = {}
    for g in (1, 4, 8):
        approx = select(weights=SelectionWeights(risk_over="all_quantiles", risk_groups=g), **inputs)
        r1 = approx.parts["risk"]
        err[g] = np.abs(r1 - r0).mean()
        if g == 1:
            continue
        assert spearmanr(r0, r1).statistic > 0.998
        assert spearmanr(exact.scores, approx.scores).statistic > 0.998
        assert approx.index == exact.index
        assert np.median(np.abs(r1 - r0) / r0) < 0.01
    assert err[1] > err[4] > err[8]
