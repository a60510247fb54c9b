"""Parameters of the guidance plugins ``dspg`` and ``fixed_repulsion`` (no torch here)."""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict, Field


class DspgParams(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)
    # the JPPD checkpoint holding the occupancy head; None: the planner's when a JPPD planner
    # uses it (its head reads the planner's encoding), ``jppd.pt`` on its own (numpy interface)
    checkpoint: str | None = None
    checkpoint_sha256: str | None = Field(None, pattern=r"^[0-9a-fA-F]{64}$")  # as the planners' (SAFETY.md 7)
    trust_checkpoint: bool = False
    alpha: float = Field(10.0, gt=0)
    p_max: float = Field(0.5, ge=0, le=1)
    delta: float = Field(0.15, ge=0)
    delta_wall: float = Field(0.10, ge=0)


class FixedRepulsionParams(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)
    influence: float = Field(1.0, gt=0)
    gain: float = Field(1.0, gt=0)
