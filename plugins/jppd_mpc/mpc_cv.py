"""Planner ``mpc_cv``: nonlinear MPC with predicted participants as non-convex clearance constraints.

Parameters (``stack.planner.params``):

| name | type | default | unit | meaning |
|---|---|---|---|---|
| ``max_participants`` | int >= 0 | 6 | - | nearest participants constrained (fixed slots, masked) |
| ``samples_per_participant`` | int >= 1 | 1 | - | highest-weighted forecast samples kept per participant, each its own slot |
| ``max_static`` | int >= 0 | 8 | - | nearest static features (wall segments, polygon edges, discs) kept clear of |
| ``sensing_range`` | float > 0 | 5.0 | m | participants / static features farther (edge to edge) are ignored |
| ``clearance_margin`` | float >= 0 | 0.15 | m | kept beyond the sum of radii from participants |
| ``static_margin`` | float >= 0 | 0.1 | m | kept from static features |
| ``static_weight`` | float > 0 | 10.0 | - | static slack costs this many times a participant's (walls do not move) |
| ``goal_weight`` | float > 0 | 1.0 | 1/m^2 | tracking of the straight-line reference to the goal |
| ``smooth_weight`` | float >= 0 | 5.0 | s^2/m^2 | squared velocity changes (yaw-rate changes, scaled, on a unicycle) |
| ``slack_weight`` | float > 0 | 200.0 | 1/m | linear penalty of clearance slack |
| ``slack_weight_sq`` | float >= 0 | 2000.0 | 1/m^2 | quadratic penalty of clearance slack |
| ``max_iter`` | int >= 1 | 100 | - | ipopt's iteration cap (no time cap: deterministic) |

Problem (K = ``context.horizon_steps`` steps of ``dt = context.control_period``, built once,
re-solved every cycle): the robot model of ``jppd_mpc.robot_model`` (holonomic double integrator
in velocity form, or unicycle), cost ``goal_weight sum |p_k - r_k|^2 + smooth_weight * effort +
slack costs`` with ``r_k`` the straight line to the goal at ``min(max_speed, sqrt(2 max_accel d),
d / dt)``; per participant slot j and step k the soft clearance
``|p_k - o_jk| >= r_robot + r_j + clearance_margin - s_jk``, ``s_jk >= 0``; per static slot s
``dist(p_k, capsule_s) >= r_robot + static_margin - s'_sk`` (exact distance to the segment or
disc, ``jppd_mpc.scene``), its slack costing ``static_weight`` times more. The slacks are
eliminated in closed form: ``min_{s >= v} w1 s + w2 s^2`` is reached at ``s = max(0, v)``, so the
objective carries ``w1 s + w2 s^2`` of the smooth ``s = (v + sqrt(v^2 + 1e-6)) / 2`` (within
0.5 mm of ``max(0, v)``) and the NLP keeps only the robot's hard rows: it is always feasible and
small (2 K variables), which is what makes a warm re-solve take a few milliseconds. The
reference ``r_k`` is moved out of static props first (``repair_reference``), else a prop on the
straight line holds the robot in front of it (a local minimum).

Predictions: ``o_jk`` come from the forecast given by the configured predictor (the default,
``constant_velocity``, makes this a constant-velocity MPC); each participant contributes its
``samples_per_participant`` highest-weighted samples (all of them as constraints, not their
mean). Participants without a forecast row (or no forecast) are extrapolated at constant
velocity.

Warm start, fallback and iteration cap: ``jppd_mpc.base`` (declared fallback: raise
``SolverFailure``, the loop brakes and counts it; forced failures through
``context.faults.force_failure("planner", stamp)``). Command: holonomic, the first
velocity (``velocity_to_command``); unicycle, the first (v, omega).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import casadi as ca
import numpy as np

from jppd_core.interfaces import ComponentContext
from jppd_core.types import Forecast, Observation, Tracks
from jppd_mpc.base import MpcPlannerBase, goal_reference
from jppd_mpc.params import MpcCvParams
from jppd_mpc.robot_model import build_robot, robot_parameters
from jppd_mpc.scene import participant_slots, repair_reference, static_slots
from jppd_mpc.solver import NlpSolver

SLACK_EPS = 1e-3  # [m] smoothing of max(0, violation)
REF_MARGIN = 0.05  # [m] the reference keeps this beyond the static margin


def soft_plus(v: ca.SX, eps: float) -> ca.SX:
    """Smooth ``max(0, v)``: ``(v + sqrt(v^2 + eps^2)) / 2`` (within eps / 2 of it everywhere)."""
    return 0.5 * (v + ca.sqrt(v * v + eps * eps))


def slack_cost(slack: ca.SX, linear: float, quadratic: float) -> ca.SX:
    """``linear sum(s) + quadratic sum(s^2)`` (0 for an empty slack vector)."""
    if slack.numel() == 0:
        return ca.SX(0)
    return linear * ca.sum1(slack) + quadratic * ca.sumsqr(slack)


def clearance_violations(positions: list, centres: ca.SX, need: ca.SX, mask: ca.SX) -> list:
    """``mask_j (need_j - |p_k - o_jk|)`` for J slots x K steps (> 0: clearance violated) [m]."""
    K, out = len(positions), []
    for j in range(need.numel()):
        for k, p in enumerate(positions):
            d = ca.sqrt(ca.sumsqr(p - centres[j * K + k, :].T) + 1e-6)
            out.append(mask[j] * (need[j] - d))
    return out


def static_violations(positions: list, a: ca.SX, b: ca.SX, need: ca.SX, mask: ca.SX) -> list:
    """``mask_s (need_s - dist(p_k, segment a_s b_s))`` for S capsule slots x K steps [m].

    The distance to a segment (a disc: a = b) is C1 outside it, so ipopt sees exact geometry.
    """
    out = []
    for s in range(need.numel()):
        ab = b[s, :].T - a[s, :].T
        for p in positions:
            t = ca.fmin(ca.fmax(ca.dot(p - a[s, :].T, ab) / (ca.sumsqr(ab) + 1e-9), 0.0), 1.0)
            d = ca.sqrt(ca.sumsqr(p - a[s, :].T - t * ab) + 1e-6)
            out.append(mask[s] * (need[s] - d))
    return out


class MpcCvPlanner(MpcPlannerBase):
    """Nonlinear MPC (ipopt) against the forecast participants and the static map."""

    name = "mpc_cv"
    uses_predictions = True

    def __init__(self, context: ComponentContext, params: MpcCvParams | Mapping[str, Any] | None = None):
        self.params = MpcCvParams.model_validate(params if params is not None else {})
        super().__init__(context, context.horizon_steps)

    @classmethod
    def from_params(cls, params: Mapping[str, Any], context: ComponentContext) -> "MpcCvPlanner":
        return cls(context, params)

    @property
    def participant_slot_count(self) -> int:
        return self.params.max_participants * self.params.samples_per_participant

    def _build(self) -> NlpSolver:
        p, K, dt = self.params, self.steps, self.context.control_period
        robot = build_robot(self.context.robot, dt, K)
        J, S = self.participant_slot_count, p.max_static
        ref = ca.SX.sym("ref", K, 2)
        centres = ca.SX.sym("centres", J * K, 2)
        need = ca.SX.sym("need", J)
        mask = ca.SX.sym("mask", J)
        seg_a = ca.SX.sym("seg_a", S, 2)
        seg_b = ca.SX.sym("seg_b", S, 2)
        seg_need = ca.SX.sym("seg_need", S)
        seg_mask = ca.SX.sym("seg_mask", S)
        track = sum(ca.sumsqr(robot.positions[k] - ref[k, :].T) for k in range(K))
        # Slack in closed form: min over s >= v of (w1 s + w2 s^2) is attained at s = max(0, v).
        # Walls do not move: their slack costs static_weight times more than a participant's.
        slack_p = soft_plus(ca.vertcat(*clearance_violations(robot.positions, centres, need, mask)), SLACK_EPS)
        slack_s = soft_plus(ca.vertcat(*static_violations(robot.positions, seg_a, seg_b, seg_need, seg_mask)),
                            SLACK_EPS)
        slack = ca.vertcat(slack_p, slack_s)
        f = (p.goal_weight * track + p.smooth_weight * robot.effort
             + slack_cost(slack_p, p.slack_weight, p.slack_weight_sq)
             + p.static_weight * slack_cost(slack_s, p.slack_weight, p.slack_weight_sq))
        return NlpSolver(
            robot.w, {"robot": robot.p, "ref": ref, "centres": centres, "need": need, "mask": mask,
                      "seg_a": seg_a, "seg_b": seg_b, "seg_need": seg_need, "seg_mask": seg_mask},
            f, robot.g, lbw=robot.lbw, ubw=robot.ubw, lbg=robot.lbg, ubg=robot.ubg,
            hard_rows=np.arange(int(robot.g.numel())), max_iter=p.max_iter, name="mpc_cv",
            extra_outputs={"slack": slack},
        )

    def _values(self, observation: Observation, tracks: Tracks, forecast: Forecast | None,
                guess_positions: np.ndarray) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        p, K, dt, limits = self.params, self.steps, self.context.control_period, self.context.robot
        slots = participant_slots(tracks, forecast, K, dt, self.participant_slot_count, p.samples_per_participant,
                                  limits.radius, p.sensing_range)
        static = static_slots(observation.static_map, p.max_static, p.sensing_range)
        ref = goal_reference(observation.goal.position, K, dt, limits.max_speed, limits.max_accel)
        values = {
            "robot": robot_parameters(limits, observation.robot.velocity, observation.robot.heading),
            "ref": repair_reference(ref, observation.static_map, limits.radius + p.static_margin + REF_MARGIN),
            "centres": slots.centres.reshape(-1, 2),
            "need": limits.radius + slots.radii + p.clearance_margin,
            "mask": slots.mask,
            "seg_a": static.a,
            "seg_b": static.b,
            "seg_need": static.rho + limits.radius + p.static_margin,
            "seg_mask": static.mask,
        }
        return values, {"participants": int(slots.mask.sum()), "static_features": int(static.mask.sum()),
                        "dropped_agents": slots.dropped}

    def _full_guess(self, w0: np.ndarray, values: dict[str, np.ndarray]) -> np.ndarray:
        return w0
