"""OSQP with a fixed problem structure: set up once, then updated and warm-started every cycle.

The constraint matrix has ``max_barriers`` preallocated barrier rows whatever the cycle needs, so
its sparsity pattern never changes. It is filled in one fixed CSC order with explicit zeros
(unused barrier rows and zero coefficients stay stored entries), and the length of every ``Ax``
update is asserted against the pattern's nonzero count: OSQP 1.1's ``update(Ax=...)`` with a
wrong count prints an error and silently solves the old problem, and building CSC from a dense
array would drop the zeros and change the count. The filter re-checks every row in float64
after each solve anyway, which would catch a stale problem.

Two instances serve the filter (``jppd_cbf.problem`` explains why): ``slack=False`` for the
first stage (barriers hard, ``x = u``) and ``slack=True`` for the second (``x = (u, s)``).
Layout of ``x = (u0, u1[, s_0 .. s_{B-1}])`` (B = ``max_barriers``) and of the rows:

| rows | meaning | entries (columns) |
|---|---|---|
| ``0 .. B-1`` | barrier ``j``: ``G_j u (+ s_j) >= g_j`` (unused: ``G_j = 0``, ``g_j = -inf``) | u0, u1 (, s_j) |
| ``B .. 2B-1`` (slack only) | ``s_j >= 0`` | s_j |
| then ``M`` rows | hard rows ``lower <= H u <= upper`` | u0, u1 |

The status is compared by name (``"solved"``), never by number (the numbers changed between
OSQP 0.6 and 1.x). OSQP's own printing is off (``verbose=False``), and because polishing still
prints from C in some cases, each solve runs with file descriptor 1 sent to /dev/null (checked
in the tests by capturing the file descriptor; output of other threads in that window is lost).
"""

from __future__ import annotations

import dataclasses
import os
import sys
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
import osqp
import scipy.sparse as sp

from jppd_cbf.problem import FilterQp

SOLVED = "solved"
PRIMAL_INFEASIBLE = "primal infeasible"


@dataclass(frozen=True)
class Solution:
    """What one solve returned (``x`` may be garbage unless ``status == "solved"``)."""

    status: str  # OSQP's status name
    u: np.ndarray  # (2,)
    s: np.ndarray  # (B_used,) slacks of the used barrier rows
    iterations: int
    polished: bool


