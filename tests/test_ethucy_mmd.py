"""MMD^2 term and trajectory statistics: known answers on synthetic distributions and trajectories."""

from __future__ import annotations

import math
from itertools import pairwise

import numpy as np
import pytest

torch = pytest.importorskip("torch", reason="needs the [ethucy] extra (torch)")

from jppd_ethucy.mmd import mmd2, mmd2_numpy, stats_mmd2, trajectory_statistics


def _closed_form(delta: float, s: float, bandwidths: list[float], d: int = 2) -> float:
    """MMD^2 of N(0, s^2 I) vs N(delta e1, s^2 I) under a sum of Gaussian kernels of bandwidths."""
    total = 0.0
    for b in bandwidths:
        c = b * b + 2.0 * s * s
        total += 2.0 * (b * b / c) ** (d / 2) * (1.0 - math.exp(-delta * delta / (2.0 * c)))
    return total


def _gauss(n: int, seed: int, shift: float = 0.0) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    x = torch.randn(n, 2, generator=g, dtype=torch.float64)
    x[:, 0] += shift
    return x


BW = [0.5, 1.0, 2.0]


@pytest.fixture(autouse=True)
def _one_thread():
    """One torch thread: the machine is shared, and oversubscribed threads make small ops crawl."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


def test_torch_matches_numpy_reference() -> None:
    x, y = _gauss(60, 0), _gauss(45, 1, shift=0.7)
    assert float(mmd2(x, y, BW)) == pytest.approx(mmd2_numpy(x.numpy(), y.numpy(), BW), abs=1e-12)
    a, b = x[:, 0], y[:, 1]  # 1-D sets
    assert float(mmd2(a, b, BW)) == pytest.approx(mmd2_numpy(a.numpy(), b.numpy(), BW), abs=1e-12)


def test_same_distribution_is_zero_on_average_and_can_be_negative() -> None:
    est = np.array([float(mmd2(_gauss(200, 2 * k), _gauss(200, 2 * k + 1), BW)) for k in range(20)])
    assert abs(est.mean()) < 3.0 * est.std(ddof=1) / math.sqrt(len(est)) + 1e-4
    assert est.min() < 0.0  # unbiased: individual estimates straddle zero
    assert est.max() < 0.05  # versus ~0.23 for a unit shift below


def test_two_gaussians_match_the_closed_form() -> None:
    for delta in (0.5, 1.0, 2.0):
        est = np.mean([float(mmd2(_gauss(1000, 10 + k), _gauss(1000, 20 + k, shift=delta), BW)) for k in range(5)])
        exact = _closed_form(delta, 1.0, BW)
        # Monte-Carlo spread of the 5-seed mean at n = 1000: ~0.015 at delta = 2 (exact 0.83).
        assert est == pytest.approx(exact, abs=max(0.06 * exact, 0.01)), (delta, est, exact)


def test_grows_with_the_shift() -> None:
    x = _gauss(400, 3)
    base = _gauss(400, 4)
    vals = [float(mmd2(x, base + torch.tensor([d, 0.0], dtype=torch.float64), BW)) for d in (0.25, 0.5, 1.0, 2.0, 4.0)]
    assert all(b > a for a, b in pairwise(vals)), vals
    closed = [_closed_form(d, 1.0, BW) for d in (0.25, 0.5, 1.0, 2.0, 4.0)]
    assert all(b > a for a, b in pairwise(closed))


def test_gradient_descent_on_a_shift_reduces_it() -> None:
    target = _gauss(300, 5) + torch.tensor([2.0, -1.0], dtype=torch.float64)
    base = _gauss(300, 6)
    shift = torch.zeros(2, dtype=torch.float64, requires_grad=True)
    opt = torch.optim.Adam([shift], lr=0.1)
    first = None
    for _ in range(80):
        loss = mmd2(base + shift, target, BW)
        first = float(loss.detach()) if first is None else first
        opt.zero_grad()
        loss.backward()
        opt.step()
    final = float(mmd2(base + shift, target, BW).detach())
    assert first > 0.3 and final < 0.02 * first
    np.testing.assert_allclose(shift.detach().numpy(), [2.0, -1.0], atol=0.2)


def test_statistics_of_a_straight_line_at_one_metre_per_second() -> None:
    t = np.arange(10) * 0.4
    line = np.stack([0.6 * t, 0.8 * t], axis=1)[None]  # 1 m/s along (0.6, 0.8)
    s = trajectory_statistics(line, 0.4)
    np.testing.assert_allclose(s["speed"].numpy(), 1.0, atol=1e-9)
    assert s["accel"].numel() == 8 and float(s["accel"].max()) < 1e-5
    assert s["curvature"].numel() == 8 and float(s["curvature"].abs().max()) < 1e-6
    assert s["pairwise"].numel() == 0  # one person: no pair


def test_statistics_of_a_circle_of_radius_two_at_one_metre_per_second() -> None:
    t = np.arange(30) * 0.4
    circle = np.stack([2.0 * np.cos(t / 2.0), 2.0 * np.sin(t / 2.0)], axis=1)[None]
    s = trajectory_statistics(circle, 0.4)
    # Chords of a 0.2 rad arc: speed = 2 * 2 sin(0.1) / 0.4 (0.998), turn / chord = 0.5008.
    np.testing.assert_allclose(s["speed"].numpy(), 1.0, atol=2e-3)
    np.testing.assert_allclose(s["curvature"].numpy(), 0.5, atol=2e-3)
    np.testing.assert_allclose(s["accel"].numpy(), 0.5, atol=2e-3)  # v^2 / R


def test_standing_people_are_left_out_of_curvature_and_gradients_stay_finite() -> None:
    rng = np.random.default_rng(0)
    still = np.repeat(np.array([[1.0, 1.0]]), 8, axis=0) + 1e-4 * rng.normal(size=(8, 2))  # jitter only
    walk = np.stack([np.arange(8) * 0.4, np.zeros(8)], axis=1)
    traj = torch.tensor(np.stack([still, walk, still.copy()]), requires_grad=True)
    traj.data[2] = traj.data[0]  # two people at exactly the same place: zero pairwise distance
    s = trajectory_statistics(traj, 0.4)
    assert s["curvature"].numel() == 6  # only the walker's 6 turning points
    total = sum(v.sum() for v in s.values())
    total.backward()
    assert bool(torch.isfinite(traj.grad).all())


def test_pairwise_distances_within_groups_only() -> None:
    t = np.arange(5) * 0.4
    a = np.stack([t, np.zeros(5)], axis=1)
    traj = np.stack([a, a + [0.0, 3.0], a + [100.0, 0.0], a + [100.0, 1.5]])
    s = trajectory_statistics(traj, 0.4, groups=["x", "x", "y", "y"])
    np.testing.assert_allclose(np.sort(s["pairwise"].numpy()), [1.5] * 5 + [3.0] * 5, atol=1e-9)
    assert trajectory_statistics(traj, 0.4)["pairwise"].numel() == 6 * 5  # one group: all 6 pairs


def test_stats_mmd2_separates_speeds() -> None:
    rng = np.random.default_rng(1)

    def walkers(speed: float, n: int = 40) -> np.ndarray:
        head = rng.uniform(0, 2 * np.pi, n)
        v = speed * (1.0 + 0.1 * rng.normal(size=(n, 1))) * np.stack([np.cos(head), np.sin(head)], axis=1)
        return rng.uniform(0, 10, (n, 1, 2)) + np.arange(8)[None, :, None] * 0.4 * v[:, None, :]

    real = trajectory_statistics(walkers(1.2), 0.4, groups=np.arange(40) // 8)
    same = stats_mmd2(trajectory_statistics(walkers(1.2), 0.4, groups=np.arange(40) // 8), real)
    slow = stats_mmd2(trajectory_statistics(walkers(0.6), 0.4, groups=np.arange(40) // 8), real)
    assert set(same) == {"speed", "accel", "curvature", "pairwise", "total"}
    assert float(slow["speed"]) > 10.0 * max(float(same["speed"]), 0.01)
    assert float(slow["total"]) > float(same["total"])
