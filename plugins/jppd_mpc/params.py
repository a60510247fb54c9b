"""Parameter models of the ``mpc_cv`` and ``sicnav`` planners (tables in their modules' docstrings).

Kept apart from the planners so that registering them (``jppd_mpc.plugin``) does not import
casadi: it is imported when a planner is built.
"""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict, Field


class MpcCvParams(BaseModel):
    """Parameters of ``mpc_cv`` (see the module table)."""

    model_config = ConfigDict(extra="forbid", frozen=True, strict=True)

    max_participants: int = Field(6, ge=0, le=32)
    samples_per_participant: int = Field(1, ge=1, le=20)
    max_static: int = Field(8, ge=0, le=64)
    sensing_range: float = Field(5.0, gt=0, allow_inf_nan=False)  # [m]
    clearance_margin: float = Field(0.15, ge=0, allow_inf_nan=False)  # [m]
    static_margin: float = Field(0.1, ge=0, allow_inf_nan=False)  # [m]
    static_weight: float = Field(10.0, gt=0, allow_inf_nan=False)
    goal_weight: float = Field(1.0, gt=0, allow_inf_nan=False)
    smooth_weight: float = Field(5.0, ge=0, allow_inf_nan=False)
    slack_weight: float = Field(200.0, gt=0, allow_inf_nan=False)
    slack_weight_sq: float = Field(2000.0, ge=0, allow_inf_nan=False)
    max_iter: int = Field(100, ge=1, le=10000)


class SicnavParams(BaseModel):
    """Parameters of ``sicnav`` (see the module table)."""

    model_config = ConfigDict(extra="forbid", frozen=True, strict=True)

    horizon_steps: int = Field(10, ge=2, le=64)
    max_participants: int = Field(4, ge=0, le=16)
    max_static: int = Field(8, ge=0, le=64)
    sensing_range: float = Field(5.0, gt=0, allow_inf_nan=False)
    orca_time_horizon: float = Field(0.5, gt=0, allow_inf_nan=False)
    orca_responsibility: float = Field(0.5, gt=0, le=1, allow_inf_nan=False)
    orca_radius_margin: float = Field(0.0, ge=0, allow_inf_nan=False)
    orca_speed_factor: float = Field(1.3, ge=1, allow_inf_nan=False)
    orca_min_speed: float = Field(0.6, gt=0, allow_inf_nan=False)
    complementarity_eps: float = Field(1e-3, gt=0, allow_inf_nan=False)
    clearance_margin: float = Field(0.15, ge=0, allow_inf_nan=False)
    static_margin: float = Field(0.1, ge=0, allow_inf_nan=False)
    static_weight: float = Field(10.0, gt=0, allow_inf_nan=False)
    goal_weight: float = Field(1.0, gt=0, allow_inf_nan=False)
    smooth_weight: float = Field(5.0, ge=0, allow_inf_nan=False)
    disturbance_weight: float = Field(3.0, ge=0, allow_inf_nan=False)
    slack_weight: float = Field(200.0, gt=0, allow_inf_nan=False)
    slack_weight_sq: float = Field(2000.0, ge=0, allow_inf_nan=False)
    max_iter: int = Field(100, ge=1, le=10000)
