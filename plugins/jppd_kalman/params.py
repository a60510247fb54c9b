"""Parameter model of the ``kalman`` tracker (table in ``jppd_kalman.kalman_tracker``).

Kept apart from the tracker so that registering it (``jppd_kalman.plugin``) does not import
filterpy or scipy: they are imported when the tracker is built.
"""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict, Field


class KalmanParams(BaseModel):
    """Parameters of ``kalman`` (see the module table)."""

    model_config = ConfigDict(extra="forbid", frozen=True, strict=True)

    process_noise: float = Field(0.5, gt=0, allow_inf_nan=False)  # [m^2/s^3]
    measurement_std: float = Field(0.08, gt=0, allow_inf_nan=False)  # [m]
    initial_velocity_std: float = Field(1.5, gt=0, allow_inf_nan=False)  # [m/s]
    gate: float = Field(9.21, gt=0, allow_inf_nan=False)  # squared Mahalanobis distance
    n_birth: int = Field(3, ge=1)
    m_delete: int = Field(10, ge=1)
    recover_distance: float = Field(0.8, ge=0, allow_inf_nan=False)  # [m]
    cluster_distance: float = Field(0.3, gt=0, allow_inf_nan=False)  # [m]
    min_points: int = Field(1, ge=1)
    static_tolerance: float = Field(0.1, ge=0, allow_inf_nan=False)  # [m]
    default_radius: float = Field(0.25, gt=0, allow_inf_nan=False)  # [m]
    min_radius: float = Field(0.15, gt=0, allow_inf_nan=False)  # [m]
    max_radius: float = Field(0.6, gt=0, allow_inf_nan=False)  # [m]
    history_steps: int | None = Field(None, ge=1)
