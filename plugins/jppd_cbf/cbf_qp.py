"""Safety filter ``cbf_qp``: the command closest to the nominal that keeps every barrier (OSQP).

Parameters: the table in ``jppd_cbf.params`` (``stack.safety_filter.params``).

Each cycle, in the planning frame (robot at the origin):

1. ``context.extras["faults"].force_failure("safety_filter", stamp)`` is asked once; a forced
   failure is treated as a solver failure (brake, counted).
2. A non-finite nominal command or non-finite inputs brake (SAFETY.md rule 4).
3. Barrier rows (``jppd_cbf.barriers``) for the nearest tracked participants (their tracked
   velocities, made robust to a participant that turns or speeds up within its class's
   acceleration bound and to the tracked velocity's uncertainty, and bounded so that the robot
   can always brake to a stop before contact: the derivation is in ``jppd_cbf.barriers``) and
   static segments / disc props (time-to-brake bound too), and for the nearest LiDAR points that
   neither a track nor the map explains (``scan_obstacles``: someone the tracker has not
   confirmed yet, or two people merged into one cluster; velocity unknown: they may already be
   walking at the robot at ``scan_speed``, and speed up at ``scan_accel``; with
   ``scan_velocity`` at the closing speed estimated against the previous scan's unexplained
   points where that is faster).
   Hard rows (``jppd_cbf.hard_set``): the inscribed
   speed 16-gon and the acceleration 16-gon around the current velocity, which always contain
   the braking command (holonomic), or speed / acceleration / yaw-rate boxes (unicycle).
   The unicycle decision is (v, omega); the barrier is on the look-ahead point
   ``p_l = (lookahead, 0)`` (velocity ``(v, lookahead * omega)``: relative degree one) with radius
   ``robot radius + lookahead`` so the body disc cannot overlap.
   The QP's target is the nominal, plus a sideways velocity out of the path of anyone closing
   in from behind (``jppd_cbf.sidestep``: a robot that must brake with a follower at its back is
   run into; the barriers still decide what is safe; counted as ``sidesteps``).
4. A nominal command that satisfies every row exactly passes unchanged (no solve); a target
   with a sidestep that does is executed as it is (``"corrected"``).
5. Otherwise the QP of ``jppd_cbf.problem`` is solved exactly by enumerating its active sets
   (``jppd_cbf.exact2d``: two decision variables, bounded work, no iterations; parameter
   ``solver``), re-checked like any answer; where it declines (more than ``max_branching``
   barriers in conflict) or its answer fails the re-check, OSQP solves the same QP
   (warm-started, fixed structure, counted as ``exact_fallbacks``): first
   with hard barriers, and only if that gives no accepted answer (primal infeasible; or, as a
   second attempt, an iteration cap or a failed re-check) with one slack per barrier. An answer
   is accepted only if the status is ``"solved"`` (by name), ``u`` is finite, and the float64
   re-check of every row holds within 1e-6: hard rows, and each barrier's violation no larger
   than the slack the solver reported. Anything else brakes at the acceleration limit
   (``jppd_core.adapters.brake_command``; a stop if that is not finite), counted.
6. SAFETY.md rule 3: the reported slack is the largest barrier violation of the command,
   recomputed in float64 (m/s, on the normalised rows). Above 1e-6 the least-violating command
   is released (status ``"released"``, a barrier violation, counted); else ``"corrected"``. In the
   exact solver's soft stage "least violating" puts closing in on anyone before falling short of
   a demanded retreat (``release_no_approach_factor``, ``CbfQpFilter._release_qp``), judged toward
   where each participant reaches the robot (``contact_horizon``), so in a pinch the released
   command stops rather than backs into someone else or races someone overtaking.

``diagnostics``: ``correction_norm`` [m/s], ``active_constraints`` (rows within 1e-6 of a bound),
``active_barriers`` (labels ``track:<id>``, ``segment:<k>``, ``disc:<k>``, ``scan:<k>``), ``slack`` [m/s],
``slacks`` (label -> violation above 1e-6), ``solver_status``, ``barrier_rows``, ``iterations``,
``polished``, ``stage`` (``hard (exact)`` / ``soft (exact)``, or OSQP's ``hard`` / ``soft``),
``reason`` (for ``"brake"``). ``counters`` holds
the episode's totals (``cycles``, ``pass``, ``corrected``, ``released``, ``brake``,
``barrier_violations``, ``solver_failures``, ``forced_failures``, ``recheck_failures``,
``non_finite``, ``exact_fallbacks``, ``sidesteps``); the loop's metrics count ``released`` and ``brake`` from the statuses.

Runtime failures never raise: any exception inside the cycle brakes with
``reason = "error: ..."``.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from jppd_cbf import barriers as bar
from jppd_cbf import exact2d
from jppd_cbf.hard_set import HardSet, holonomic_hard_set, unicycle_hard_set
from jppd_cbf.osqp_backend import PRIMAL_INFEASIBLE, SOLVED, OsqpBackend, Solution
from jppd_cbf.params import CbfQpParams
from jppd_cbf.problem import Check, FilterQp, check
from jppd_cbf.sidestep import sidestep
from jppd_core.adapters import brake_command
from jppd_core.interfaces import ComponentContext, FilterInput, SafetyFilter
from jppd_core.types import Command, FilterResult

TOL = 1e-6  # SAFETY.md rule 3: slack threshold and float64 re-check tolerance [m/s]
MAX_ABS = 1e6  # [m/s, m] larger QP data is treated as non-finite input
MAX_SCAN_GAP = 0.3  # [s] scan_velocity: an older previous scan gives no speed estimate
COUNTERS = ("cycles", "pass", "corrected", "released", "brake", "barrier_violations", "solver_failures",
            "forced_failures", "recheck_failures", "non_finite", "exact_fallbacks", "sidesteps")


class CbfQpFilter(SafetyFilter):
    """Control-barrier-function QP filter with a braking fallback (see the module docstring)."""

    def __init__(self, context: ComponentContext, params: CbfQpParams | Mapping[str, Any] | None = None):
        super().__init__(context)
        self.params = CbfQpParams.model_validate(params if params is not None else {})
        p = self.params
        self.unicycle = context.robot.kinematics == "unicycle"
        rows, hard = p.max_participants + p.max_static + p.scan_obstacles, 3 if self.unicycle else 32
        # rows: participants, then static geometry, then unexplained LiDAR points (maybe people)
        self.slot_weights = np.concatenate([np.full(p.max_participants, p.slack_weight),
                                            np.full(p.max_static, p.slack_weight * p.static_slack_factor),
                                            np.full(p.scan_obstacles, p.slack_weight)])
        self.hard_stage = OsqpBackend(rows, hard, False, p.eps_abs, p.eps_rel, p.max_iter, p.polish,
                                      self.slot_weights)
        self.soft_stage = OsqpBackend(rows, hard, True, p.eps_abs, p.eps_rel, p.max_iter, p.polish,
                                      self.slot_weights)
        self.counters: dict[str, int] = dict.fromkeys(COUNTERS, 0)
        self.last_qp: FilterQp | None = None
        self.last_dropped = 0  # participants in range this cycle left without a barrier row (slots full)
        self.previous_scan: tuple[np.ndarray, float] | None = None  # unexplained returns (world) and stamp

    @classmethod
    def from_params(cls, params: Mapping[str, Any], context: ComponentContext) -> "CbfQpFilter":
        return cls(context, params)

    def reset(self, seed: int) -> None:
        self.hard_stage.reset()
        self.soft_stage.reset()
        self.counters = dict.fromkeys(COUNTERS, 0)
        self.last_qp = None
        self.last_dropped = 0
        self.previous_scan = None

    # ------------------------------------------------------------------------------ cycle
    def _filter(self, request: FilterInput) -> FilterResult:
        stamp = request.observation.stamp
        self.counters["cycles"] += 1
        self.last_dropped = 0
        try:
            faults = self.context.extras.get("faults")
            if faults is not None and faults.force_failure("safety_filter", stamp):
                self.counters["forced_failures"] += 1
                self.counters["solver_failures"] += 1
                return self._brake(request, "forced_failure", "forced")
            return self._solve_cycle(request)
        except Exception as e:  # noqa: BLE001 - the last stage never raises: brake and report
            return self._brake(request, f"error: {type(e).__name__}: {e}"[:200], "error")

    def _solve_cycle(self, request: FilterInput) -> FilterResult:
        nominal = request.nominal
        if not nominal.is_finite():
            self.counters["non_finite"] += 1
            return self._brake(request, "non_finite_nominal", "not_run")
        qp, labels = self.build_qp(request)
        if qp is None:
            self.counters["non_finite"] += 1
            return self._brake(request, "non_finite_input", "not_run")
        self.last_qp = qp
        u_nom = qp.u_nom
        # a unicycle cannot move sideways; a holonomic base keeps the nominal yaw rate if within its limit
        nominal_ok = nominal.vy == 0.0 if self.unicycle else abs(nominal.yaw_rate) <= self.context.robot.max_yaw_rate
        at_nominal = check(qp, u_nom, TOL)
        # the target differs from the nominal only by a sidestep (jppd_cbf.sidestep)
        raw = self._decision(nominal)
        stepping = bool((u_nom != raw).any())
        if stepping:
            self.counters["sidesteps"] += 1
        if nominal_ok and at_nominal.hard_violation <= 0.0 and not (at_nominal.barrier_violation > 0.0).any():
            status = "corrected" if stepping else "pass"
            self.counters[status] += 1
            correction = float(np.linalg.norm(u_nom - raw))
            return FilterResult(stamp=request.observation.stamp, command=self._command(u_nom, nominal) if stepping
                                else nominal, nominal=nominal, status=status, slack=0.0,
                                diagnostics=self._diagnostics(qp, labels, u_nom, at_nominal, "not_run", 0, False,
                                                              correction))
        checks: dict[bytes, Check] = {}  # the float64 check of each decision tried, done once

        def checked(u: np.ndarray) -> Check:
            key = np.asarray(u, dtype=np.float64).tobytes()
            if key not in checks:
                checks[key] = check(qp, u, TOL)
            return checks[key]

        def accept(sol: Solution) -> bool:
            return self._accepted(sol, checked(sol.u))

        sol, stage = self._exact(qp, accept) if self.params.solver == "exact" else (None, "")
        if sol is None:
            sol, stage = self._osqp(qp, accept)
        if sol.status != SOLVED:
            self.counters["solver_failures"] += 1
            return self._brake(request, f"solver status {sol.status!r}", sol.status, qp.barriers)
        result = checked(sol.u)
        if not self._accepted(sol, result):
            self.counters["recheck_failures"] += 1
            return self._brake(request, "float64 re-check failed", sol.status, qp.barriers)
        slack = float(np.max(result.barrier_violation, initial=0.0))
        command = self._command(sol.u, nominal)
        if slack > TOL:
            status = "released"
            self.counters["barrier_violations"] += 1
        else:
            status = "corrected"
        self.counters[status] += 1
        correction = float(np.linalg.norm(sol.u - raw))
        diagnostics = self._diagnostics(qp, labels, sol.u, result, sol.status, sol.iterations, sol.polished,
                                        correction)
        diagnostics["stage"] = stage
        return FilterResult(stamp=request.observation.stamp, command=command, nominal=nominal, status=status,
                            slack=slack, diagnostics=diagnostics)

    # ------------------------------------------------------------------------------ solvers
    def _exact(self, qp: FilterQp, accept: Any) -> tuple[Solution | None, str]:
        """The exact enumeration (``jppd_cbf.exact2d``); ``None`` when it declines or its answer fails
        the float64 re-check (then OSQP solves the same cycle; counted as ``exact_fallbacks``)."""
        assert qp.box_lo is not None and qp.box_hi is not None
        sol = exact2d.solve_hard(qp, qp.box_lo, qp.box_hi)
        stage = "hard (exact)"
        if sol.status == PRIMAL_INFEASIBLE:
            sol = exact2d.solve_soft(self._release_qp(qp), qp.box_lo, qp.box_hi, self.params.max_branching)
            if sol is not None:  # slacks of the filter's own rows (the release rows are only weights)
                sol = dataclasses.replace(sol, s=np.maximum(qp.g - qp.G @ sol.u, 0.0))
            stage = "soft (exact)"
        if sol is None or not (sol.status == SOLVED and accept(sol)):
            self.counters["exact_fallbacks"] += 1
            return None, ""
        return sol, stage

    def _release_qp(self, qp: FilterQp) -> FilterQp:
        """The soft stage's rows with the release priority: closing in on anyone weighs
        ``release_no_approach_factor`` times more than falling short of a demanded retreat.

        A barrier row ``G_j u >= g_j`` with ``g_j > 0`` demands a retreat; its violation splits into
        the part below 0 (the robot closes in) and the part in ``[0, g_j]`` (it retreats too
        slowly). The first gets an extra row ``Gc_j u >= 0`` with weight ``factor * rho_j``; a row
        with ``g_j <= 0`` (approach at most ``-g_j``) is all "closing in": an extra row
        ``Gc_j u >= g_j`` with that weight, merged into the row itself (``(1 + factor) rho_j``)
        where ``Gc_j = G_j``. ``Gc`` is ``qp.contact_rows()``: the direction toward where the
        participant will be at contact (``barriers.contact_rows``), so racing ahead of someone
        overtaking counts as closing in, not as retreat. In a pinch (someone walking at the robot
        from one side, a wall or another person on the other) the released command then stops
        rather than backing into the other side: a contact with a robot that is not closing in is
        not robot-at-fault.
        """
        factor = self.params.release_no_approach_factor
        if factor <= 0.0:
            return qp
        Gc = qp.G if qp.contact_rows is None else qp.contact_rows()
        moved = np.any(Gc != qp.G, axis=1)
        extra = (qp.g > 0.0) | moved  # rows that get a separate no-approach row
        rho = np.where(extra, qp.rho, qp.rho * (1.0 + factor))
        return dataclasses.replace(qp, G=np.concatenate([qp.G, Gc[extra]]),
                                   g=np.concatenate([qp.g, np.minimum(qp.g[extra], 0.0)]),
                                   rho=np.concatenate([rho, qp.rho[extra] * factor]),
                                   slots=np.concatenate([qp.slots, qp.slots[extra]]), contact_rows=None)

    def _osqp(self, qp: FilterQp, accept: Any) -> tuple[Solution, str]:
        """OSQP's two stages (``jppd_cbf.problem``), iteration-capped, every answer re-checked."""
        sol = self.hard_stage.solve(qp, accept)
        stage = "hard"
        if not (sol.status == SOLVED and accept(sol)):
            # primal infeasible: the barriers cannot all hold, so the least-violating command;
            # any other status (iteration cap, inaccurate) or an answer that fails the re-check:
            # the slack form is a second attempt at the same problem (re-checked like any other)
            first = sol.status if sol.status != SOLVED else "solved, re-check failed"
            sol = self.soft_stage.solve(qp, accept)
            stage = "soft" if first == PRIMAL_INFEASIBLE else f"soft after {first!r}"
        return sol, stage

    # ------------------------------------------------------------------------------ parts
    @staticmethod
    def _accepted(sol: Solution, result: Check) -> bool:
        """The float64 re-check (``result``, of ``sol.u``): finite, every hard row within 1e-6, and each
        barrier's violation no larger than the slack the solver reported (0 in the hard stage)."""
        return (result.finite and bool(np.isfinite(sol.s).all()) and result.hard_violation <= TOL
                and bool((result.barrier_violation <= np.maximum(sol.s, 0.0) + TOL).all())
                and bool((sol.s >= -TOL).all()))

    def build_qp(self, request: FilterInput) -> tuple[FilterQp | None, tuple[str, ...]]:
        """This cycle's QP and its barrier labels, or ``(None, ())`` when an input is not finite."""
        p, ctx = self.params, self.context
        robot, limits, dt = request.observation.robot, ctx.robot, ctx.control_period
        v_now = np.asarray(robot.velocity, dtype=np.float64)
        tracks = request.tracks
        smap = request.observation.static_map
        segments, discs = smap.all_segments(), smap.discs
        # ndarray.all() rather than np.all: the filter's budget is a millisecond and numpy's cost per call
        if not (np.isfinite(v_now).all() and np.isfinite(tracks.positions).all()
                and np.isfinite(tracks.velocities).all() and np.isfinite(tracks.radii).all()
                and np.isfinite(segments).all() and np.isfinite(discs).all()):
            return None, ()
        nominal = request.nominal
        if self.unicycle:
            ref = np.array([p.lookahead, 0.0])
            J = np.array([[1.0, 0.0], [0.0, p.lookahead]])
            r_ref = limits.radius + p.lookahead
            hard: HardSet = unicycle_hard_set(float(v_now[0]), limits, dt, p.max_reverse_speed)
            W = np.array([1.0, p.yaw_weight])
            step = limits.max_accel * dt  # the acceleration box and the yaw-rate box hold the hard set
            box_lo = np.array([v_now[0] - step, -limits.max_yaw_rate])
            box_hi = np.array([v_now[0] + step, limits.max_yaw_rate])
        else:
            ref, J, r_ref = np.zeros(2), np.eye(2), limits.radius
            hard = holonomic_hard_set(v_now, limits, dt)
            W = np.ones(2)
            step = limits.max_accel * dt  # the acceleration polygon lies in this square around v_now
            box_lo, box_hi = v_now - step, v_now + step
        u_nom = self._decision(nominal)
        shift = self._sidestep(tracks, v_now, J @ u_nom)
        if shift.any():  # mostly nobody closes in from behind: no 2x2 solve then
            u_nom = u_nom + np.linalg.solve(J, shift)
        n = len(tracks.radii)
        classes = tracks.classes if len(tracks.classes) == n else ("",) * n
        accel = np.array([p.class_accel.get(c, p.participant_accel) for c in classes], dtype=np.float64)
        cov = np.asarray(tracks.covariances, dtype=np.float64)[:, 2:4, 2:4]
        if not np.isfinite(cov).all():  # an unknown velocity is the tracker's problem: brake
            return None, ()
        people = bar.select_participants(ref, tracks.positions, tracks.velocities, tracks.radii, tracks.ids, r_ref,
                                         p.participant_range, p.max_participants, accel, cov)
        if n > people.count:  # the slots may be full: count who was in range but got no row
            gaps = bar.row_norms(tracks.positions - ref[None]) - tracks.radii - r_ref
            self.last_dropped = max(int(np.count_nonzero(gaps <= p.participant_range)) - people.count, 0)
        closest = bar.closest_points_on_segments(ref, segments)  # (S, 2) for the walls' rows and the scan's test
        static = bar.select_static(ref, segments, discs, r_ref, p.segment_range, p.max_static, closest)
        scan = request.observation.scan
        points = scan.points() if scan is not None and p.scan_obstacles else np.zeros((0, 2))
        if not np.isfinite(points).all():
            return None, ()
        if p.scan_velocity and p.scan_obstacles and scan is not None:
            unexplained = self._moving_scan(request, ref, points, segments, discs, tracks, r_ref, closest)
        else:
            unexplained = bar.select_scan(ref, points, segments, discs, tracks.positions, tracks.radii, r_ref,
                                          p.scan_range, p.scan_obstacles, p.scan_explained, p.scan_accel,
                                          p.scan_separation, p.scan_speed)
        obstacles = bar.concat(people, static, unexplained)
        rows = bar.barrier_rows(ref, J, obstacles, r_ref, p.margin, p.alpha, dt,
                                p.brake_decel_fraction * limits.max_accel, p.velocity_sigmas, p.robust_cbf,
                                credit_opening=p.credit_opening)
        contact = (functools.partial(bar.contact_rows, ref, J, obstacles, r_ref, p.margin, p.contact_horizon)
                   if p.contact_horizon > 0.0 else None)  # only the soft stage needs them
        slots = np.concatenate([np.arange(people.count), p.max_participants + np.arange(static.count),
                                p.max_participants + p.max_static + np.arange(unexplained.count)]).astype(int)
        qp = FilterQp(u_nom=u_nom, W=W, rho=self.slot_weights[slots], slots=slots, G=rows.G, g=rows.g, H=hard.H,
                      lower=hard.lower, upper=hard.upper, box_lo=box_lo, box_hi=box_hi, contact_rows=contact)
        finite_lower = qp.lower[np.isfinite(qp.lower)]
        data = np.concatenate([qp.u_nom, qp.G.ravel(), qp.g, qp.H.ravel(), qp.upper, finite_lower])
        # NaN, inf, or magnitudes no base reaches (1e308 overflows OSQP's data checks, which then
        # print and keep the old problem): not a problem to solve, brake instead (|NaN| <= x is
        # False, so the bound is the finiteness check too)
        if not ((np.abs(data) <= MAX_ABS).all() and not np.isnan(qp.lower).any()):
            return None, ()
        return qp, rows.labels

    def _decision(self, command: Command) -> np.ndarray:
        """A command as the QP's decision: ``(vx, yaw_rate)`` (unicycle) or ``(vx, vy)`` (holonomic)."""
        return np.array([command.vx, command.yaw_rate] if self.unicycle else [command.vx, command.vy])

    def _sidestep(self, tracks: Any, v_now: np.ndarray, target: np.ndarray) -> np.ndarray:
        """The sideways velocity [m/s] (of the reference point) out of an overtaker's path (``jppd_cbf.sidestep``)."""
        p = self.params
        v_centre = np.array([v_now[0], 0.0]) if self.unicycle else v_now
        return sidestep(tracks.positions, tracks.velocities, tracks.radii, self.context.robot.radius, v_centre,
                        target, p.sidestep_horizon, p.sidestep_clearance, p.sidestep_gain, p.sidestep_speed,
                        p.sidestep_min_closing)

    def _moving_scan(self, request: FilterInput, ref: np.ndarray, points: np.ndarray, segments: np.ndarray,
                     discs: np.ndarray, tracks: Any, r_ref: float, closest: np.ndarray) -> bar.Obstacles:
        """The unexplained returns with closing speeds estimated against the previous scan's (``scan_velocity``).

        Kept between cycles in the world frame; a previous scan more than ``MAX_SCAN_GAP`` old, or
        not older than this one, gives no estimate (the constant floor ``scan_speed`` holds).
        """
        p = self.params
        frame, stamp = request.observation.frame, float(request.observation.scan.stamp)
        pts, gaps = bar.unexplained_returns(ref, points, segments, discs, tracks.positions, tracks.radii, r_ref,
                                            p.scan_range, p.scan_explained, closest)
        closing = None
        if self.previous_scan is not None:
            before, then = self.previous_scan
            dt = stamp - then
            if 0.0 < dt <= MAX_SCAN_GAP:
                closing = np.minimum(bar.scan_closing_speeds(ref, pts, frame.points_to_frame(before), dt),
                                     p.scan_speed_max)
        if self.previous_scan is None or stamp > self.previous_scan[1]:
            self.previous_scan = (frame.points_to_world(pts), stamp)
        return bar.pick_scan(pts, gaps, p.scan_obstacles, p.scan_accel, p.scan_separation, p.scan_speed, closing)

    def _command(self, u: np.ndarray, nominal: Command) -> Command:
        if self.unicycle:
            return Command(float(u[0]), 0.0, float(u[1]))
        w = self.context.robot.max_yaw_rate  # a holonomic disc may turn freely: keep the nominal's
        return Command(float(u[0]), float(u[1]), float(np.clip(nominal.yaw_rate, -w, w)))

    def _brake(self, request: FilterInput, reason: str, solver_status: str, barrier_rows: int = 0) -> FilterResult:
        """The declared fallback: brake at ``max_accel`` along the current velocity (never reverse)."""
        self.counters["brake"] += 1
        try:
            command = brake_command(np.asarray(request.observation.robot.velocity, dtype=np.float64),
                                    self.context.robot, self.context.control_period)
        except Exception:  # noqa: BLE001 - a malformed state still gets a finite command
            command = Command.stop()
        if not command.is_finite():  # brake_command overflows for |v| ~ 1e308
            command = Command.stop()
        nominal = request.nominal
        diff = np.array([command.vx - nominal.vx, command.vy - nominal.vy])
        correction = float(np.linalg.norm(diff)) if np.all(np.isfinite(diff)) else math.inf
        return FilterResult(stamp=request.observation.stamp, command=command, nominal=nominal, status="brake",
                            slack=0.0, diagnostics={"reason": reason, "solver_status": solver_status,
                                                    "correction_norm": correction, "active_constraints": 0,
                                                    "active_barriers": [], "slack": 0.0, "slacks": {},
                                                    "barrier_rows": barrier_rows, "iterations": 0,
                                                    "polished": False, "counters": dict(self.counters),
                                                    "dropped_agents": self.last_dropped})

    def _diagnostics(self, qp: FilterQp, labels: tuple[str, ...], u: np.ndarray, result: Any, status: str,
                     iterations: int, polished: bool, correction: float) -> dict[str, Any]:
        active = [labels[j] for j in result.barrier_active.nonzero()[0]]
        slacks = {labels[j]: float(result.barrier_violation[j]) for j in (result.barrier_violation > TOL).nonzero()[0]}
        return {"correction_norm": correction, "active_constraints": int(result.hard_active + len(active)),
                "active_barriers": active, "slack": float(np.max(result.barrier_violation, initial=0.0)),
                "slacks": slacks, "solver_status": status, "barrier_rows": qp.barriers, "iterations": iterations,
                "polished": polished, "counters": dict(self.counters), "dropped_agents": self.last_dropped}
