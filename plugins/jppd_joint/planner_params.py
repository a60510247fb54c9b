"""Parameters of the JPPD planners (no torch here: the registry validates them cheaply)."""

from __future__ import annotations

from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator


class SamplingParams(BaseModel):
    """What every component that samples a checkpoint takes: the file, S, M, the ODE step, threads."""

    model_config = ConfigDict(extra="forbid", frozen=True)
    checkpoint: str = "jppd.pt"
    # integrity (SAFETY.md rule 7): a checkpoint that is neither shipped nor has a <file>.sha256 beside
    # it needs its sha256 here, or trust_checkpoint (reported on stderr; --trust-checkpoint sets it)
    checkpoint_sha256: str | None = Field(None, pattern=r"^[0-9a-fA-F]{64}$")
    trust_checkpoint: bool = False
    steps: int = Field(10, ge=1, le=200)
    samples: int = Field(16, ge=1, le=256)
    method: Literal["euler", "midpoint", "heun"] = "euler"
    threads: int = Field(1, ge=1)
    seed_offset: int = 0


class JointPlannerParams(SamplingParams):
    guidance: Literal["dspg", "fixed_repulsion", "none"] = "dspg"
    ddpm_eta: float = Field(0.0, ge=0.0, le=1.0)  # DDPM checkpoints: 0 DDIM, 1 the ancestral DDPM sampler
    lambda_max: float = Field(5.0, ge=0)
    rho0: float = Field(0.5, ge=0, le=1)
    guide_rows: Literal["robot", "all"] = "robot"
    guide_clip: float = Field(1.0, gt=0)
    guide_grad: Literal["analytic", "autograd"] = "analytic"  # DSPG's gradient (sampler.py); autograd the reference
    guide_occupancy: bool = True  # the learned occupancy term in DSPG's guidance (the selector keeps it)
    risk_over: Literal["own", "all", "all_exact", "all_quantiles"] = "all"  # all = all_exact, O(M^2)
    risk_groups: int = Field(4, ge=1, le=128)  # all_quantiles: groups per participant and step (2 points each)
    w_consistency: float = Field(1.0, ge=0)  # tuned on episode seeds 1000-1005 (docs/results/jppd.md)
    w_goal: float = Field(1.0, ge=0)  # the selector's weight on the goal distance [1/m] (selection.py)
    w_risk: float = Field(1.0, ge=0)  # and on the clearance risk R
    keep_previous: bool = False  # the shifted previous plan is a candidate beside the samples
    warm_start: bool = False
    warm_rho: float = Field(0.5, ge=0, lt=1)
    segment_steps: int = Field(5, ge=1, le=64)
    # comfortable braking (comfort.py): the command's deceleration capped at brake_comfort x max_accel
    # unless the cap leaves less clearance than brake_margin [m] and than the raw command over
    # brake_lookahead_s [s]; None: off. Holonomic bases only (a unicycle pursues a look-ahead point)
    brake_comfort: float | None = Field(None, gt=0, le=1)
    brake_margin: float = Field(0.3, ge=0)
    brake_lookahead_s: float = Field(1.5, gt=0, le=10)
    # flow: the flow integrated in `steps` (the reference); shortcut: a distilled shortcut checkpoint's
    # few-step jumps (default checkpoint SHORTCUT_CHECKPOINT; sampler.py, training/distill.py)
    sampler: Literal["flow", "shortcut"] = "flow"
    # who takes the n_max slots when more participants are tracked (features.slot_order); null: the
    # checkpoint's rule (a model trained with the other one sees crowds it was not trained on)
    slot_rule: Literal["clearance", "approach"] | None = None

    @model_validator(mode="before")
    @classmethod
    def _shortcut_checkpoint(cls, data: Any) -> Any:
        """``sampler: shortcut`` without a ``checkpoint`` loads the distilled default."""
        if isinstance(data, dict) and data.get("sampler") == "shortcut" and "checkpoint" not in data:
            data = {**data, "checkpoint": SHORTCUT_CHECKPOINT}
        return data

    @model_validator(mode="after")
    def _shortcut_options(self) -> "JointPlannerParams":
        if self.sampler == "shortcut":
            if self.method != "euler":
                raise ValueError(f"method: {self.method} goes with sampler flow; sampler shortcut takes "
                                 "one evaluation per step (method euler)")
            if self.warm_start:
                raise ValueError("warm_start: sampler shortcut starts from noise (set warm_start false)")
            if self.steps > SHORTCUT_MAX_STEPS:
                raise ValueError(f"steps: {self.steps} with sampler shortcut; expected 1 to {SHORTCUT_MAX_STEPS} "
                                 "(a few-step sampler; the flow is the reference at more)")
        return self


SHORTCUT_CHECKPOINT = "jppd_shortcut.pt"
SHORTCUT_MAX_STEPS = 16

HYBRID_KINDS = ("previous", "route", "mpc_cv")


class HybridParams(JointPlannerParams):
    """jppd_hybrid: which deterministic candidates join the samples (hybrid.py)."""

    candidates: tuple[Literal["previous", "route", "mpc_cv"], ...] = HYBRID_KINDS
    reroute_m: float = Field(1.5, gt=0)  # [m] recompute the route when the robot is this far off it


class BladeParams(JointPlannerParams):
    """``blade_separate``: the predictor stage's checkpoint and steps on top of the JPPD keys.

    ``checkpoint`` is the planner stage; ``steps`` its sampler steps; ``predictor_steps`` the
    predictor stage's (default: the same); guidance defaults to the fixed repulsion.
    """

    checkpoint: str = "blade_planner.pt"
    predictor_checkpoint: str = "blade_predictor.pt"
    predictor_checkpoint_sha256: str | None = Field(None, pattern=r"^[0-9a-fA-F]{64}$")
    predictor_steps: int | None = Field(None, ge=1, le=200)
    guidance: Literal["dspg", "fixed_repulsion", "none"] = "fixed_repulsion"
    sampler: Literal["flow"] = "flow"  # no shortcut stages (yet)


class DiffusionPredictorParams(SamplingParams):
    """``diffusion_predictor``: the BLADE predictor stage as a stand-alone predictor."""

    checkpoint: str = "blade_predictor.pt"
