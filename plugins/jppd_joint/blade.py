"""BLADE-Separate: predict, then plan - two generative models in sequence (the paper's baseline).

Stage 1, the predictor (a ``predictor``-role model: the same CDiT and flow matching, trained with
the robot row always absent), draws M samples of every present participant's future from their
histories. Stage 2, the planner (a ``planner``-role model, trained with the participants' futures
given clean), generates the robot row of sample m with sample m's predictions frozen in the
participant rows: they condition the robot through attention but never change, so nothing flows
from the plan back into the predictions. Guidance (default ``fixed_repulsion``) acts on the robot
row only, and the same risk-aware selector as ``jppd`` scores each plan against all M predictions
and the tracks' constant-velocity extrapolation. Both stages use the same sampler family as
``jppd``, so a comparison isolates joint vs separate generation rather than the sampler.

Planner ``blade_separate`` (parameters: ``planner_params.BladeParams``); predictor
``diffusion_predictor`` (``DiffusionPredictorParams``): stage 1 alone, for the prediction table
and any planner that takes a forecast.
"""

from __future__ import annotations

import time
from collections.abc import Mapping
from typing import Any

import numpy as np
import torch

from jppd_core.interfaces import ComponentContext, Predictor
from jppd_core.types import Forecast, Observation, Tracks
from jppd_joint.features import Condition
from jppd_joint.planner import JointPlanner, load_model, prepare_cycle, trusts_checkpoints
from jppd_joint.planner_params import BladeParams, DiffusionPredictorParams
from jppd_joint.safety_cost import StaticGeometry
from jppd_joint.sampler import GuidanceSettings, JointSampler, SampleSet


class BladePlanner(JointPlanner):
    """``blade_separate``: the predictor's M samples, then the planner conditioned on each."""

    predicts_separately = True
    params_model = BladeParams

    def __init__(self, context: ComponentContext, params: Mapping[str, Any] | BladeParams | None = None):
        super().__init__(context, params)
        p = self.params
        self.predictor_model, self.predictor_meta = load_model(
            p.predictor_checkpoint, "predictor", context, "planner.params.predictor_checkpoint",
            p.predictor_checkpoint_sha256, trusts_checkpoints(p, context))
        self.predictor = JointSampler(self.predictor_model, p.predictor_steps or p.steps, p.samples, p.method,
                                      GuidanceSettings("none"))

    def _draw(self, cond: Condition, static: StaticGeometry, robot_radius: float,
              warm: np.ndarray | None) -> tuple[SampleSet, dict[str, float]]:
        t0 = time.perf_counter()
        enc_p = self.predictor.encode(cond)
        t1 = time.perf_counter()
        predicted = self.predictor.sample(cond, enc_p, None, robot_radius, self.generator)
        t2 = time.perf_counter()
        enc = self.sampler.encode(cond)
        t3 = time.perf_counter()
        samples = self.sampler.sample(cond, enc, static, robot_radius, self.generator, warm, self.params.warm_rho,
                                      frozen=predicted.joint)
        guidance = self.sampler.last_guidance_s
        planner_net = time.perf_counter() - t3 - guidance
        return samples, {"encode_s": (t1 - t0) + (t3 - t2), "network_s": (t2 - t1) + planner_net,
                         "guidance_s": guidance, "predictor_network_s": t2 - t1, "planner_network_s": planner_net}


class DiffusionPredictor(Predictor):
    """``diffusion_predictor``: M equally weighted samples from the BLADE predictor stage.

    Tracks beyond the model's N_max slots get their constant-velocity extrapolation in every sample.
    """

    def __init__(self, context: ComponentContext, params: Mapping[str, Any] | DiffusionPredictorParams | None = None):
        super().__init__(context)
        self.params = DiffusionPredictorParams.model_validate(params or {})
        p = self.params
        self.model, self.meta = load_model(p.checkpoint, "predictor", context, "predictor.params.checkpoint",
                                           p.checkpoint_sha256, trusts_checkpoints(p, context))
        self.cfg = self.model.cfg
        torch.set_num_threads(p.threads)
        self.sampler = JointSampler(self.model, p.steps, p.samples, p.method, GuidanceSettings("none"))
        self.generator = torch.Generator()
        self.k_out = context.horizon_steps

    def reset(self, seed: int) -> None:
        self.generator.manual_seed(int(seed) + self.params.seed_offset)

    def _predict(self, tracks: Tracks, observation: Observation) -> Forecast:
        cfg, m, k = self.cfg, self.params.samples, self.k_out
        steps = (np.arange(1, k + 1) * cfg.dt)[None, :, None]
        out = np.broadcast_to(tracks.positions[:, None] + tracks.velocities[:, None] * steps,
                              (m, tracks.count, k, 2)).copy()  # constant velocity where no slot
        if tracks.count:
            cond, rot, _ = prepare_cycle(cfg, self.context, observation, tracks)
            slots = np.flatnonzero(cond.valid)
            if len(slots):
                s = self.sampler.sample(cond, self.sampler.encode(cond), None, self.context.robot.radius,
                                        self.generator)
                out[:, cond.slot_ids[slots]] = s.joint[:, 1 + slots, :k] @ rot  # canonical -> planning frame
        return Forecast(observation.stamp, tracks.ids, out, np.full(m, 1.0 / m), cfg.dt)


__all__ = ["BladePlanner", "DiffusionPredictor"]
