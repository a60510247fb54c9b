"""Exact solver for the two-variable filter QP: active-set enumeration, no iterations (bounded work).

The decision ``u`` has two components, so the optimum of either stage of ``jppd_cbf.problem`` is
one of finitely many candidates, and both stages are solved exactly by enumerating them:

- hard stage (barriers hard; minimise ``sum W_k (u_k - u_nom_k)^2`` over ``A u >= b``): the optimum
  is ``u_nom`` (no active row), the weighted projection of ``u_nom`` onto one row's line, or the
  intersection of two rows' lines. At least one active row is violated by ``u_nom`` (KKT:
  ``W (u* - u_nom) = sum_i lambda_i A_i`` with ``lambda >= 0`` over the active rows, so
  ``sum_i lambda_i (A_i u_nom - b_i) = -(u* - u_nom)^T W (u* - u_nom) < 0``), so only the lines
  ``u_nom`` violates give projections, and only pairs with one of them give vertices. A feasible
  projection onto a line ``u_nom`` violates is the optimum (the nearest point of that line's
  half-plane, which holds the feasible set), so the vertices are only formed when none is. Every
  candidate is checked against every row; the feasible one with the least objective is the
  optimum (any feasible point costs at least the optimum, and the optimum is a candidate). No
  feasible candidate: the rows have no common point (``"primal infeasible"``, the soft stage
  follows).
- soft stage (``f(u) = sum W (u - u_nom)^2 + sum_j rho_j (v_j + v_j^2)``, ``v_j = max(g_j - G_j u, 0)``,
  over the hard rows): on the region where exactly the barriers ``S`` are violated, ``f`` is the
  quadratic ``Q_S``; the optimum minimises ``Q_S`` over that region, a polygon whose edges lie on
  hard lines and barrier lines, so it is the minimiser ``c_S`` of ``Q_S``, the ``Q_S``-metric
  projection of ``c_S`` onto one line, or a vertex (two lines). All candidates for all ``S`` are
  evaluated with the true ``f`` (so a candidate from the "wrong" region only costs work); the
  hard-feasible one with the least ``f`` is the optimum.

Pruning (the cycle's reachable set): every hard set lies in a box ``box_lo <= u <= box_hi`` (the
acceleration limit around the current velocity). A row that holds on the whole box can never be
active, so its line gives no candidate (it is still checked); a barrier that holds on the whole
box has zero slack everywhere, one violated on the whole box is in every ``S``. Only barriers
whose line crosses the box branch (``2^k`` subsets); above ``max_branching`` of them the solver
declines (``None``) and the caller falls back to OSQP. The work is bounded by the row count and
``max_branching``; there is no iteration cap to hit and no wall-clock limit. Whatever is
returned is re-checked in float64 by the filter like any OSQP answer.
"""

from __future__ import annotations

import functools

import numpy as np

from jppd_cbf.barriers import row_norms
from jppd_cbf.osqp_backend import PRIMAL_INFEASIBLE, SOLVED, Solution
from jppd_cbf.problem import FilterQp

FEAS_TOL = 1e-9  # [m/s] a candidate is feasible when no row is violated by more than this
_PARALLEL = 1e-12


def _rows(qp: FilterQp) -> tuple[np.ndarray, np.ndarray]:
    """The hard rows as ``A u >= b`` (upper bounds negated; one-sided lower bounds dropped)."""
    finite = np.isfinite(qp.lower)
    A = np.concatenate([-qp.H, qp.H[finite]])
    b = np.concatenate([-qp.upper, qp.lower[finite]])
    return A, b


