"""The JPPD planner: joint flow-matching sampling + guidance + risk-aware selection, one cycle.

One cycle: preprocessing (canonical frame, slots, static grid) -> condition encoding (once) ->
S sampler steps over M joint samples in one batch, guided late in the flow -> risk-aware selection
-> the first segment executes (``trajectory_to_command``) and the loop replans. The participant
rows come back as ``Plan.participant_futures`` (M equally weighted samples) so closed-loop
prediction error is scored; the robot rows of all samples are in ``diagnostics["robot_samples"]``.

Parameters (``stack.planner.params``; the registered variants preset some):

| key | default | meaning |
|---|---|---|
| checkpoint | the variant's shipped file | path of a JPPD checkpoint |
| steps | 10 | sampler network evaluations S |
| samples | 16 | joint samples M |
| method | euler | `euler`, `midpoint` or `heun` (second order at equal evaluations) |
| ddpm_eta | 0 | DDPM checkpoints: 0 DDIM, 1 the ancestral DDPM sampler (`jppd_ddpm`), both over the S steps |
| guidance | dspg | the planner's default guidance (`dspg`, `fixed_repulsion` or `none`): the one `build_stack` builds and hands it when the scenario's `stack.guidance` is `none` or absent; a scenario naming one (`guidance: {type: fixed_repulsion}`) replaces it (`use_guidance`) |
| lambda_max, rho0 | 5.0, 0.5 | guidance ramp lambda_max * clip((rho - rho0)/(1 - rho0), 0, 1) |
| guide_rows | robot | `robot` or `all` rows receive the gradient |
| guide_clip | 1.0 | max norm of a waypoint's gradient (normalised units) |
| guide_grad | analytic | DSPG's gradient: pairwise and static terms in closed form, occupancy by autograd on the head's per-cycle constants; `autograd` the whole cost (reference) |
| guide_occupancy | true | the learned occupancy term in the guidance gradient (false: pairwise and static only; the selector's R keeps the occupancy) |
| risk_over | all | selection risk against `all` samples + constant velocity (O(M^2); `all_exact` the same), `all_quantiles` (O(M log M) approximation of `all`, selection.py), or `own` rows |
| risk_groups | 4 | `all_quantiles`: groups G per participant and step (2 G representatives; exact for M <= 2 G) |
| w_consistency | 1.0 | selection weight of the change of command the candidate would make [1/(m/s)] |
| keep_previous | false | the last selected plan, shifted one step, joins the samples as a candidate (a steady command) |
| warm_start | false | start from the previous plan shifted one step, re-noised to `warm_rho` |
| warm_rho | 0.5 | flow time of the warm start |
| sampler | flow | `flow`: the flow integrated in `steps` (the reference); `shortcut`: a distilled shortcut checkpoint (default `jppd_shortcut.pt`, `jppd train configs/distill_jppd.yaml`) in `steps` jumps of 1 / steps, 1 to 16, one evaluation each, the reference's summed guidance spread over them (sampler.py) |
| segment_steps | 5 | the executed segment: a holonomic base commands the mean velocity over its first steps |
| threads | 1 | torch intra-op threads (more only on an otherwise idle machine: OpenMP threads spin under contention) |
| seed_offset | 0 | added to the episode seed of the sampler's noise |
"""

from __future__ import annotations

import time
from collections.abc import Mapping
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import torch

from jppd_core.adapters import trajectory_to_command
from jppd_core.checkpoints import find_checkpoint
from jppd_core.errors import UserError
from jppd_core.interfaces import ComponentContext, Guidance, Planner, context_value
from jppd_core.types import Command, Forecast, Observation, Plan, Tracks
from jppd_joint.checkpoint import JointModel, load_checkpoint
from jppd_joint.comfort import comfortable_velocity, min_clearance
from jppd_joint.ego_context import EgoContext
from jppd_joint.model_config import ModelConfig
from jppd_joint.planner_params import SHORTCUT_CHECKPOINT, JointPlannerParams
from jppd_joint.features import CLASS_CODES, Condition, build_condition, rotate_discs
from jppd_joint.safety_cost import CostWeights, StaticGeometry
from jppd_joint.sampler import GuidanceSettings, JointSampler, SampleSet
from jppd_joint.selection import SelectionWeights, hold_at_goal, select, speed_limited

