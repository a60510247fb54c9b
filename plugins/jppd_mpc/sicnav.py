"""Planner ``sicnav``: a SICNav-like bilevel MPC (Samavi et al., 2024) solved with CasADi/ipopt.

Parameters (``stack.planner.params``):

| name | type | default | unit | meaning |
|---|---|---|---|---|
| ``horizon_steps`` | int >= 2 | 10 | - | K of the bilevel NLP (the plan is padded to ``context.horizon_steps``) |
| ``max_participants`` | int >= 0 | 4 | - | nearest participants modelled with an inner ORCA problem |
| ``max_static`` | int >= 0 | 8 | - | nearest static features (capsule distance, as in ``mpc_cv``) |
| ``sensing_range`` | float > 0 | 5.0 | m | participants / features farther (edge to edge) are ignored |
| ``orca_time_horizon`` | float > 0 | 0.5 | s | inner ORCA: the gap to the robot may not close sooner than this |
| ``orca_responsibility`` | float in (0, 1] | 0.5 | - | inner ORCA: share of the avoidance a participant takes |
| ``orca_radius_margin`` | float >= 0 | 0.0 | m | inner ORCA: added to the sum of radii |
| ``orca_speed_factor`` | float >= 1 | 1.3 | - | a participant's speed cap: factor x its preferred speed ... |
| ``orca_min_speed`` | float > 0 | 0.6 | m/s | ... but at least this |
| ``complementarity_eps`` | float > 0 | 1e-3 | - | relaxation of ``lambda g <= eps`` |
| ``clearance_margin`` | float >= 0 | 0.15 | m | robot-participant clearance beyond the radii (soft) |
| ``static_margin`` | float >= 0 | 0.1 | m | robot-static clearance (soft) |
| ``static_weight`` | float > 0 | 10.0 | - | static slack costs this many times a participant's |
| ``goal_weight`` | float > 0 | 1.0 | 1/m^2 | tracking of the straight-line reference |
| ``smooth_weight`` | float >= 0 | 5.0 | s^2/m^2 | squared velocity changes of the robot |
| ``disturbance_weight`` | float >= 0 | 3.0 | s^2/m^2 | how much the robot minds making participants deviate from their preferred velocity |
| ``slack_weight`` | float > 0 | 200.0 | 1/m | linear penalty of clearance slack (and of inner ORCA slack) |
| ``slack_weight_sq`` | float >= 0 | 2000.0 | 1/m^2 | quadratic penalty of clearance slack |
| ``max_iter`` | int >= 1 | 100 | - | ipopt's iteration cap (no time cap) |

Inner problem, per participant j and step k (its ORCA response to the robot's *plan*):
``v_jk = argmin |v - v_pref_jk|^2 s.t. n_jk . v <= b_jk + sigma_jk, |v|^2 <= vmax_j^2`` where
``n_jk`` is the unit vector from the participant to the robot's planned position, ``d_jk`` their
distance, ``R_j`` the radii plus ``orca_radius_margin``, and, with ORCA's linearised velocity
obstacle (the gap may not close within ``tau``) shifted by the participant's share ``rho``,
``b_jk = (1 - rho) n . v_j,k-1 + rho (n . u_k + (d_jk - R_j) / tau)`` (``u_k`` the robot's
planned velocity, ``v_j,-1`` the tracked velocity). ``sigma_jk >= 0`` is an outer-level slack
(penalised like clearance slack) that keeps the inner set non-empty when the robot's plan leaves
no ORCA-feasible velocity. The inner QP is replaced by its KKT conditions: stationarity
``2 (v - v_pref) + lambda_1 n + 2 lambda_2 v = 0``, primal feasibility, ``lambda >= 0``, and relaxed
complementarity ``lambda_i g_i <= complementarity_eps``. Positions ``h_j,k+1 = h_jk + v_jk dt``.
The preferred velocities ``v_pref_jk`` are the participant's forecast velocities (from the
configured predictor; constant velocity by default), so predictions give the intent and the inner
ORCA the response to the robot. Participants ignore static geometry and each other in the inner
problem (a simplification of SICNav, which also couples participants among themselves).

The inner ORCA parameters are this planner's own model, chosen on episode seeds >= 1000 with
``python -m jppd_mpc.tune_inner_orca --episodes 2`` (episodes 1000-1001 of plaza, corridor and
blind corner with ``mpc_cv`` driving; 3,721 participant-cycles within 3 m, 1 s rollouts of the
inner model along the robot's actual path against what participants actually did): the best grid
point was ``tau = 0.5 s``, margin 0 (mean displacement error 0.10026-0.10030 m for every
``rho`` in 0.25-1.0, constant velocity 0.10041 m; longer horizons and margins were worse, e.g.
``tau = 1 s`` 0.1011 m). ``rho`` was indistinguishable, so the reciprocal 0.5 is kept; the speed
cap (``orca_speed_factor``, ``orca_min_speed``) was set by hand, not tuned. None of them is the
simulator's participant parameters (its model is never read). ``disturbance_weight`` = 3.0 was
chosen over 0.5 on a head-on walker that never yields (episode seeds 1000-1001; clearance 0.13 m
against 0.001-0.03 m): a robot that expects people to give way cuts close. Robot model, static
features, reference, warm start and fallback (``SolverFailure``; the loop brakes and counts it)
are those of ``mpc_cv`` (``jppd_mpc.base``).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import casadi as ca
import numpy as np

from jppd_core.interfaces import ComponentContext
from jppd_core.types import Forecast, Observation, Tracks
from jppd_mpc.base import MpcPlannerBase, goal_reference
from jppd_mpc.params import SicnavParams
from jppd_mpc.mpc_cv import REF_MARGIN, SLACK_EPS, slack_cost, soft_plus, static_violations
from jppd_mpc.robot_model import build_robot, robot_parameters, rollout
from jppd_mpc.scene import participant_slots, repair_reference, static_slots
from jppd_mpc.solver import NlpSolver


def inner_orca_numpy(p: SicnavParams, robot_pos: np.ndarray, robot_vel: np.ndarray, h0: np.ndarray,
                     v0: np.ndarray, v_pref: np.ndarray, radius_sum: np.ndarray, vmax: np.ndarray,
                     dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The inner ORCA responses to a given robot plan, solved directly (for the initial guess).

    Args:
        robot_pos: (K + 1, 2) robot positions from now (or (K + 1, J, 2): one robot path per row);
            robot_vel: (K, 2) its velocities (or (K, J, 2)).
        h0, v0: (J, 2) participants' positions and velocities now; v_pref: (J, K, 2).
        radius_sum: (J,) [m] R_j; vmax: (J,) [m/s].
    Returns:
        v (J, K, 2), lambda_1 (J, K), lambda_2 (J, K), sigma (J, K) consistent with the KKT rows.
    """
    J, K = v_pref.shape[:2]
    v, lam1, lam2, sig = np.zeros((J, K, 2)), np.zeros((J, K)), np.zeros((J, K)), np.zeros((J, K))
    h, prev = h0.copy(), v0.copy()
    rho, tau = p.orca_responsibility, p.orca_time_horizon
    for k in range(K):
        rp = robot_pos[k] if robot_pos.ndim == 3 else robot_pos[k][None]
        rv = robot_vel[k] if robot_vel.ndim == 3 else robot_vel[k][None]
        rel = rp - h
        d = np.sqrt(np.sum(rel * rel, axis=1) + 1e-6)
        n = rel / d[:, None]
        b = (1 - rho) * np.sum(n * prev, axis=1) + rho * (np.sum(n * rv, axis=1) + (d - radius_sum) / tau)
        vp = v_pref[:, k]
        excess = np.sum(n * vp, axis=1) - b
        vk = vp - np.maximum(excess, 0.0)[:, None] * n  # projection on the half-plane
        speed = np.linalg.norm(vk, axis=1)
        over = speed > vmax
        vk[over] *= (vmax[over] / speed[over])[:, None] * 0.999
        g1 = b - np.sum(n * vk, axis=1)
        sig[:, k] = np.maximum(-g1, 0.0) + 1e-4
        lam1[:, k] = np.where(excess > 0, 2.0 * np.maximum(np.sum((vp - vk) * n, axis=1), 0.0), 0.0)
        v[:, k] = vk
        h = h + vk * dt
        prev = vk
    return v, lam1, lam2, sig


