"""``jppd train CONFIG``: the training configuration file (YAML), validated.

Example (configs/train_jppd.yaml)::

    data: /tmp/jppd_runs/data_v1          # output of `jppd data generate` (or a list of directories)
    work_dir: /tmp/jppd_runs/train_jppd    # resumable state, logs, curves
    output: checkpoints/jppd.pt            # the shipped checkpoint
    model: {attention: bidirectional}      # ModelConfig keys (sizes, layout, objective)
    steps: 40000
    batch: 64
    lr: 1.0e-4
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Literal

import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, ValidationInfo, field_validator

from jppd_core.errors import UserError
from jppd_joint.model_config import ModelConfig


class LossConfig(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)
    lambda_occ: float = Field(0.2, ge=0)
    lambda_safe: float = Field(0.02, ge=0)
    lambda_clf: float = Field(0.1, ge=0)
    eta: float = Field(0.01, ge=0)
    robot_mask_rate: float = Field(0.15, ge=0, le=1)
    ego_velocity_dropout: float = Field(0.0, ge=0, le=1)  # share of windows trained without the robot's velocity
    occ_queries: int = Field(48, ge=4)


class DistillConfig(BaseModel):
    """``distill:`` (training/distill.py): a shortcut student of a flow-matching teacher.

    | key | default | meaning |
    |---|---|---|
    | teacher | - | the teacher checkpoint (a path, or a shipped file name such as `jppd.pt`) |
    | teacher_sha256, trust_teacher | null, false | its integrity, as `checkpoint_sha256` / `trust_checkpoint` |
    | levels | [1, 2, 4] | sampler step counts S the student learns (jumps of d = 1 / S on the grid j / S) |
    | teacher_steps | 10 | the reference's Euler steps: a jump of d takes ceil(teacher_steps d) teacher steps |
    | flow_share | 0.2 | share of each batch that learns d = 0 (the teacher's instantaneous field) |
    """

    model_config = ConfigDict(extra="forbid", frozen=True)
    teacher: str = Field(min_length=1)
    teacher_sha256: str | None = Field(None, pattern=r"^[0-9a-fA-F]{64}$")
    trust_teacher: bool = False
    levels: tuple[int, ...] = Field((1, 2, 4), min_length=1)
    teacher_steps: int = Field(10, ge=1, le=200)
    flow_share: float = Field(0.2, ge=0, le=1)

    @field_validator("levels")
    @classmethod
    def _levels(cls, v: tuple[int, ...]) -> tuple[int, ...]:
        if any(s < 1 or s > 16 for s in v):
            raise ValueError(f"step counts 1 to 16 (found {list(v)})")
        return v


class TrainConfig(BaseModel):
    """| key | default | meaning |
    |---|---|---|
    | data | - | directory written by `jppd data generate` or `jppd data dagger`, or a list of them (aggregated) |
    | work_dir | - | resumable state (`state.pt`), `log.jsonl`, `curves.png`, `curves.rrd` |
    | output | - | path of the final checkpoint (+ `.sha256`) |
    | model | {} | ModelConfig keys |
    | loss | {} | loss weights (training/losses.py) |
    | steps, batch, lr, weight_decay, warmup | 40000, 64, 1e-4, 1e-4, 500 | AdamW with linear warm-up, then cosine to lr / 10 |
    | seed | 0 | torch / sampling seed |
    | stride | 1 | window stride within an episode |
    | max_episodes | null | use only the first N episode files of each data directory |
    | drop_stalls_after_s | null | leave out windows whose robot has been at rest this long [s] and stays still (deadlock waits) |
    | data_weights | null | one sampling weight per data directory: a directory of weight w is drawn as if its windows were listed w times (a small DAgger round beside a large base campaign) |
    | drop_outcomes | [] | leave out the recorded episodes (not DAgger labels) that ended so, e.g. [timeout]: a teacher standing to the time cap |
    | init_from | null | start from this checkpoint's weights and sigma_data (fine-tuning, e.g. the previous DAgger round); its model config must equal `model` |
    | val_fraction | 0.02 | episodes held out for the validation loss (the tail of each data directory) |
    | checkpoint_every, log_every | 1000, 50 | steps |
    | threads | 0 | torch intra-op threads (0 = torch default) |
    | allow_stale_data | false | train on episodes made on another simulator (`--allow-stale-data`; logged) |
    | distill | null | DistillConfig: distil a few-step shortcut student of a teacher checkpoint instead (training/distill.py; `model` and `loss` then unused, the student is the teacher's network) |
    """

    model_config = ConfigDict(extra="forbid", frozen=True)
    data: str | list[str] = Field(min_length=1)
    work_dir: str
    output: str
    model: ModelConfig = ModelConfig()
    loss: LossConfig = LossConfig()
    steps: int = Field(40000, ge=1)
    batch: int = Field(64, ge=1)
    lr: float = Field(1e-4, gt=0)
    weight_decay: float = Field(1e-4, ge=0)
    warmup: int = Field(500, ge=0)
    seed: int = 0
    stride: int = Field(1, ge=1)
    max_episodes: int | None = Field(None, ge=1)
    drop_stalls_after_s: float | None = Field(None, gt=0)
    data_weights: tuple[float, ...] | None = None
    drop_outcomes: tuple[Literal["success", "collision", "timeout"], ...] = ()
    init_from: str | None = Field(None, min_length=1)
    val_fraction: float = Field(0.02, ge=0, lt=1)
    checkpoint_every: int = Field(1000, ge=1)
    log_every: int = Field(50, ge=1)
    threads: int = Field(0, ge=0)
    allow_stale_data: bool = False
    distill: DistillConfig | None = None

    @field_validator("data_weights")
    @classmethod
    def _one_positive_weight_per_directory(cls, v: tuple[float, ...] | None, info: ValidationInfo) -> tuple[float, ...] | None:
        data = info.data.get("data")
        n = 1 if isinstance(data, str) else len(data or [])
        if v is not None and (len(v) != n or any(w <= 0 for w in v)):
            raise ValueError(f"expected {n} positive weights, one per data directory (found {list(v)})")
        return v

    def data_dirs(self) -> list[str]:
        """The data directories, in order (one for a single ``data`` string)."""
        return [self.data] if isinstance(self.data, str) else list(self.data)


def load_train_config(path: str | Path, overrides: dict[str, Any] | None = None) -> TrainConfig:
    """Read and validate; one ``FILE: key: problem`` line per error (UserError, exit 2)."""
    path = Path(path)
    try:
        raw = yaml.safe_load(path.read_text())
    except FileNotFoundError:
        raise UserError([f"{path}: file not found"]) from None
    except yaml.YAMLError as exc:
        raise UserError([f"{path}: not valid YAML ({str(exc).splitlines()[0]})"]) from None
    if not isinstance(raw, dict):
        raise UserError([f"{path}: expected a mapping of training keys"])
    raw.update(overrides or {})
    try:
        return TrainConfig.model_validate(raw)
    except ValidationError as exc:
        lines = [f"{path}: {'.'.join(map(str, e['loc']))}: {e['msg']}" for e in exc.errors()]
        more = len(lines) - 5
        raise UserError(lines[:5] + ([f"and {more} more"] if more > 0 else [])) from None