CHECKPOINT_DIR = Path(__file__).resolve().parent / "checkpoints"


def resolve_checkpoint(name: str, key: str = "planner.params.checkpoint") -> Path:
    """A path, or a bare file name looked up in ``JPPD_CHECKPOINT_DIR``'s ``jppd_joint/checkpoints``
    and then the clone's shipped checkpoints (``jppd_core.checkpoints.find_checkpoint``)."""
    made = ("distil one with `jppd train configs/distill_jppd.yaml`" if name == SHORTCUT_CHECKPOINT
            else "train one with `jppd train configs/train_jppd.yaml`")
    return find_checkpoint(name, "jppd_joint", CHECKPOINT_DIR.parent, key, hint=f"{made} (docs/jppd.md)")


def trusts_checkpoints(params: Any, context: ComponentContext) -> bool:
    """``trust_checkpoint`` in the params, or ``--trust-checkpoint`` (``context.trust_checkpoint``)."""
    return bool(getattr(params, "trust_checkpoint", False) or context_value(context, "trust_checkpoint", False))


def load_model(name: str, role: str, context: ComponentContext, key: str, sha256: str | None = None,
               trust: bool = False) -> tuple[JointModel, dict[str, Any]]:
    """Load a verified checkpoint and check it fits: its ``role``, the control period and the horizon.

    ``sha256`` / ``trust``: see ``jppd_joint.checkpoint.verify_checkpoint``.
    """
    model, meta = load_checkpoint(resolve_checkpoint(name, key), expect_sha256=sha256, trust=trust)
    cfg = model.cfg
    if cfg.role != role:
        raise UserError([f"{key}: {name} is a {cfg.role!r} model; expected a {role!r} one"])
    if abs(cfg.dt - context.control_period) > 1e-9:
        raise UserError([f"{key}: trained at dt {cfg.dt} s; the scenario's control_period is "
                         f"{context.control_period} s"])
    if context.horizon_steps > cfg.horizon:
        raise UserError([f"{key}: the model plans {cfg.horizon} steps; the scenario's "
                         f"episode.horizon_steps is {context.horizon_steps}"])
    return model, meta


def prepare_cycle(cfg: ModelConfig, context: ComponentContext, observation: Observation,
                  tracks: Tracks, ego: EgoContext | None = None) -> tuple[Condition, np.ndarray, StaticGeometry]:
    """The cycle's condition, the rotation planning -> canonical frame (2, 2) and nearby geometry.

    ``ego``: the episode's ``EgoContext`` when the model reads ``ego_extras`` (advanced one cycle).
    """
    robot, smap = observation.robot, observation.static_map
    route_point, clocks = ego_inputs(ego, observation) if ego is not None else (None, ())
    classes = np.array([CLASS_CODES.get(c, 0) for c in tracks.classes] if tracks.classes
                       else np.zeros(tracks.count, int))
    cond, rot = build_condition(
        cfg.feature_spec(), robot_velocity=robot.velocity, robot_heading=robot.heading,
        goal=observation.goal.position, robot_radius=context.robot.radius, max_speed=context.robot.max_speed,
        holonomic=context.robot.kinematics == "holonomic", positions=tracks.positions,
        velocities=tracks.velocities, radii=tracks.radii, classes=classes, history=tracks.history,
        history_valid=tracks.history_valid, segments=smap.edges, discs=smap.discs,
        route_point=route_point, clocks=clocks)
    reach = context.robot.max_speed * cfg.horizon * cfg.dt + 1.0
    static = StaticGeometry.near(smap.edges @ rot.T if len(smap.edges) else smap.edges,
                                 rotate_discs(smap.discs, rot), reach)
    return cond, rot, static


def ego_inputs(ego: EgoContext, observation: Observation) -> tuple[np.ndarray | None, tuple[float, ...]]:
    """Advance ``ego`` by this cycle (world frame, as training replays it) and return the route
    point relative to the robot (planning frame) and the clocks."""
    frame, robot, smap = observation.frame, observation.robot, observation.static_map
    here = frame.points_to_world(robot.position[None])[0]
    goal = frame.points_to_world(observation.goal.position[None])[0]

    def geometry() -> tuple[np.ndarray, np.ndarray]:
        edges = frame.points_to_world(smap.edges.reshape(-1, 2)).reshape(-1, 2, 2)
        discs = smap.discs.copy()
        discs[:, :2] = frame.points_to_world(smap.discs[:, :2]) if len(discs) else discs[:, :2]
        return edges, discs

    point, clocks = ego.update(here, robot.velocity, goal, geometry)
    return (None if point is None else frame.vectors_to_frame(point - here)), clocks