class OsqpBackend:
    """A warm-started OSQP instance for filter QPs with up to ``max_barriers`` barrier rows.

    Args:
        max_barriers: preallocated barrier rows (B).
        hard_rows: number of hard rows (M; 32 holonomic, 3 unicycle).
        slack: with one slack per barrier (second stage) or with hard barriers (first stage).
        slot_weights: (B,) slack weight of each preallocated row (fixed, so P never changes).
        eps_abs, eps_rel, max_iter, polish: OSQP settings (iteration cap, no time limit).
    """

    def __init__(self, max_barriers: int, hard_rows: int, slack: bool, eps_abs: float, eps_rel: float,
                 max_iter: int, polish: bool, slot_weights: np.ndarray | None = None):
        self.B, self.M, self.slack = int(max_barriers), int(hard_rows), bool(slack)
        self.slot_weights = (np.ones(self.B) if slot_weights is None
                             else np.asarray(slot_weights, dtype=np.float64).reshape(self.B))
        B, M, S = self.B, self.M, (self.B if slack else 0)
        self.n = 2 + S
        self.m = B + S + M
        # adaptive_rho_interval fixed: OSQP may otherwise derive it from the setup time (wall clock)
        self.settings = dict(verbose=False, eps_abs=eps_abs, eps_rel=eps_rel, max_iter=max_iter,
                             polishing=polish, warm_starting=True, polish_refine_iter=10,
                             adaptive_rho_interval=25, check_termination=5)
        u_rows = np.r_[np.arange(B), B + S + np.arange(M)]
        s_rows = np.stack([np.arange(S), B + np.arange(S)], axis=1).reshape(-1)
        self.indices = np.concatenate([u_rows, u_rows, s_rows]).astype(np.int64)
        self.indptr = np.concatenate([[0, B + M, 2 * (B + M)], 2 * (B + M) + 2 * np.arange(1, S + 1)]).astype(np.int64)
        self.nnz = 2 * (B + M) + 2 * S
        assert self.indices.shape == (self.nnz,) and self.indptr[-1] == self.nnz
        self._Ax = np.ones(self.nnz)  # slack entries stay 1; the u columns are overwritten each cycle
        self._l = np.full(self.m, -np.inf)
        self._u = np.full(self.m, np.inf)
        self._l[B:B + S] = 0.0
        self._q = np.zeros(self.n)
        self._P_diag: np.ndarray | None = None
        self.solver: osqp.OSQP | None = None

    # -------------------------------------------------------------------------- filling
    def _fill(self, qp: FilterQp) -> None:
        B, M, k = self.B, self.M, qp.barriers
        S = B if self.slack else 0
        if k > B or qp.H.shape != (M, 2) or (k and (qp.slots.min() < 0 or qp.slots.max() >= B)):
            raise ValueError(f"filter QP has {k} barriers / {qp.H.shape[0]} hard rows; layout holds {B} / {M}")
        if self.slack and k and not np.array_equal(qp.rho, self.slot_weights[qp.slots]):
            raise ValueError("filter QP slack weights do not match the weights of their rows")
        Ax = self._Ax
        for col in (0, 1):
            base = col * (B + M)
            Ax[base:base + B] = 0.0  # explicit zeros of the unused barrier rows
            Ax[base + qp.slots] = qp.G[:, col]
            Ax[base + B:base + B + M] = qp.H[:, col]
        self._l[:B] = -np.inf
        self._l[qp.slots] = qp.g
        self._l[B + S:] = qp.lower
        self._u[B + S:] = qp.upper
        self._q[:2] = -2.0 * qp.W * qp.u_nom
        self._q[2:] = self.slot_weights if self.slack else 0.0

    def _P(self, qp: FilterQp) -> np.ndarray:
        return np.concatenate([2.0 * qp.W, 2.0 * self.slot_weights if self.slack else np.zeros(0)])

    def _setup(self, qp: FilterQp, P_diag: np.ndarray) -> None:
        P = sp.csc_matrix((P_diag, np.arange(self.n), np.arange(self.n + 1)), shape=(self.n, self.n))
        A = sp.csc_matrix((self._Ax.copy(), self.indices, self.indptr), shape=(self.m, self.n))
        assert A.nnz == self.nnz, f"constraint matrix lost entries: {A.nnz} != {self.nnz}"
        self.solver = osqp.OSQP()
        self.solver.setup(P, self._q.copy(), A, self._l.copy(), self._u.copy(), **self.settings)
        self._P_diag = P_diag

    def _quiet_solve(self):  # type: ignore[no-untyped-def]
        """``solver.solve`` with file descriptor 1 on /dev/null: OSQP's polishing prints from C
        ("Polishing not needed ...") even with ``verbose=False``."""
        assert self.solver is not None
        sys.stdout.flush()
        saved = os.dup(1)
        devnull = os.open(os.devnull, os.O_WRONLY)
        try:
            os.dup2(devnull, 1)
            return self.solver.solve(raise_error=False)
        finally:
            os.dup2(saved, 1)
            os.close(saved)
            os.close(devnull)

    def reset(self) -> None:
        """Forget the warm start and the adapted step size (a new episode starts cold)."""
        self.solver = None
        self._P_diag = None

    # --------------------------------------------------------------------------- solving
    def solve(self, qp: FilterQp, accept: Callable[[Solution], bool] | None = None) -> Solution:
        """Solve ``qp`` (warm-started from this instance's previous solution).

        A ``"solved"`` answer that was not polished or that ``accept`` rejects (the caller's
        float64 re-check) is refined: ADMM continues from it at 1/100, then 1/10,000 of the
        tolerances (a loose first tolerance lets polishing guess a wrong active set), then the
        tolerances are restored for the next cycle. If that still gives no accepted answer, the
        same is tried once more from a zero warm start.
        """
        self._fill(qp)
        P_diag = self._P(qp)
        if self.solver is None or self._P_diag is None or not np.array_equal(P_diag, self._P_diag):
            self._setup(qp, P_diag)
        else:
            assert self._Ax.shape == (self.nnz,), "Ax does not match the fixed CSC pattern"
            self.solver.update(q=self._q, l=self._l, u=self._u, Ax=self._Ax)
        assert self.solver is not None
        sol = self._attempt(qp, accept, 0)
        if not self._usable(sol, accept):
            # a warm start from an unrelated earlier problem can stall ADMM or mislead polishing:
            # one more attempt from zero (deterministic, still iteration-capped)
            self.solver.warm_start(x=np.zeros(self.n), y=np.zeros(self.m))
            again = self._attempt(qp, accept, sol.iterations)
            sol = again if self._usable(again, accept) or sol.status != SOLVED else dataclasses.replace(
                sol, iterations=again.iterations)
        return sol

    @staticmethod
    def _usable(sol: Solution, accept: Callable[[Solution], bool] | None) -> bool:
        return sol.status == SOLVED and (accept(sol) if accept is not None else sol.polished)

    @staticmethod
    def _good(sol: Solution, accept: Callable[[Solution], bool] | None) -> bool:
        return sol.status == SOLVED and sol.polished and (accept is None or accept(sol))

    def _attempt(self, qp: FilterQp, accept: Callable[[Solution], bool] | None, before: int) -> Solution:
        assert self.solver is not None
        sol = self._solution(qp, self._quiet_solve(), before)
        eps_abs, eps_rel = self.settings["eps_abs"], self.settings["eps_rel"]
        refined = False
        for factor in (1e-2, 1e-4):
            if sol.status != SOLVED or self._good(sol, accept):
                break
            self.solver.update_settings(eps_abs=eps_abs * factor, eps_rel=eps_rel * factor)
            refined = True
            again = self._solution(qp, self._quiet_solve(), sol.iterations)
            sol = again if again.status == SOLVED else dataclasses.replace(sol, iterations=again.iterations)
        if refined:
            self.solver.update_settings(eps_abs=eps_abs, eps_rel=eps_rel)
        return sol

    def _solution(self, qp: FilterQp, res: Any, iterations_before: int) -> Solution:
        x = np.asarray(res.x, dtype=np.float64)
        if x.shape != (self.n,):
            x = np.full(self.n, np.nan)
        s = x[2 + qp.slots].copy() if self.slack else np.zeros(qp.barriers)
        return Solution(status=str(res.info.status), u=x[:2].copy(), s=s,
                        iterations=iterations_before + int(res.info.iter),
                        polished=int(res.info.status_polish) == 1)
