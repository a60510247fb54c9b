"""The filter QP in solver-independent form, and its independent float64 check.

Decision ``x = (u, s)``: ``u`` (2,) the command (holonomic (vx, vy) [m/s]; unicycle (v, omega)),
``s`` (B,) one slack [m/s] per barrier row. The problem is

    minimise    sum_k W_k (u_k - u_nom_k)^2 + sum_j rho_j (s_j + s_j^2)
    subject to  G u + s >= g          (barriers, soft)
                s >= 0
                lower <= H u <= upper (speed / acceleration / yaw-rate limits, hard)

One slack per barrier (not one shared): a barrier that can hold keeps zero slack whatever
happens to the others (a shared slack would let every barrier relax by the worst one's
violation); the quadratic term spreads an unavoidable violation over the barriers in conflict
instead of loading it on one (the linear term alone has ties there); each barrier's slack is
reported. Static barriers (walls, props) weigh ``static_slack_factor`` times more than
participants' (``rho_j``): a wall does not get out of the way, so when a person closing in and a
wall conflict, the released command gives way to the person rather than into the wall.

It is solved in two stages, because ADMM (OSQP) converges slowly on the slack form (the
multipliers of ``s >= 0`` are of the size of ``rho``, a few thousand iterations where the hard
form needs tens): first with ``s = 0`` (barriers hard). When that is solved, it is the soft
problem's solution too as long as ``rho`` exceeds the barrier multipliers (the linear term is
an exact penalty). Only when the first stage is primal infeasible (the barriers cannot all hold
within the hard set) is the slack form solved, and its answer is the least-violating command.
Both stages are solved exactly by ``jppd_cbf.exact2d`` (the decision has two components); the
OSQP form above (``jppd_cbf.osqp_backend``) is the fallback and the ``solver: osqp`` option.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class FilterQp:
    """One cycle's QP (planning frame)."""

    u_nom: np.ndarray  # (2,) nominal decision
    W: np.ndarray  # (2,) objective weights
    rho: np.ndarray  # (B,) slack weight per barrier [s/m]
    slots: np.ndarray  # (B,) int, preallocated row of each barrier in the solver's layout
    G: np.ndarray  # (B, 2)
    g: np.ndarray  # (B,) [m/s]
    H: np.ndarray  # (M, 2)
    lower: np.ndarray  # (M,)
    upper: np.ndarray  # (M,)
    box_lo: np.ndarray | None = None  # (2,) a box holding the hard set (the cycle's reachable decisions)
    box_hi: np.ndarray | None = None  # (2,)
    # () -> (B, 2) the rows' directions at contact (release priority; None: G), computed on demand
    contact_rows: Callable[[], np.ndarray] | None = None

    @property
    def barriers(self) -> int:
        return int(self.g.shape[0])


@dataclass(frozen=True)
class Check:
    """The float64 check of a decision ``u`` against every row of a ``FilterQp``."""

    hard_violation: float  # largest excess over a hard row (<= 0 when all hold)
    barrier_violation: np.ndarray  # (B,) [m/s] max(g - G u, 0) per barrier
    hard_active: int  # hard rows within ``tol`` of a bound
    barrier_active: np.ndarray  # (B,) bool, barrier rows within ``tol`` of equality or violated
    finite: bool


def check(qp: FilterQp, u: np.ndarray, tol: float = 1e-6) -> Check:
    """Evaluate every row of ``qp`` at ``u`` (2,) in float64 (independent of the solver's residuals)."""
    u = np.asarray(u, dtype=np.float64)
    finite = bool(np.isfinite(u).all())
    Hu = qp.H @ u
    excess = np.maximum(qp.lower - Hu, Hu - qp.upper)  # lower = -inf gives -inf, not NaN
    hard = float(excess.max()) if len(excess) else -np.inf
    slack_need = qp.g - qp.G @ u
    viol = np.maximum(slack_need, 0.0)
    return Check(
        hard_violation=hard if finite else np.inf,
        barrier_violation=viol,
        hard_active=int(np.count_nonzero(excess >= -tol)),
        barrier_active=slack_need >= -tol,
        finite=finite and bool(np.isfinite(viol).all()),
    )


def objective(qp: FilterQp, u: np.ndarray, s: np.ndarray) -> float:
    """The QP's objective at (u, s)."""
    du = np.asarray(u) - qp.u_nom
    return float(np.sum(qp.W * du**2) + np.sum(qp.rho * (s + s**2)))
