"""Resumable training state of the ETH/UCY training scripts: one run's state file and its key.

The state resumes only the very same run (data, model and parameters: the ``key``, stored as
JSON beside the state). Written atomically, loaded with ``weights_only=True``.
"""

from __future__ import annotations

import json
import os
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import torch


class RunState:
    """``work/<stem>.state.pt`` and ``.json`` of one training run."""

    def __init__(self, work: Path, stem: str, key: dict[str, Any]):
        self.work = Path(work)
        self.path = self.work / f"{stem}.state.pt"
        self.key_path = self.path.with_suffix(".json")
        self.key = json.loads(json.dumps(key))  # as stored: tuples become lists

    def clash(self) -> str | None:
        """A one-line error if a state of another run is there, else None."""
        if self.path.is_file() and (not self.key_path.is_file() or json.loads(self.key_path.read_text()) != self.key):
            return (f"{self.path}: training state of another run (data, model or parameters differ); delete it to "
                    f"start over")
        return None

    def resume(self) -> dict | None:
        """The saved state, or None when the run starts fresh."""
        if not self.path.is_file():
            return None
        print(f"resuming from {self.path}", flush=True)
        return torch.load(self.path, map_location="cpu", weights_only=True)

    def save(self, state: dict) -> None:
        """Write ``state`` atomically, with the run's key beside it."""
        self.work.mkdir(parents=True, exist_ok=True)
        tmp = self.path.with_suffix(".tmp")
        torch.save(state, tmp)
        os.replace(tmp, self.path)
        self.key_path.write_text(json.dumps(self.key) + "\n")


def progress_printer(total: int, keys: Sequence[str]) -> Callable[[int, dict[str, float]], None]:
    """A ``progress(step, means)`` that prints the step, the named loss parts, steps/s and elapsed s."""
    t0 = time.perf_counter()
    last = [t0, 0]

    def progress(step: int, parts: dict[str, float]) -> None:
        now = time.perf_counter()
        rate = (step - last[1]) / max(now - last[0], 1e-9)
        last[:] = [now, step]
        shown = "  ".join(f"{k} {v:.4f}" for k, v in parts.items() if k in keys)
        print(f"step {step}/{total}  {shown}  {rate:.2f} steps/s  {now - t0:.0f} s", flush=True)

    return progress
