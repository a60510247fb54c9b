"""What a missing or stale ETH/UCY checkpoint says: the one problem and the command that trains it.

No torch here: the protocol (``protocol.py``) imports it to turn a ``CheckpointNeeded`` raised
by a model factory into one line that names the exact ``jppd predict-train`` command for the
split being evaluated (data directory, split and checkpoint folder filled in).
"""

from __future__ import annotations

from pathlib import Path

from jppd_core.errors import UserError

TRAIN_COMMAND = "jppd predict-train"
# Rows that read the synthetic episodes (or start from a row that does) need --synthetic to train.
NEEDS_SYNTHETIC = ("@zero_shot", "@mmd", "jppd_native@")


def train_command(model: str, out: str | Path, data: str | Path = "DIR", split: str = "SPLIT") -> str:
    """``jppd predict-train --data DATA --scene SPLIT --models MODEL --checkpoint-dir OUT [--synthetic SIMDIR]``."""
    synthetic = " --synthetic SIMDIR" if any(k in model for k in NEEDS_SYNTHETIC) else ""
    return f"{TRAIN_COMMAND} --data {data} --scene {split} --models {model} --checkpoint-dir {out}{synthetic}"


class CheckpointNeeded(UserError):
    """Row ``model`` has no usable checkpoint at ``path`` for the training scenes being evaluated.

    ``why`` says what is wrong (``"no checkpoint"``, ``"trained on different data than these
    training scenes (...)"``). The message is one line; ``line(data, split)`` is the same line
    with the training command's data directory and split filled in.
    """

    def __init__(self, model: str, path: str | Path, why: str):
        self.model, self.path, self.why = model, Path(path), why
        super().__init__(self.line())

    def line(self, data: str | Path = "DIR", split: str = "SPLIT") -> str:
        return f"{self.model}: {self.why}: {self.path}; train it with: {train_command(self.model, self.path.parent, data, split)}"