def _range_on_box(A: np.ndarray, centre: np.ndarray, half: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    mid, spread = A @ centre, np.abs(A) @ half
    return mid - spread, mid + spread


@functools.lru_cache(maxsize=256)
def _pairs(n: int) -> tuple[np.ndarray, np.ndarray]:
    """Every index pair ``i < j`` of ``n`` lines (``np.triu_indices``: costly, so cached per size)."""
    i, j = np.triu_indices(n, 1)
    i.flags.writeable = j.flags.writeable = False
    return i, j


def _vertices(A: np.ndarray, b: np.ndarray, among: np.ndarray | None = None) -> np.ndarray:
    """(P, 2) intersections of every pair of non-parallel lines ``A_i u = b_i`` (pairs in
    ``np.triu_indices`` order); with ``among`` (L,) bool, only the pairs with a line in it."""
    i, j = _pairs(len(b))
    if among is not None:
        keep = among[i] | among[j]
        i, j = i[keep], j[keep]
    norms = row_norms(A)
    a1, a2 = A[i], A[j]
    det = a1[:, 0] * a2[:, 1] - a1[:, 1] * a2[:, 0]
    ok = np.abs(det) > _PARALLEL * norms[i] * norms[j] + 1e-300
    det, a1, a2, b1, b2 = det[ok], a1[ok], a2[ok], b[i[ok]], b[j[ok]]
    out = np.empty((len(det), 2))
    out[:, 0] = (b1 * a2[:, 1] - b2 * a1[:, 1]) / det
    out[:, 1] = (a1[:, 0] * b2 - a2[:, 0] * b1) / det
    return out


def _projections(c: np.ndarray, Minv: np.ndarray, A: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(S, L, 2) ``M``-metric projections of centres ``c`` (S, 2) onto the lines ``A u = b`` (L)."""
    MA = np.einsum("skl,jl->sjk", Minv, A)  # (S, L, 2) M^-1 a
    denom = np.einsum("sjk,jk->sj", MA, A)
    resid = np.einsum("sk,jk->sj", c, A) - b[None]
    step = np.where(denom > 1e-300, resid / np.where(denom > 1e-300, denom, 1.0), np.nan)
    return c[:, None, :] - step[..., None] * MA


def _feasible(points: np.ndarray, A: np.ndarray, b: np.ndarray) -> np.ndarray:
    ok = np.isfinite(points).all(axis=1)
    return ok & (points @ A.T >= b[None] - FEAS_TOL).all(axis=1)


def solve_hard(qp: FilterQp, box_lo: np.ndarray, box_hi: np.ndarray) -> Solution:
    """The hard stage (every barrier and hard row as a constraint), exactly."""
    Ah, bh = _rows(qp)
    A, b = np.concatenate([qp.G, Ah]), np.concatenate([qp.g, bh])
    centre, half = 0.5 * (box_lo + box_hi), 0.5 * (box_hi - box_lo)
    lo, hi = _range_on_box(A, centre, half)
    empty = np.zeros(qp.barriers)
    if (hi < b - FEAS_TOL).any():  # a row fails on the whole box, which holds the hard set
        return Solution(PRIMAL_INFEASIBLE, np.full(2, np.nan), empty, 0, False)
    live = lo <= b + FEAS_TOL  # rows that can be active somewhere in the box
    Al, bl = A[live], b[live]
    violated = Al @ qp.u_nom < bl  # by the nominal: one of them is active at the optimum (docstring)
    Minv = np.diag(1.0 / qp.W)[None]
    projections = _projections(qp.u_nom[None], Minv, Al[violated], bl[violated])[0]
    # a feasible projection onto a violated line is the optimum (docstring): no vertices then; else
    # the projections are all infeasible and the optimum is the nominal or a vertex
    best = _cheapest(qp, projections, A, b)
    if best is None:
        best = _cheapest(qp, np.concatenate([qp.u_nom[None], _vertices(Al, bl, violated)]), A, b)
    if best is None:
        return Solution(PRIMAL_INFEASIBLE, np.full(2, np.nan), empty, 0, False)
    return Solution(SOLVED, best, empty, 0, False)


def _cheapest(qp: FilterQp, cands: np.ndarray, A: np.ndarray, b: np.ndarray) -> np.ndarray | None:
    """(2,) the feasible candidate (of (P, 2)) nearest ``u_nom`` in the W metric; None if none is."""
    ok = _feasible(cands, A, b)
    if not ok.any():
        return None
    pts = cands[ok]
    return pts[int(np.argmin(np.sum(qp.W * (pts - qp.u_nom) ** 2, axis=1)))].copy()


def soft_objective(qp: FilterQp, points: np.ndarray) -> np.ndarray:
    """(P,) the soft QP's objective with the slacks eliminated, at ``points`` (P, 2)."""
    v = np.maximum(qp.g[None] - points @ qp.G.T, 0.0)
    return np.sum(qp.W * (points - qp.u_nom) ** 2, axis=1) + np.sum(qp.rho * (v + v * v), axis=1)


def solve_soft(qp: FilterQp, box_lo: np.ndarray, box_hi: np.ndarray, max_branching: int) -> Solution | None:
    """The soft stage (least-violating command within the hard rows), exactly; ``None`` if more than
    ``max_branching`` barriers cross the box (the caller then uses OSQP)."""
    Ah, bh = _rows(qp)
    centre, half = 0.5 * (box_lo + box_hi), 0.5 * (box_hi - box_lo)
    lo_h, _ = _range_on_box(Ah, centre, half)
    lo_b, hi_b = _range_on_box(qp.G, centre, half)
    always = hi_b < qp.g  # violated on the whole box
    cross = ~always & (lo_b < qp.g)  # its line crosses the box
    K = cross.nonzero()[0]
    if len(K) > max_branching:
        return None
    lines_A = np.concatenate([Ah[lo_h <= bh + FEAS_TOL], qp.G[K]])
    lines_b = np.concatenate([bh[lo_h <= bh + FEAS_TOL], qp.g[K]])
    # every subset S of K (bit masks), plus the always-violated barriers
    masks = (np.arange(2 ** len(K))[:, None] >> np.arange(len(K))[None]) & 1  # (2^k, k)
    inS = np.zeros((len(masks), qp.barriers))
    inS[:, always] = 1.0
    inS[:, K] = masks
    w = inS * qp.rho[None]  # (2^k, B)
    M = np.diag(qp.W)[None] + np.einsum("sj,jk,jl->skl", w, qp.G, qp.G)
    rhs = qp.W * qp.u_nom + np.einsum("sj,jk->sk", w * (0.5 + qp.g)[None], qp.G)
    Minv = np.linalg.inv(M)
    c = np.einsum("skl,sl->sk", Minv, rhs)
    cands = np.concatenate([c, _projections(c, Minv, lines_A, lines_b).reshape(-1, 2),
                            _vertices(lines_A, lines_b)])
    ok = _feasible(cands, Ah, bh)
    if not ok.any():
        return None  # cannot happen for a hard set holding braking; leave it to OSQP
    pts = cands[ok]
    best = pts[int(np.argmin(soft_objective(qp, pts)))].copy()
    s = np.maximum(qp.g - qp.G @ best, 0.0)
    return Solution(SOLVED, best, s, 0, False)
