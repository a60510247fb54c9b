"""MMD^2 between sets of trajectory statistics (the domain-correction term of issue 7).

``mmd2`` (torch, differentiable) and ``mmd2_numpy`` (the reference) compute the unbiased
estimator of the squared maximum mean discrepancy with a sum of Gaussian kernels,

    k(a, b) = sum_s exp(-|a - b|^2 / (2 s^2)),   s in ``bandwidths``,
    MMD^2_u = 1/(n(n-1)) sum_{i != j} k(x_i, x_j) + 1/(m(m-1)) sum_{i != j} k(y_i, y_j)
              - 2/(nm) sum_{i, j} k(x_i, y_j),

which is zero in expectation when x and y come from the same distribution (a single estimate can
be negative). ``trajectory_statistics`` turns trajectories (N, T, 2) at step dt into the four
sets the issue names, from backward differences only:

| statistic | unit | definition |
|---|---|---|
| ``speed`` | m/s | ``|p[t] - p[t-1]| / dt``, t = 1..T-1 |
| ``accel`` | m/s^2 | ``|v[t] - v[t-1]| / dt``, t = 2..T-1 |
| ``curvature`` | 1/m | absolute heading change between consecutive steps / mean length of the two steps; only where both steps are at least ``min_speed * dt`` long (heading is noise when standing) |
| ``pairwise`` | m | distance between every two people of the same group (same window / frame set) at every frame |

``stats_mmd2`` sums MMD^2 over the statistics, each with bandwidths = ``scales`` x a reference
scale (by default the median absolute deviation from the median of the pooled, detached values,
so every statistic is compared in its own unit).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
import torch

STATISTICS = ("speed", "accel", "curvature", "pairwise")
DEFAULT_SCALES = (0.5, 1.0, 2.0)


def _as2d(x: torch.Tensor) -> torch.Tensor:
    return x[:, None] if x.dim() == 1 else x


def mmd2(x: torch.Tensor, y: torch.Tensor, bandwidths: Sequence[float] | torch.Tensor) -> torch.Tensor:
    """Unbiased MMD^2 (scalar tensor) of samples x (n, d) or (n,) and y (m, d) or (m,); n, m >= 2."""
    x, y = _as2d(x), _as2d(y)
    n, m = x.shape[0], y.shape[0]
    if n < 2 or m < 2:
        raise ValueError(f"mmd2: need at least 2 samples per set, got {n} and {m}")
    bw = torch.as_tensor(bandwidths, dtype=x.dtype, device=x.device).reshape(-1, 1, 1)

    def kernel_sum(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
        d2 = (a[:, None, :] - b[None, :, :]).pow(2).sum(-1)  # (|a|, |b|); no sqrt: smooth at 0
        return torch.exp(-d2[None] / (2.0 * bw**2)).sum(0)

    kxx, kyy, kxy = kernel_sum(x, x), kernel_sum(y, y), kernel_sum(x, y)
    # The diagonal is exactly len(bandwidths) (k(a, a) = 1 per kernel); removing it makes it unbiased.
    nb = bw.shape[0]
    return ((kxx.sum() - nb * n) / (n * (n - 1)) + (kyy.sum() - nb * m) / (m * (m - 1))
            - 2.0 * kxy.mean())


def mmd2_numpy(x: np.ndarray, y: np.ndarray, bandwidths: Sequence[float]) -> float:
    """Reference implementation of ``mmd2`` with explicit off-diagonal masks (float64)."""
    x = np.asarray(x, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    x = x[:, None] if x.ndim == 1 else x
    y = y[:, None] if y.ndim == 1 else y

    def k(a: np.ndarray, b: np.ndarray) -> np.ndarray:
        d2 = ((a[:, None, :] - b[None, :, :]) ** 2).sum(-1)
        return sum(np.exp(-d2 / (2.0 * s * s)) for s in bandwidths)

    n, m = len(x), len(y)
    off_x, off_y = ~np.eye(n, dtype=bool), ~np.eye(m, dtype=bool)
    return float(k(x, x)[off_x].mean() + k(y, y)[off_y].mean() - 2.0 * k(x, y).mean())


def trajectory_statistics(traj: torch.Tensor | np.ndarray, dt: float, groups: Sequence | np.ndarray | None = None,
                          min_speed: float = 0.2) -> dict[str, torch.Tensor]:
    """The four statistic sets (1-D tensors, table above) of trajectories traj (N, T, 2) [m].

    Args:
        traj: positions at T steps dt [s] apart; a torch tensor keeps the graph (differentiable).
        groups: (N,) label of the window / scene each trajectory belongs to; pairwise distances are
            taken only within a label. None: all N trajectories share the same frames.
        min_speed: [m/s] steps slower than this are left out of ``curvature``.
    """
    p = torch.as_tensor(traj) if isinstance(traj, np.ndarray) else traj
    if p.dim() != 3 or p.shape[-1] != 2:
        raise ValueError(f"trajectory_statistics: expected (N, T, 2), got {tuple(p.shape)}")
    v = (p[:, 1:] - p[:, :-1]) / dt  # (N, T-1, 2) backward differences
    a = (v[:, 1:] - v[:, :-1]) / dt  # (N, T-2, 2)
    eps = 1e-12  # inside the square roots: keeps gradients finite at exactly zero length
    speed = torch.sqrt(v.pow(2).sum(-1) + eps)
    accel = torch.sqrt(a.pow(2).sum(-1) + eps)
    v0, v1 = v[:, :-1], v[:, 1:]
    moving = (speed[:, :-1] >= min_speed) & (speed[:, 1:] >= min_speed)
    cross = v0[..., 0] * v1[..., 1] - v0[..., 1] * v1[..., 0]
    dot = (v0 * v1).sum(-1)
    # atan2 has an undefined gradient at (0, 0): feed a harmless (0, 1) where the step is dropped.
    turn = torch.atan2(torch.where(moving, cross, torch.zeros_like(cross)),
                       torch.where(moving, dot, torch.ones_like(dot))).abs()
    ds = 0.5 * (speed[:, :-1] + speed[:, 1:]) * dt
    curvature = (turn / torch.where(moving, ds, torch.ones_like(ds)))[moving]
    labels = np.zeros(p.shape[0], dtype=np.int64) if groups is None else np.unique(np.asarray(groups), return_inverse=True)[1]
    pair_sets = []
    for g in np.unique(labels):
        idx = np.flatnonzero(labels == g)
        if len(idx) < 2:
            continue
        i, j = np.triu_indices(len(idx), k=1)
        q = p[torch.as_tensor(idx)]
        pair_sets.append(torch.sqrt((q[torch.as_tensor(i)] - q[torch.as_tensor(j)]).pow(2).sum(-1) + eps).reshape(-1))
    pairwise = torch.cat(pair_sets) if pair_sets else p.new_zeros(0)
    return {"speed": speed.reshape(-1), "accel": accel.reshape(-1), "curvature": curvature, "pairwise": pairwise}


def reference_scale(values: torch.Tensor) -> float:
    """Median absolute deviation from the median (detached), floored at 1e-3: a robust unit."""
    v = values.detach().reshape(-1)
    return max(float((v - v.median()).abs().median()), 1e-3)


def subsample(values: torch.Tensor, n: int, rng: np.random.Generator) -> torch.Tensor:
    """At most n entries of values (the first axis), drawn without replacement by rng."""
    if values.shape[0] <= n:
        return values
    return values[torch.as_tensor(rng.choice(values.shape[0], n, replace=False))]


def stats_mmd2(a: Mapping[str, torch.Tensor], b: Mapping[str, torch.Tensor], scales: Sequence[float] = DEFAULT_SCALES,
               names: Sequence[str] = STATISTICS, max_samples: int = 2000,
               rng: np.random.Generator | None = None) -> dict[str, torch.Tensor]:
    """Per-statistic MMD^2 of two statistic dicts plus their sum under ``"total"``.

    Each set is subsampled to ``max_samples`` (pairwise kernels are O(n^2)); the bandwidths are
    ``scales`` x ``reference_scale`` of b (the real tracks, the fixed target). A statistic with
    fewer than 2 values in either set is skipped.
    """
    rng = rng if rng is not None else np.random.default_rng(0)
    out: dict[str, torch.Tensor] = {}
    for name in names:
        x, y = subsample(a[name], max_samples, rng), subsample(b[name], max_samples, rng)
        if x.shape[0] < 2 or y.shape[0] < 2:
            continue
        unit = reference_scale(y)
        out[name] = mmd2(x, y.to(x.dtype), [s * unit for s in scales])
    out["total"] = torch.stack(list(out.values())).sum() if out else torch.zeros(())
    return out
