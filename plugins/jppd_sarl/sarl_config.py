"""What a SARL checkpoint fixes: its state features, its reward and its network sizes.

Kept torch-free so the planner's parameters and the training config validate without torch.
Every model here is stored in the checkpoint (``config``) and read back by the planner, so a
planner always builds the state and the rewards its network was trained with.
"""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict, Field


class StateConfig(BaseModel):
    """The joint state's entities and the discrete action set.

    | key | default | unit | meaning |
    |---|---|---|---|
    | max_humans | 8 | - | nearest tracked participants (centre distance) taken as humans |
    | sensing_range | 6.0 | m | participants farther (centre distance) are ignored |
    | max_static | 4 | - | nearest static points (walls, polygon edges, disc props) as zero-velocity entities |
    | static_radius | 2.0 | m | static points farther from the robot's centre are ignored |
    | speeds | 5 | - | speeds ``(e^(i/speeds) - 1) / (e - 1) v_pref``, i = 1..speeds (the paper's exponential spacing) |
    | headings | 16 | - | headings evenly spaced over 2 pi, 0 = toward the goal |
    """

    model_config = ConfigDict(extra="forbid", frozen=True)

    max_humans: int = Field(8, ge=0, le=32)
    sensing_range: float = Field(6.0, gt=0, allow_inf_nan=False)
    max_static: int = Field(4, ge=0, le=16)
    static_radius: float = Field(2.0, gt=0, allow_inf_nan=False)
    speeds: int = Field(5, ge=1, le=16)
    headings: int = Field(16, ge=4, le=64)

    @property
    def max_entities(self) -> int:
        return self.max_humans + self.max_static


class RewardConfig(BaseModel):
    """The original's reward (Chen et al. 2019, eq. 5), its discount and its time scale.

    Per decision: ``collision`` when the robot touches anyone or anything (the episode ends);
    ``goal`` when it reaches the goal (ends); else, when the smallest clearance to a participant
    ``d`` is below ``discomfort_dist``, ``(d - discomfort_dist) * discomfort_factor`` (the paper's
    ``-0.1 + d / 2``) scaled by ``dt / reward_dt``: the paper decides every 0.25 s, we every control
    period, so the discomfort per second matches the paper's. Discount ``gamma ** (dt * v_pref)``
    per decision (the original's ``gamma_bar``).
    """

    model_config = ConfigDict(extra="forbid", frozen=True)

    goal: float = 1.0
    collision: float = -0.25
    discomfort_dist: float = Field(0.2, ge=0, allow_inf_nan=False)  # [m]
    discomfort_factor: float = Field(0.5, ge=0, allow_inf_nan=False)  # [1/m]
    reward_dt: float = Field(0.25, gt=0, allow_inf_nan=False)  # [s] the paper's time step
    gamma: float = Field(0.9, gt=0, le=1)


class NetworkConfig(BaseModel):
    """Layer widths of the value network (the original's ``sarl`` defaults)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    mlp1: tuple[int, ...] = Field((150, 100), min_length=1)  # interaction module (last ReLU kept)
    mlp2: tuple[int, ...] = Field((100, 50), min_length=1)  # per-entity feature
    attention: tuple[int, ...] = Field((100, 100), min_length=1)  # hidden widths; a 1-wide score layer follows
    mlp3: tuple[int, ...] = Field((150, 100, 100), min_length=1)  # value MLP; a 1-wide output follows
    global_state: bool = True  # attention sees each entity and the mean over entities


class SarlConfig(BaseModel):
    """Everything a checkpoint's network needs around it; ``dt`` [s] is the control period it decides at."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    dt: float = Field(0.1, gt=0, allow_inf_nan=False)
    state: StateConfig = StateConfig()
    reward: RewardConfig = RewardConfig()
    network: NetworkConfig = NetworkConfig()