class JointPlanner(Planner):
    """JPPD and its ablations (one class, configured by parameters).

    Guidance: ``uses_guidance``; its default (``params.guidance``, preset by the variants:
    ``jppd`` dspg, ``jppd_fixedrep`` fixed_repulsion, ``jppd_noguide`` none) is what a planner
    built on its own samples with, and what ``build_stack`` builds for it when the scenario's
    ``stack.guidance`` is ``none``; ``use_guidance`` takes the instance to evaluate (``dspg``,
    ``fixed_repulsion`` or one that ``is_zero``) on the sampler's fast path
    (``guidance.joint_settings``). The selector's risk follows the guidance's kind.
    """

    predicts_jointly = True
    uses_predictions = False
    uses_guidance = True
    predicts_separately = False  # BLADE-Separate (blade.py): a predictor stage, then a planner stage
    params_model: type[JointPlannerParams] = JointPlannerParams

    def __init__(self, context: ComponentContext, params: Mapping[str, Any] | JointPlannerParams | None = None):
        super().__init__(context)
        self.params = self.params_model.model_validate(params or {})
        p = self.params
        expected = "planner" if self.predicts_separately else "joint"
        self.model, self.meta = load_model(p.checkpoint, expected, context, "planner.params.checkpoint",
                                           p.checkpoint_sha256, trusts_checkpoints(p, context))
        # slot_rule: who takes the model's slots in a crowd (features.slot_order); null: as trained
        self.cfg = self.model.cfg if p.slot_rule is None else self.model.cfg.model_copy(update={"slot_rule": p.slot_rule})
        self.k_out = context.horizon_steps  # a shorter horizon is served by truncation
        torch.set_num_threads(p.threads)
        self.sampler = JointSampler(self.model, p.steps, p.samples, p.method,
                                    GuidanceSettings(p.guidance, p.lambda_max, p.rho0, p.guide_rows, p.guide_clip,
                                                     CostWeights(w_occ=1.0 if p.guide_occupancy else 0.0),
                                                     gradient=p.guide_grad),
                                    p.ddpm_eta, **shortcut_sampler(p, self.cfg, self.meta))
        self.guidance: Guidance | None = None  # the instance ``use_guidance`` gave (None: ``params.guidance``)
        self._select_for(p.guidance)
        self.generator = torch.Generator()
        self.previous: np.ndarray | None = None  # (K, 2) last selected robot path, world frame
        extras = tuple(self.cfg.ego_extras)
        self.ego = EgoContext(extras, context.robot.radius, self.cfg.dt) if extras else None
        self.counts = {"no_feasible_sample": 0, "dropped_agents": 0}

    def _select_for(self, kind: str) -> None:
        """The selector's weights; its risk follows the guidance (the guidance ablations swap R too)."""
        p = self.params
        self.guidance_kind = kind
        self.selection = SelectionWeights(risk_over=p.risk_over, risk_groups=p.risk_groups,
                                          w_consistency=p.w_consistency, w_goal=p.w_goal, w_risk=p.w_risk,
                                          segment_steps=p.segment_steps,
                                          risk="repulsion" if kind == "fixed_repulsion" else "softplus")

    def default_guidance(self) -> tuple[str, dict[str, Any]]:
        """``params.guidance`` with its default parameters (dspg: the planner's checkpoint's head)."""
        return self.params.guidance, {}

    def use_guidance(self, guidance: Guidance) -> None:
        """Sample with ``guidance``: one that ``is_zero`` (none), or a ``dspg`` / ``fixed_repulsion``
        instance of this plugin (``joint_settings``), evaluated on the sampler's tensors."""
        if guidance.is_zero:
            kind, settings = "none", replace(self.sampler.guidance, kind="none")
        elif callable(getattr(guidance, "joint_settings", None)):
            kind = guidance.joint_kind
            if kind == "dspg":
                self._check_dspg_checkpoint(guidance)
            settings = guidance.joint_settings(self.sampler.guidance)
        else:
            raise UserError([f"stack.guidance: {type(guidance).__name__} is not one the JPPD planners evaluate; "
                             "they sample with dspg, fixed_repulsion or none (on their own tensors, "
                             "jppd_joint/guidance.py)"])
        self.guidance = guidance
        self.sampler.guidance = settings
        self._select_for(kind)

    def _check_dspg_checkpoint(self, guidance: Any) -> None:
        """DSPG's occupancy head reads the planner's encoding: it must be the planner's checkpoint's."""
        own = guidance.params.checkpoint
        if own is None:
            return
        mine = resolve_checkpoint(self.params.checkpoint)
        if Path(guidance.checkpoint_path).resolve() != Path(mine).resolve():
            raise UserError([f"stack.guidance.params.checkpoint: {own}; a JPPD planner evaluates DSPG with the "
                             f"occupancy head of its own checkpoint (planner.params.checkpoint: "
                             f"{self.params.checkpoint}), which reads its encoding; leave the guidance's "
                             f"checkpoint unset or name the planner's"])

    def reset(self, seed: int) -> None:
        self.generator.manual_seed(int(seed) + self.params.seed_offset)
        self.previous = None
        self.counts = {"no_feasible_sample": 0, "dropped_agents": 0}
        if self.ego is not None:
            self.ego.reset()

    def _plan(self, observation: Observation, tracks: Tracks, forecast: Forecast | None) -> Plan:
        t0 = time.perf_counter()
        cfg = self.cfg
        rr = self.context.robot.radius
        cond, rot, static = prepare_cycle(cfg, self.context, observation, tracks, self.ego)
        t1 = time.perf_counter()
        warm = self._warm(observation, rot) if self.params.warm_start else None
        samples, stage_s = self._draw(cond, static, rr, warm)
        t3 = time.perf_counter()
        if self.guidance is not None and self.guidance_kind != "none":  # the cycle's "guidance" latency
            self.guidance.add_latency(stage_s["guidance_s"])

        joint = samples.joint  # (M, A, K, 2) canonical
        robot_paths = speed_limited(joint[:, 0], self.context.robot.max_speed * cfg.dt)
        joint[:, 0] = robot_paths
        n_samples = len(joint)
        kinds, extra = self.extra_candidates(observation, tracks, rot)
        if len(extra):  # deterministic candidates (jppd_hybrid), with the samples' mean participant rows
            extra = speed_limited(extra, self.context.robot.max_speed * cfg.dt)
            rows = np.repeat(joint[:, 1:].mean(0, keepdims=True), len(extra), 0)
            joint = np.concatenate([joint, np.concatenate([extra[:, None], rows], 1).astype(joint.dtype)], 0)
            robot_paths = joint[:, 0]
        sd = static.distance(torch.from_numpy(robot_paths).float()).numpy().astype(float)
        pos_c = tracks.positions @ rot.T
        vel_c = tracks.velocities @ rot.T
        steps = (np.arange(1, cfg.horizon + 1) * cfg.dt)[None, :, None]
        cv = pos_c[:, None] + vel_c[:, None] * steps  # (C, K, 2)
        goal_c = rot @ observation.goal.position
        # R(DSPG): the learned occupancy at the waypoints joins the selector's risk
        occupancy = self._occupancy(robot_paths, samples, n_samples) if self.guidance_kind == "dspg" else None
        sel = select(robot_paths, joint[:, 1:], cond.valid, cond.agent_feat[:, 0].astype(float), rr, goal_c,
                     sd, cv, tracks.radii, self.selection, occupancy, rot @ observation.robot.velocity, cfg.dt)
        t4 = time.perf_counter()
        self.counts["dropped_agents"] += cond.dropped
        timings = {"preprocess_s": t1 - t0, **stage_s, "selection_s": t4 - t3}
        to_frame = rot.T  # canonical -> planning frame
        k_out = self.k_out
        robot_samples = robot_paths[:, :k_out] @ to_frame.T
        # diagnostics keep "robot_samples" and "fallback" for older readers (types.Plan)
        diag: dict[str, Any] = {**timings, "dropped_agents": cond.dropped, "scores": sel.scores,
                                "robot_samples": robot_samples}
        futures = self._futures(observation.stamp, tracks, cond, joint[:n_samples, :, :k_out], to_frame)
        if sel.index is None:
            self.counts["no_feasible_sample"] += 1
            self.previous = None
            diag.update(fallback="no_feasible_sample", no_feasible_sample=True)
            return Plan(observation.stamp, np.zeros((k_out, 2)), cfg.dt, Command.stop(), futures, diag,
                        fallback="no_feasible_sample", robot_samples=robot_samples)
        chosen = joint[sel.index]
        # arrive: a path that reaches the goal ends there (the data never shows the stop)
        robot_path = hold_at_goal(chosen[0], goal_c, 2.0 * observation.goal.tolerance)
        traj = robot_path[:k_out] @ to_frame.T
        self.previous = observation.frame.points_to_world(traj)
        diag["selected"] = sel.index
        if kinds:
            kind = "sample" if sel.index < n_samples else kinds[sel.index - n_samples]
            diag["selected_kind"] = kind
            self.counts[f"chosen_{kind}"] = self.counts.get(f"chosen_{kind}", 0) + 1
        command = self._command(traj)
        if self.params.brake_comfort is not None and self.context.robot.kinematics == "holonomic":
            command = self._comfortable(command, observation, tracks, static, rot)
        return Plan(observation.stamp, traj, cfg.dt, command, futures, diag, robot_samples=robot_samples)

    def _comfortable(self, command: Command, observation: Observation, tracks: Tracks,
                     static: StaticGeometry, rot: np.ndarray) -> Command:
        """``command`` with its deceleration capped where that costs no clearance (comfort.py)."""
        p, dt, robot = self.params, self.cfg.dt, self.context.robot

        def static_distance(path: np.ndarray) -> np.ndarray:  # (K, 2) planning frame -> (K,) [m]
            return static.distance(torch.from_numpy((path @ rot.T)[None]).float()).numpy()[0].astype(float)

        def clearance(path: np.ndarray) -> float:
            return min_clearance(path, tracks.positions, tracks.velocities, tracks.radii, robot.radius, dt,
                                 static_distance)

        raw = np.array([command.vx, command.vy])
        v, capped = comfortable_velocity(observation.robot.velocity, raw, robot.max_accel, p.brake_comfort, dt,
                                         max(1, round(p.brake_lookahead_s / dt)), p.brake_margin, clearance)
        if not capped:
            return command
        self.counts["brake_capped"] = self.counts.get("brake_capped", 0) + 1
        return Command(float(v[0]), float(v[1]), command.yaw_rate)

    def _occupancy(self, robot_paths: np.ndarray, samples: SampleSet, n_samples: int) -> np.ndarray:
        """(M + E, K) DSPG occupancy at the waypoints: one evaluation of the occupancy head's
        per-cycle constants (``samples.occupancy``, shared with the guidance) for the samples and
        the E extra candidates; without them (``guide_grad: autograd``) the encoding holds M rows,
        so the extra candidates are evaluated in blocks of M (padded with their last row).

        The guidance's own last evaluation is not reused: it is at the clean estimate before the
        last step's guidance is applied and before ``speed_limited``, not at these waypoints."""
        if samples.occupancy is not None:
            return self.sampler.occupancy(robot_paths, samples.encoding, samples.occupancy)
        encoding = samples.encoding
        out = [self.sampler.occupancy(robot_paths[:n_samples], encoding)]
        for i in range(n_samples, len(robot_paths), n_samples):
            block = robot_paths[i:i + n_samples]
            pad = np.repeat(block[-1:], n_samples - len(block), 0)
            out.append(self.sampler.occupancy(np.concatenate([block, pad], 0), encoding)[:len(block)])
        return np.concatenate(out, 0)

    def extra_candidates(self, observation: Observation, tracks: Tracks, rot: np.ndarray) -> tuple[list[str], np.ndarray]:
        """Candidate kinds and robot paths (E, K, 2) [m, canonical] scored beside the samples: the
        shifted previous plan with ``keep_previous`` (``hybrid.HybridPlanner`` adds more)."""
        shifted = self.shifted_previous(observation) if self.params.keep_previous else None
        if shifted is None:
            return [], np.zeros((0, self.cfg.horizon, 2))
        return ["previous"], shifted[None] @ rot.T

    def shifted_previous(self, observation: Observation) -> np.ndarray | None:
        """(K, 2) [m, planning frame] the last selected plan one step on (the plan the robot is
        already on; its last step repeated at the end), or None on the first cycle."""
        if self.previous is None or len(self.previous) < 2:
            return None
        p = observation.frame.points_to_frame(self.previous)
        return fit_length(np.concatenate([p[1:], p[-1:] + (p[-1:] - p[-2:-1])], 0), self.cfg.horizon)

    def _draw(self, cond: Condition, static: StaticGeometry, robot_radius: float,
              warm: np.ndarray | None) -> tuple[SampleSet, dict[str, float]]:
        """Encode the condition once and draw the M joint samples; the stage timings [s]."""
        t0 = time.perf_counter()
        enc = self.sampler.encode(cond)
        t1 = time.perf_counter()
        samples = self.sampler.sample(cond, enc, static, robot_radius, self.generator, warm, self.params.warm_rho)
        guidance = self.sampler.last_guidance_s
        return samples, {"encode_s": t1 - t0, "network_s": time.perf_counter() - t1 - guidance,
                         "guidance_s": guidance}

    def _command(self, traj: np.ndarray) -> Command:
        """Execute the first segment of the plan.

        Holonomic base: the mean velocity over the first ``segment_steps`` steps. The first
        waypoint alone is close to the current velocity (the data's first step always is), so
        commanding it would keep the robot on its current course whatever the plan does later.
        The unicycle adapter already pursues a look-ahead point along the plan.
        """
        if self.context.robot.kinematics != "holonomic":
            return trajectory_to_command(traj, self.cfg.dt, self.context.robot)
        n = min(self.params.segment_steps, len(traj))
        return trajectory_to_command(traj[n - 1:n] / n, self.cfg.dt, self.context.robot)

    def _futures(self, stamp: float, tracks: Tracks, cond, joint: np.ndarray, to_frame: np.ndarray) -> Forecast:
        slots = np.flatnonzero(cond.valid)
        ids = tracks.ids[cond.slot_ids[slots]] if len(slots) else np.zeros(0, np.int64)
        traj = joint[:, 1 + slots] @ to_frame.T
        m = joint.shape[0]
        return Forecast(stamp, ids, traj, np.full(m, 1.0 / m), self.cfg.dt)

    def _warm(self, observation: Observation, rot: np.ndarray) -> np.ndarray | None:
        """(A, K, 2) warm-start tensor [m, canonical]: the previous plan shifted by one step.

        Only the robot row is reused (participant slots are re-ordered every cycle); the other
        rows start at rest and are re-noised like the robot's.
        """
        if self.previous is None:
            return None
        p = observation.frame.points_to_frame(self.previous)  # (K, 2) in this planning frame
        shifted = np.concatenate([p[1:], p[-1:] + (p[-1:] - p[-2:-1])], 0) if len(p) > 1 else p
        out = np.zeros((self.cfg.n_max + 1, self.cfg.horizon, 2), np.float32)
        out[0] = shifted @ rot.T
        return out


