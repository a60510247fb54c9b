"""A CasADi NLP built once and re-solved every cycle with an iteration cap (never a time cap).

``NlpSolver`` packs named parameter blocks into the NLP's ``p`` vector, solves from a given
initial guess, and says whether the result may be used: ipopt reported success, stopped at an
acceptable level or at its iteration cap, with a finite point whose *hard* rows (the robot's speed
and acceleration limits, the inner problems' equalities) hold within ``hard_tol``. Soft rows
(clearances with slack) need no check: their slack is part of the point.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import casadi as ca
import numpy as np

# Statuses after which the last iterate is still worth checking (compared by name, not number).
USABLE_STATUSES = ("Solve_Succeeded", "Solved_To_Acceptable_Level", "Maximum_Iterations_Exceeded",
                   "Search_Direction_Becomes_Too_Small")


@dataclass(frozen=True)
class SolveResult:
    x: np.ndarray  # (n_w,) the iterate ipopt returned
    status: str  # ipopt's return status
    iterations: int
    accepted: bool  # finite and usable (see module doc)
    hard_violation: float  # largest violation of a hard row or bound
    objective: float
    extras: dict[str, np.ndarray] = field(default_factory=dict)  # named outputs at x (e.g. slack)


class NlpSolver:
    """ipopt on ``min f(w; p) s.t. lbg <= g(w; p) <= ubg, lbw <= w <= ubw``.

    Args:
        w: decision variables (SX column).
        params: ordered ``name -> SX`` parameter blocks (packed in this order).
        f, g: objective and constraints (SX).
        lbw, ubw, lbg, ubg: bounds (numpy).
        hard_rows: (R,) indices of the rows of ``g`` that must hold (the others have slack).
        max_iter: ipopt's iteration cap.
        hard_tol: tolerance of the hard-row check of an iterate that stopped at the cap.
        tol: ipopt's convergence tolerance.
    """

    def __init__(self, w: ca.SX, params: dict[str, ca.SX], f: ca.SX, g: ca.SX, lbw: np.ndarray, ubw: np.ndarray,
                 lbg: np.ndarray, ubg: np.ndarray, hard_rows: np.ndarray, max_iter: int,
                 hard_tol: float = 1e-4, tol: float = 1e-4, name: str = "mpc",
                 extra_outputs: dict[str, ca.SX] | None = None):
        self.names = list(params)
        self.sizes = {k: int(v.numel()) for k, v in params.items()}
        self.lbw, self.ubw = np.asarray(lbw, float), np.asarray(ubw, float)
        self.lbg, self.ubg = np.asarray(lbg, float), np.asarray(ubg, float)
        self.hard_rows = np.asarray(hard_rows, dtype=np.int64)
        self.hard_tol = hard_tol
        self.n_w = int(w.numel())
        opts = {
            "expand": True,
            "print_time": False,
            "ipopt.print_level": 0,
            "ipopt.sb": "yes",
            "ipopt.max_iter": int(max_iter),
            "ipopt.tol": tol,
            "ipopt.acceptable_tol": 1e-2,
            "ipopt.acceptable_iter": 5,
            "ipopt.mu_strategy": "adaptive",
            "ipopt.warm_start_init_point": "no",
        }
        p = ca.vertcat(*[ca.vec(params[k]) for k in self.names])
        self.solver = ca.nlpsol(name, "ipopt", {"x": w, "p": p, "f": f, "g": g}, opts)
        extra = dict(extra_outputs or {})
        self.extra_names = list(extra)
        self.extra = ca.Function(f"{name}_extra", [w, p], [extra[k] for k in self.extra_names]) if extra else None

    def pack(self, values: dict[str, np.ndarray]) -> np.ndarray:
        """The ``p`` vector from named blocks (each flattened column-major like ``ca.vec``)."""
        parts = []
        for k in self.names:
            v = np.asarray(values[k], dtype=np.float64)
            if v.size != self.sizes[k]:
                raise ValueError(f"parameter {k}: {v.size} values, expected {self.sizes[k]}")
            parts.append(v.reshape(-1, order="F"))
        return np.concatenate(parts)

    def solve(self, x0: np.ndarray, values: dict[str, np.ndarray]) -> SolveResult:
        """Solve from ``x0`` (clipped into the bounds) with the parameter blocks ``values``."""
        x0 = np.clip(np.asarray(x0, dtype=np.float64), self.lbw, self.ubw)
        p = self.pack(values)
        out = self.solver(x0=x0, p=p, lbx=self.lbw, ubx=self.ubw, lbg=self.lbg, ubg=self.ubg)
        stats = self.solver.stats()
        status = str(stats.get("return_status", "unknown"))
        x = np.asarray(out["x"], dtype=np.float64).reshape(-1)
        g = np.asarray(out["g"], dtype=np.float64).reshape(-1)
        finite = bool(np.all(np.isfinite(x)) and np.all(np.isfinite(g)))
        viol = np.inf
        if finite:
            gh = g[self.hard_rows]
            row = np.maximum(self.lbg[self.hard_rows] - gh, gh - self.ubg[self.hard_rows])
            box = np.maximum(self.lbw - x, x - self.ubw)
            viol = float(max(np.max(row, initial=0.0), np.max(box, initial=0.0), 0.0))
        extras: dict[str, np.ndarray] = {}
        if finite and self.extra is not None:
            outs = self.extra(x, p)
            outs = outs if isinstance(outs, (list, tuple)) else [outs]
            extras = {k: np.asarray(v, dtype=np.float64).reshape(-1) for k, v in zip(self.extra_names, outs)}
        accepted = finite and status in USABLE_STATUSES and viol <= self.hard_tol
        return SolveResult(x, status, int(stats.get("iter_count", -1)), accepted, viol,
                           float(np.asarray(out["f"]).reshape(-1)[0]) if finite else float("nan"), extras)
