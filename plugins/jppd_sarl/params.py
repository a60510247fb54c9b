"""Parameters of the ``sarl`` planner (kept apart from the planner so registering it imports no torch).

| param | default | unit | meaning |
|---|---|---|---|
| ``checkpoint`` | ``sarl.pt`` | - | a path, or a file name in ``plugins/jppd_sarl/checkpoints`` (or ``JPPD_CHECKPOINT_DIR``) |
| ``checkpoint_sha256`` | null | - | the sha256 the checkpoint must have (else the shipped table, else its ``.sha256``) |
| ``trust_checkpoint`` | false | - | load a checkpoint with no recorded sha256 (said on stderr) |
| ``threads`` | 1 | - | torch threads of the value network |

The state, the action set and the reward are the checkpoint's (``jppd_sarl.sarl_config``), not
parameters: a network only knows the features it was trained on.
"""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict, Field

DEFAULT_CHECKPOINT = "sarl.pt"  # the full training run's output (docs/sarl.md); not yet trained
PILOT_CHECKPOINT = "sarl_pilot.pt"  # a short pilot run, shipped to try the planner, not to report


class SarlParams(BaseModel):
    """Parameters of ``sarl`` (module table)."""

    model_config = ConfigDict(extra="forbid", frozen=True, strict=True)

    checkpoint: str = Field(DEFAULT_CHECKPOINT, min_length=1)
    checkpoint_sha256: str | None = Field(None, pattern=r"^[0-9a-fA-F]{64}$")
    trust_checkpoint: bool = False
    threads: int = Field(1, ge=1, le=64)
