"""SARL checkpoints: ``torch.save`` of plain containers, verified before they are unpickled.

Format ``{"format": "sarl-checkpoint/1", "config": SarlConfig dict, "state_dict": {name: tensor},
"meta": dict}`` (``meta``: the training config, the command, episode counts, figures). Integrity as
every shipped checkpoint of this repository (``jppd_joint.checkpoint.verify_checkpoint``): the
shipped table in code (``jppd_joint/checkpoint_manifest.py``), else ``checkpoint_sha256``, else the
``<file>.sha256`` sidecar, else refused unless trusted. Loading uses ``weights_only=True`` and
checks the config, every tensor's shape and finiteness.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from pydantic import ValidationError

from jppd_core.checkpoints import find_checkpoint
from jppd_core.errors import UserError
from jppd_joint.checkpoint import check_state_dict, read_payload, write_payload
from jppd_sarl.network import SarlValueNetwork
from jppd_sarl.sarl_config import SarlConfig

FORMAT = "sarl-checkpoint/1"
PACKAGE_DIR = Path(__file__).resolve().parent
TRAIN_COMMAND = "jppd sarl-train configs/train_sarl.yaml"


def resolve_checkpoint(name: str, key: str = "planner.params.checkpoint") -> Path:
    """A path, or a bare file name in ``JPPD_CHECKPOINT_DIR``'s / the clone's ``jppd_sarl/checkpoints``.

    Raises:
        UserError: one line naming every folder searched and the training command.
    """
    hint = f"train one with `{TRAIN_COMMAND}` (docs/sarl.md; a shipped pilot: checkpoint=sarl_pilot.pt)"
    return find_checkpoint(name, "jppd_sarl", PACKAGE_DIR, key, hint=hint)


def save_checkpoint(path: str | Path, net: SarlValueNetwork, config: SarlConfig,
                    meta: dict[str, Any] | None = None) -> str:
    """Write ``path`` atomically and its ``<path>.sha256``; returns the sha256."""
    return write_payload(path, FORMAT, config.model_dump(mode="json"), net, meta)


def load_checkpoint(path: str | Path, expect_sha256: str | None = None,
                    trust: bool = False) -> tuple[SarlValueNetwork, SarlConfig, dict[str, Any]]:
    """Verify and load; returns (network in eval mode, its config, meta).

    Raises:
        UserError: one line per problem, each naming the file (at most five, then a count).
    """
    path = Path(path)
    payload = read_payload(path, FORMAT, expect_sha256, trust, " (a `jppd sarl-train` checkpoint)")
    try:
        config = SarlConfig.model_validate(payload.get("config"))
    except ValidationError as exc:
        raise UserError([f"{path}: config.{'.'.join(map(str, e['loc']))}: {e['msg']}" for e in exc.errors()][:5]) from None
    net = SarlValueNetwork(config.network)
    check_state_dict(path, net.state_dict(), payload.get("state_dict"))
    net.load_state_dict(payload["state_dict"])
    net.eval()
    return net, config, dict(payload.get("meta") or {})