def shortcut_sampler(p: JointPlannerParams, cfg: ModelConfig, meta: Mapping[str, Any]) -> dict[str, str]:
    """``JointSampler``'s ``sampler`` keyword for ``p.sampler`` (none for the default flow, which stays
    the reference call); a shortcut needs a shortcut checkpoint distilled for ``p.steps``."""
    if p.sampler == "flow":
        return {}
    key = "planner.params.checkpoint"
    if not cfg.shortcut:
        raise UserError([f"{key}: {p.checkpoint} is not a shortcut model; sampler shortcut needs one "
                         f"(`jppd train configs/distill_jppd.yaml`), or use sampler flow"])
    levels = (meta.get("distill") or {}).get("levels")
    if levels and p.steps not in levels:
        raise UserError([f"planner.params.steps: {p.steps}; {p.checkpoint} was distilled for steps "
                         f"{', '.join(map(str, levels))}"])
    return {"sampler": p.sampler}


def fit_length(path: np.ndarray, k: int) -> np.ndarray:
    """``path`` (L, 2) cut or extended (last step repeated) to (K, 2)."""
    if len(path) >= k:
        return path[:k]
    step = path[-1] - path[-2] if len(path) > 1 else np.zeros(2)
    return np.concatenate([path, path[-1] + step * np.arange(1, k - len(path) + 1)[:, None]], 0)


__all__ = ["JointPlanner", "fit_length", "JointPlannerParams", "load_model", "prepare_cycle", "resolve_checkpoint"]
