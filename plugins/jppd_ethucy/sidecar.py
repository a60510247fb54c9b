"""The JSON sidecar of an ETH/UCY checkpoint (``<stem>.json`` beside ``<stem>.pt``), verified."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from jppd_core.errors import UserError
from jppd_joint.checkpoint import verify_checkpoint


def read_verified(path: str | Path, label: str, expect: dict[str, Any]) -> tuple[dict[str, Any], str]:
    """``path.json``'s content and ``path``'s sha256, after checking that both files exist, the
    JSON holds ``expect`` (e.g. its format) and records that sha256; a shipped checkpoint must
    also match the table in code (``jppd_joint.checkpoint_manifest``), whatever its JSON says.

    Raises:
        UserError: naming the file and the problem (``label`` says whose checkpoint).
    """
    path = Path(path)
    side = path.with_suffix(".json")
    for f in (path, side):
        if not f.is_file():
            raise UserError(f"{f}: {label} checkpoint file not found")
    try:
        info = json.loads(side.read_text())
    except json.JSONDecodeError as exc:
        raise UserError(f"{side}: not JSON ({exc})") from None
    if not isinstance(info, dict) or any(info.get(k) != v for k, v in expect.items()):
        raise UserError(f"{side}: expected " + ", ".join(f"{k} {v!r}" for k, v in expect.items()))
    digest = verify_checkpoint(path, sidecar=str(info.get("sha256")))
    return info, digest
