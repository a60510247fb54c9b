"""Planner ``sarl``: SARL's value network choosing one of 81 velocity commands per control cycle.

Each cycle: the rotated joint state of the robot, the ``max_humans`` nearest tracked participants
and the nearest static points (``jppd_sarl.features``), the one-step lookahead of every action of
the discrete set (stop, 16 headings x 5 exponentially spaced speeds up to ``max_speed``; heading 0
points at the goal), the greedy action (``jppd_sarl.policy``). The plan holds that velocity for
K steps; the command is ``velocity_to_command`` of it (pure pursuit toward it on a unicycle base:
the lookahead itself models a holonomic robot, as the network was trained). Participants move at
their tracked velocities in the lookahead; the predictor is not used. Deterministic: no random
draws at run time.

Parameters: ``jppd_sarl.params`` (the checkpoint, its sha256, trust, threads). The state, actions
and reward are the checkpoint's. A missing checkpoint is one line naming the training command.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
import torch

from jppd_core.adapters import velocity_to_command
from jppd_core.errors import UserError
from jppd_core.interfaces import ComponentContext, Planner, context_value
from jppd_core.types import Forecast, Observation, Plan, Tracks
from jppd_sarl.checkpoint import load_checkpoint, resolve_checkpoint
from jppd_sarl.features import scene_from
from jppd_sarl.params import SarlParams
from jppd_sarl.policy import SarlPolicy


class SarlPlanner(Planner):
    """SARL's greedy one-step lookahead on a trained value network."""

    uses_predictions = False

    def __init__(self, context: ComponentContext, params: SarlParams | Mapping[str, Any] | None = None,
                 policy: SarlPolicy | None = None):
        """``policy``: an in-memory network (training's greedy evaluation) instead of the checkpoint."""
        super().__init__(context)
        self.params = p = SarlParams.model_validate(params if params is not None else {})
        torch.set_num_threads(p.threads)
        if policy is None:
            key = "planner.params.checkpoint"
            trust = bool(p.trust_checkpoint or context_value(context, "trust_checkpoint", False))
            net, config, self.meta = load_checkpoint(resolve_checkpoint(p.checkpoint, key), p.checkpoint_sha256, trust)
            if abs(config.dt - context.control_period) > 1e-9:
                raise UserError([f"{key}: {p.checkpoint} decides every {config.dt} s; the scenario's "
                                 f"episode.control_period is {context.control_period} s"])
            policy = SarlPolicy(net, config)
        else:
            self.meta = {}
        self.policy = policy

    def _plan(self, observation: Observation, tracks: Tracks, forecast: Forecast | None) -> Plan:
        ctx = self.context
        dt, k = ctx.control_period, ctx.horizon_steps
        scene = scene_from(observation, tracks, ctx.robot, self.policy.config.state)
        index, q = self.policy.choose(scene, dt)
        v_plan = scene.rotation.T @ self.policy.actions(scene.v_pref)[index]  # rotated -> planning frame
        command = velocity_to_command(v_plan, ctx.robot)
        speed = float(np.hypot(*v_plan))
        limited = v_plan if speed <= ctx.robot.max_speed else v_plan * (ctx.robot.max_speed / speed)
        trajectory = observation.robot.position + np.outer(np.arange(1, k + 1) * dt, limited)  # (K, 2) [m]
        return Plan(observation.stamp, trajectory, dt, command,
                    diagnostics={"action": index, "value": q, "humans": scene.humans,
                                 "static_points": scene.entities - scene.humans})
