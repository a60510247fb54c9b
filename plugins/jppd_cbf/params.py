"""Parameters of the ``cbf_qp`` safety filter (``stack.safety_filter.params``).

| param | default | unit | meaning |
|---|---|---|---|
| `alpha` | 1.5 | 1/s | class-K gain of `dh/dt + alpha h >= 0`; larger lets the robot approach faster |
| `margin` | 0.05 | m | added to the sum of radii in every barrier |
| `slack_weight` | 1000 | s/m | cost `slack_weight * (s + s^2)` per barrier slack `s` [m/s] (the second stage; `jppd_cbf.problem`) |
| `static_slack_factor` | 100 | - | static barriers' slack weighs this many times more (a wall never gives way; released commands yield to people, not into walls) |
| `participant_range` | 5.0 | m | tracked participants whose gap (distance minus radii) is larger are ignored |
| `segment_range` | 2.0 | m | static segments and disc props whose gap is larger are ignored |
| `max_participants` | 16 | - | nearest participants given a barrier row (rows are preallocated) |
| `max_static` | 16 | - | nearest static segments / discs given a barrier row |
| `lookahead` | 0.15 | m | unicycle: distance of the look-ahead point ahead of the centre |
| `yaw_weight` | 0.05 | m^2 | unicycle: cost of a yaw-rate change relative to a speed change |
| `max_reverse_speed` | 0.0 | m/s | unicycle: how fast the filter may command reversing (0: never) |
| `eps_abs` | 1e-3 | - | OSQP absolute tolerance of the ADMM phase; polishing then solves the active set exactly (if it fails or the re-check rejects the answer, ADMM continues at 1/100 and 1/10,000 of the tolerances, then once more from a zero warm start); every row is re-checked within 1e-6 |
| `eps_rel` | 1e-3 | - | OSQP relative tolerance |
| `max_iter` | 20000 | - | OSQP iteration cap per attempt (no wall-clock cap: determinism); 4000 bounds the worst cycle better but brakes on 1 in 100k random problems (benchmarks/README.md) |
| `polish` | true | - | OSQP solution polishing (active-set refinement) |
"""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict, Field


class CbfQpParams(BaseModel):
    """Validated parameters of ``cbf_qp``; see the module docstring for the table."""

    model_config = ConfigDict(extra="forbid", frozen=True, strict=True)

    alpha: float = Field(1.5, gt=0.0, le=100.0)  # [1/s]
    margin: float = Field(0.05, ge=0.0, le=2.0)  # [m]
    slack_weight: float = Field(1000.0, gt=0.0, le=1e8)  # [s/m]
    static_slack_factor: float = Field(100.0, ge=1.0, le=1e4)
    participant_range: float = Field(5.0, gt=0.0)  # [m]
    segment_range: float = Field(2.0, gt=0.0)  # [m]
    max_participants: int = Field(16, ge=0, le=256)
    max_static: int = Field(16, ge=0, le=256)
    lookahead: float = Field(0.15, gt=0.0, le=2.0)  # [m]
    yaw_weight: float = Field(0.05, gt=0.0)  # [m^2]
    max_reverse_speed: float = Field(0.0, ge=0.0)  # [m/s]
    eps_abs: float = Field(1e-3, gt=0.0, le=1e-2)
    eps_rel: float = Field(1e-3, gt=0.0, le=1e-2)
    max_iter: int = Field(20000, ge=10)
    polish: bool = True