class SicnavPlanner(MpcPlannerBase):
    """Bilevel MPC: the robot plans with the participants' ORCA responses inside (KKT)."""

    name = "sicnav"
    uses_predictions = True

    def __init__(self, context: ComponentContext, params: SicnavParams | Mapping[str, Any] | None = None):
        self.params = SicnavParams.model_validate(params if params is not None else {})
        super().__init__(context, self.params.horizon_steps)

    @classmethod
    def from_params(cls, params: Mapping[str, Any], context: ComponentContext) -> "SicnavPlanner":
        return cls(context, params)

    def _build(self) -> NlpSolver:
        p, K, dt = self.params, self.steps, self.context.control_period
        limits = self.context.robot
        robot = build_robot(limits, dt, K)
        J, S = p.max_participants, p.max_static
        ref = ca.SX.sym("ref", K, 2)
        h0 = ca.SX.sym("h0", J, 2)
        v0 = ca.SX.sym("hv0", J, 2)
        v_pref = ca.SX.sym("v_pref", J * K, 2)
        need = ca.SX.sym("need", J)  # clearance robot-participant (soft)
        radius_sum = ca.SX.sym("radius_sum", J)  # inner ORCA radii
        vmax = ca.SX.sym("vmax", J)
        mask = ca.SX.sym("mask", J)
        seg_a, seg_b = ca.SX.sym("seg_a", S, 2), ca.SX.sym("seg_b", S, 2)
        seg_need, seg_mask = ca.SX.sym("seg_need", S), ca.SX.sym("seg_mask", S)
        hv = ca.SX.sym("hv", J * K, 2)  # participants' velocities (inner decision)
        lam = ca.SX.sym("lam", J * K, 2)  # multipliers of (ORCA half-plane, speed limit)
        sig = ca.SX.sym("sig", J * K)  # outer slack of the ORCA half-plane
        rho, tau, eps = p.orca_responsibility, p.orca_time_horizon, p.complementarity_eps
        robot_pos = [ca.SX.zeros(2)] + robot.positions
        eq, ineq, comp, viol = [], [], [], []
        disturbance = 0
        for j in range(J):
            h, prev = h0[j, :].T, v0[j, :].T
            for k in range(K):
                i = j * K + k
                v, vp = hv[i, :].T, v_pref[i, :].T
                rel = robot_pos[k] - h
                d = ca.sqrt(ca.sumsqr(rel) + 1e-6)
                n = rel / d
                b = (1 - rho) * ca.dot(n, prev) + rho * (ca.dot(n, robot.velocities[k]) + (d - radius_sum[j]) / tau)
                g1 = b + sig[i] - ca.dot(n, v)
                g2 = vmax[j] ** 2 - ca.sumsqr(v)
                eq.append(2 * (v - vp) + lam[i, 0] * n + 2 * lam[i, 1] * v)
                ineq += [g1, g2]
                comp += [lam[i, 0] * g1, lam[i, 1] * g2]
                disturbance = disturbance + mask[j] * ca.sumsqr(v - vp)
                h = h + v * dt
                prev = v
                dist = ca.sqrt(ca.sumsqr(robot.positions[k] - h) + 1e-6)
                viol.append(mask[j] * (need[j] - dist))
        track = sum(ca.sumsqr(robot.positions[k] - ref[k, :].T) for k in range(K))
        slack_p = soft_plus(ca.vertcat(*viol), SLACK_EPS) if viol else ca.SX.zeros(0)
        slack_s = soft_plus(ca.vertcat(*static_violations(robot.positions, seg_a, seg_b, seg_need, seg_mask)),
                            SLACK_EPS) if S else ca.SX.zeros(0)
        slack = ca.vertcat(slack_p, slack_s)
        f = (p.goal_weight * track + p.smooth_weight * robot.effort + p.disturbance_weight * disturbance
             + slack_cost(slack_p, p.slack_weight, p.slack_weight_sq)
             + p.static_weight * slack_cost(slack_s, p.slack_weight, p.slack_weight_sq)
             + slack_cost(sig, p.slack_weight, p.slack_weight_sq))
        n_eq, n_in = 2 * len(eq), len(ineq)
        g = ca.vertcat(robot.g, *eq, *ineq, *comp)
        n_r = int(robot.g.numel())
        w = ca.vertcat(robot.w, ca.vec(hv), ca.vec(lam), sig)
        n_inner = 2 * J * K
        lbw = np.concatenate([robot.lbw, np.full(n_inner, -np.inf), np.zeros(n_inner), np.zeros(J * K)])
        ubw = np.concatenate([robot.ubw, np.full(n_inner, np.inf), np.full(n_inner, np.inf), np.full(J * K, np.inf)])
        lbg = np.concatenate([robot.lbg, np.zeros(n_eq), np.zeros(n_in), np.full(len(comp), -np.inf)])
        ubg = np.concatenate([robot.ubg, np.zeros(n_eq), np.full(n_in, np.inf), np.full(len(comp), eps)])
        return NlpSolver(
            w, {"robot": robot.p, "ref": ref, "h0": h0, "hv0": v0, "v_pref": v_pref, "need": need,
                "radius_sum": radius_sum, "vmax": vmax, "mask": mask, "seg_a": seg_a, "seg_b": seg_b,
                "seg_need": seg_need, "seg_mask": seg_mask},
            f, g, lbw, ubw, lbg, ubg, hard_rows=np.arange(int(g.numel())), max_iter=p.max_iter,
            hard_tol=1e-3, name="sicnav", extra_outputs={"slack": slack, "inner_slack": sig},
        )

    def _values(self, observation: Observation, tracks: Tracks, forecast: Forecast | None,
                guess_positions: np.ndarray) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        p, K, dt, limits = self.params, self.steps, self.context.control_period, self.context.robot
        J = p.max_participants
        slots = participant_slots(tracks, forecast, K, dt, J, 1, limits.radius, p.sensing_range)
        # Preferred (intended) velocities: the forecast's step-to-step velocities.
        steps = np.concatenate([slots.positions[:, None], slots.centres], axis=1)  # (J, K + 1, 2)
        v_pref = np.diff(steps, axis=1) / dt
        v_pref[slots.mask == 0] = 0.0
        pref_speed = np.linalg.norm(v_pref, axis=-1).max(axis=1, initial=0.0)
        static = static_slots(observation.static_map, p.max_static, p.sensing_range)
        ref = goal_reference(observation.goal.position, K, dt, limits.max_speed, limits.max_accel)
        values = {
            "robot": robot_parameters(limits, observation.robot.velocity, observation.robot.heading),
            "ref": repair_reference(ref, observation.static_map, limits.radius + p.static_margin + REF_MARGIN),
            "h0": slots.positions,
            "hv0": np.where(slots.mask[:, None] > 0, slots.velocities, 0.0),
            "v_pref": v_pref.reshape(-1, 2),
            "need": limits.radius + slots.radii + p.clearance_margin,
            "radius_sum": limits.radius + slots.radii + p.orca_radius_margin,
            "vmax": np.maximum(p.orca_speed_factor * pref_speed, p.orca_min_speed),
            "mask": slots.mask,
            "seg_a": static.a, "seg_b": static.b,
            "seg_need": static.rho + limits.radius + p.static_margin, "seg_mask": static.mask,
        }
        return values, {"participants": int(slots.mask.sum()), "static_features": int(static.mask.sum()),
                        "dropped_agents": slots.dropped}

    def _full_guess(self, w0: np.ndarray, values: dict[str, np.ndarray]) -> np.ndarray:
        p, K, dt = self.params, self.steps, self.context.control_period
        J = p.max_participants
        limits = self.context.robot
        heading = 0.0 if limits.kinematics == "holonomic" else float(values["robot"][1])
        pos = np.vstack([np.zeros((1, 2)), rollout(limits, w0, dt, heading)])
        vel = np.diff(pos, axis=0) / dt if limits.kinematics == "unicycle" else w0.reshape(K, 2)
        v, lam1, lam2, sig = inner_orca_numpy(p, pos, vel, values["h0"], values["hv0"],
                                              values["v_pref"].reshape(J, K, 2), values["radius_sum"],
                                              values["vmax"], dt)
        lam = np.stack([lam1, lam2], axis=-1).reshape(-1, 2)
        return np.concatenate([w0, v.reshape(-1, 2).reshape(-1, order="F"), lam.reshape(-1, order="F"),
                               sig.reshape(-1)])

    def _plan(self, observation: Observation, tracks: Tracks, forecast: Forecast | None):  # type: ignore[override]
        plan = super()._plan(observation, tracks, forecast)
        result = self.last_result
        if result is not None and "inner_slack" in result.extras:
            plan.diagnostics["max_inner_slack"] = float(np.max(result.extras["inner_slack"], initial=0.0))
        return plan
