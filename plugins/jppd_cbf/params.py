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
| `participant_accel` | 1.5 | m/s^2 | bound on a participant's acceleration (turning or speeding up) for classes not in `class_accel` |
| `class_accel` | pedestrian 1.5, wheelchair 1.2, cart 1.0 | m/s^2 | the bound per tracked class (`Tracks.classes`); the simulator's own limits (`jppd_core.sim.world.ACCEL_LIMIT_MPS2`) |
| `velocity_sigmas` | 2.0 | - | standard deviations of the tracked velocity (`Tracks.covariances`, along the barrier normal) added to a participant's closing speed |
| `brake_decel_fraction` | 0.9 | - | time-to-brake bound: deceleration counted on, as a share of `max_accel` (<= cos(pi/16), the acceleration polygon's inscribed share); 0 turns the bound off |
| `robust_cbf` | false | - | also use the worst-case closing speed (tracked + `velocity_sigmas` sigma + acceleration bound x control period) in the CBF row itself, not only in the time-to-brake bound (more conservative: the robot backs away from anyone walking toward it; blocks in bottlenecks, docs/results/safety.md) |
| `scan_obstacles` | 8 | - | LiDAR points no track and no map surface explains get a barrier each (nearest first, at most this many; 0: off): the last line does not rely on the tracker alone (Nav2's collision monitor reads raw scans too) |
| `scan_range` | 1.5 | m | such points farther (gap) are ignored |
| `scan_explained` | 0.15 | m | a point this close to a static surface or a tracked participant's disc is explained by that barrier |
| `scan_separation` | 0.3 | m | points chosen are at least this far apart (one row per nearby object, not per beam) |
| `scan_accel` | 1.5 | m/s^2 | acceleration bound of such a point in the time-to-brake bound (it may be a person who starts moving) |
| `scan_speed` | 1.0 | m/s | closing speed such a point may already have, unseen (one scan shows no motion: it may be someone walking at the robot), in the time-to-brake bound |
| `scan_velocity` | true | - | also estimate each such point's closing speed from the previous scan's unexplained points (nearest neighbour, `barriers.scan_closing_speeds`) and use it where it exceeds `scan_speed` (someone untracked walking faster than that: safety campaign v8, figure 6, seed 274; on tuning seeds it changed no nominal outcome) |
| `scan_speed_max` | 2.5 | m/s | cap of that estimate (a localization jump moves every point at once) |
| `lookahead` | 0.15 | m | unicycle: distance of the look-ahead point ahead of the centre |
| `yaw_weight` | 0.05 | m^2 | unicycle: cost of a yaw-rate change relative to a speed change |
| `max_reverse_speed` | 0.0 | m/s | unicycle: how fast the filter may command reversing (0: never) |
| `release_no_approach_factor` | 100 | - | soft stage (released commands, exact solver): closing in on anyone weighs this many times more than falling short of a demanded retreat (`CbfQpFilter._release_qp`); 0: the plain soft QP (what OSQP solves) |
| `contact_horizon` | 0.5 | s | release priority: "closing in" is judged toward where a participant will be when it reaches the robot (its tracked velocity, at most this far ahead): racing ahead of someone overtaking from behind counts as closing in (0: where it is now) |
| `credit_opening` | false | - | time-to-brake bound: a participant walking away is credited with its opening speed (false: it may stop at once, e.g. by bumping into someone, so the robot keeps its own stopping distance behind anyone it follows; safety campaign v7) |
| `sidestep_horizon` | 3.0 | s | step out of the path of anyone closing in from behind who would reach the robot within this time (`jppd_cbf.sidestep`: the QP's target gets a sideways velocity; the barriers still decide; 0: off) |
| `sidestep_clearance` | 0.3 | m | how far beyond touching (sum of radii) the robot steps out of their path |
| `sidestep_gain` | 1.0 | 1/s | sideways speed per metre still inside their path |
| `sidestep_speed` | 0.4 | m/s | cap of that sideways speed |
| `sidestep_min_closing` | 0.1 | m/s | slower closing is not overtaking |
| `solver` | exact | - | `exact`: the two-variable QP solved by active-set enumeration (`jppd_cbf.exact2d`, bounded work, no iterations), OSQP only where it declines or its answer fails the re-check; `osqp`: OSQP every time |
| `max_branching` | 6 | - | exact soft stage: at most this many barriers crossing the reachable box (2^k subsets); more: OSQP |
| `eps_abs` | 1e-3 | - | OSQP absolute tolerance of the ADMM phase; polishing then solves the active set exactly (if it fails or the re-check rejects the answer, ADMM continues at 1/100 and 1/10,000 of the tolerances, then once more from a zero warm start); every row is re-checked within 1e-6 |
| `eps_rel` | 1e-3 | - | OSQP relative tolerance |
| `max_iter` | 20000 | - | OSQP iteration cap per attempt (no wall-clock cap: determinism); 4000 bounds the worst cycle better but brakes on 1 in 100k random problems (benchmarks/README.md) |
| `polish` | true | - | OSQP solution polishing (active-set refinement) |
"""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, field_validator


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
    participant_accel: float = Field(1.5, ge=0.0, le=20.0)  # [m/s^2]
    class_accel: dict[str, float] = Field(default_factory=lambda: {"pedestrian": 1.5, "wheelchair": 1.2, "cart": 1.0})
    velocity_sigmas: float = Field(2.0, ge=0.0, le=10.0)
    brake_decel_fraction: float = Field(0.9, ge=0.0, le=0.98)
    robust_cbf: bool = False
    scan_obstacles: int = Field(8, ge=0, le=64)
    scan_range: float = Field(1.5, gt=0.0)  # [m]
    scan_explained: float = Field(0.15, ge=0.0, le=2.0)  # [m]
    scan_separation: float = Field(0.3, gt=0.0, le=5.0)  # [m]
    scan_accel: float = Field(1.5, ge=0.0, le=20.0)  # [m/s^2]
    scan_speed: float = Field(1.0, ge=0.0, le=5.0)  # [m/s]
    scan_velocity: bool = True
    scan_speed_max: float = Field(2.5, ge=0.0, le=10.0)  # [m/s]
    lookahead: float = Field(0.15, gt=0.0, le=2.0)  # [m]
    yaw_weight: float = Field(0.05, gt=0.0)  # [m^2]
    max_reverse_speed: float = Field(0.0, ge=0.0)  # [m/s]
    release_no_approach_factor: float = Field(100.0, ge=0.0, le=1e4)
    contact_horizon: float = Field(0.5, ge=0.0, le=5.0)  # [s]
    credit_opening: bool = False
    sidestep_horizon: float = Field(3.0, ge=0.0, le=30.0)  # [s]
    sidestep_clearance: float = Field(0.3, ge=0.0, le=5.0)  # [m]
    sidestep_gain: float = Field(1.0, ge=0.0, le=100.0)  # [1/s]
    sidestep_speed: float = Field(0.4, ge=0.0, le=5.0)  # [m/s]
    sidestep_min_closing: float = Field(0.1, gt=0.0, le=5.0)  # [m/s]
    solver: Literal["exact", "osqp"] = "exact"
    max_branching: int = Field(6, ge=0, le=8)
    eps_abs: float = Field(1e-3, gt=0.0, le=1e-2)
    eps_rel: float = Field(1e-3, gt=0.0, le=1e-2)
    max_iter: int = Field(20000, ge=10)
    polish: bool = True

    @field_validator("class_accel")
    @classmethod
    def _finite_accel(cls, v: dict[str, float]) -> dict[str, float]:
        for name, a in v.items():
            if not (0.0 <= a <= 20.0):  # NaN fails too
                raise ValueError(f"class_accel[{name!r}] must be in [0, 20] m/s^2, got {a}")
        return v


ROBUST_OFF = {"participant_accel": 0.0, "class_accel": {}, "velocity_sigmas": 0.0, "brake_decel_fraction": 0.0,
              "scan_obstacles": 0, "contact_horizon": 0.0, "sidestep_horizon": 0.0}
"""Parameters that reduce the filter to the plain CBF-QP of the issue (tracked velocity, no margin for
acceleration or braking, the nominal as the target): the QP checks of SAFETY.md figures 1 and 2 are
written for that form."""
