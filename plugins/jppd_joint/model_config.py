"""The JPPD model's configuration: sizes, layout, attention and objective (stored in checkpoints)."""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field

from jppd_joint.features import FeatureSpec


class ModelConfig(BaseModel):
    """Everything that fixes the network's shapes and meaning.

    | key | default | meaning |
    |---|---|---|
    | n_max | 12 | participant slots (N_max) |
    | history | 8 | history steps H |
    | horizon | 16 | future steps K |
    | dt | 0.1 | [s] step of history and future |
    | grid, grid_resolution | 16, 0.5 | static distance grid G x G, [m] per cell |
    | d_model, blocks, heads | 128, 4, 4 | CDiT width, depth, heads |
    | layout | agent | `agent`: one token per agent's future; `agent_time`: one per agent and step |
    | attention | bidirectional | `unidirectional`: participant queries may not attend to the robot |
    | delta_ctx | 2 | `agent_time` look-ahead: token (a, k) sees (b, l) with l <= k + delta_ctx |
    | objective | flow | `flow` (conditional flow matching) or `ddpm` (noise prediction) |
    | ddpm_steps | 100 | DDPM training schedule length |
    | sigma_data | 1.0 | [m] scale of the displacement targets (set from the data) |
    | occ_hidden | 128 | DSPG occupancy MLP width |
    | ego_extras | () | optional ego features (ego_context.py): `route` (direction along the static shortest path), `rest` (time at rest), `progress` (time without progress to the goal) |
    | slot_rule | clearance | with more participants than slots, who takes them: `clearance` (closest surface now) or `approach` (closest surface within the next 3 s at constant velocities; features.slot_order) |
    | shortcut | false | the network also reads the step size d of a sampler step (a shortcut model, Frans et al. 2024): made by distillation (`jppd train configs/distill_jppd.yaml`, training/distill.py) for the few-step `sampler: shortcut`; d = 0 is the flow's instantaneous field |
    | role | joint | `joint` (JPPD: every row generated), `predictor` (BLADE stage 1: participant rows only, the robot row absent), `planner` (BLADE stage 2: the robot row generated, participant rows given and frozen) |
    """

    model_config = ConfigDict(extra="forbid", frozen=True)

    n_max: int = Field(12, ge=1, le=64)
    history: int = Field(8, ge=1, le=64)
    horizon: int = Field(16, ge=1, le=64)
    dt: float = Field(0.1, gt=0)
    grid: int = Field(16, ge=2, le=64)
    grid_resolution: float = Field(0.5, gt=0)
    d_model: int = Field(128, ge=8)
    blocks: int = Field(4, ge=1)
    heads: int = Field(4, ge=1)
    layout: Literal["agent", "agent_time"] = "agent"
    attention: Literal["bidirectional", "unidirectional"] = "bidirectional"
    delta_ctx: int = Field(2, ge=0)
    objective: Literal["flow", "ddpm"] = "flow"
    ddpm_steps: int = Field(100, ge=2)
    sigma_data: float = Field(1.0, gt=0)
    occ_hidden: int = Field(128, ge=8)
    role: Literal["joint", "predictor", "planner"] = "joint"
    ego_extras: tuple[Literal["route", "rest", "progress"], ...] = ()
    shortcut: bool = False
    slot_rule: Literal["clearance", "approach"] = "clearance"

    def feature_spec(self) -> FeatureSpec:
        return FeatureSpec(self.n_max, self.history, self.horizon, self.dt, self.grid, self.grid_resolution,
                           tuple(self.ego_extras), self.slot_rule)
