"""The JPPD model (CDiT + DSPG occupancy head) and its checkpoints.

A checkpoint is a ``torch.save`` of plain containers: ``{"format": "jppd-checkpoint/1",
"config": dict, "state_dict": {name: tensor}, "meta": dict}``. Loading uses
``weights_only=True`` (a hostile pickle is refused without running it, SAFETY.md figure 11),
then checks the format, the config, every tensor's shape against a freshly built model and that
every value is finite.

Integrity is mandatory (SAFETY.md rule 7, ``verify_checkpoint``): before the file is unpickled its
sha256 must match, in this order, the table in code for a shipped checkpoint
(``checkpoint_manifest.SHIPPED_SHA256``), else the ``checkpoint_sha256`` given in the config, else
the ``<file>.sha256`` beside it. A file with none of them loads only with ``trust`` (the
``trust_checkpoint`` param or ``--trust-checkpoint``), which says so on stderr.
"""

from __future__ import annotations

import hashlib
import os
import re
import sys
from pathlib import Path
from typing import Any

import torch
from pydantic import ValidationError
from torch import nn

from jppd_core.checkpoints import relative_key
from jppd_core.errors import UserError
from jppd_joint.checkpoint_manifest import SHIPPED_SHA256
from jppd_joint.model import CDiT
from jppd_joint.model_config import ModelConfig
from jppd_joint.safety_cost import OccupancyHead

FORMAT = "jppd-checkpoint/1"


class JointModel(nn.Module):
    """CDiT denoiser + the DSPG occupancy head, sharing the condition encoder."""

    def __init__(self, cfg: ModelConfig):
        super().__init__()
        self.cfg = cfg
        self.net = CDiT(cfg)
        self.occ = OccupancyHead(cfg.d_model, cfg.occ_hidden, cfg.horizon)


def sha256_of(path: str | Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def save_checkpoint(path: str | Path, model: JointModel, meta: dict[str, Any] | None = None) -> str:
    """Write atomically; also ``<path>.sha256``. Returns the sha256."""
    return write_payload(path, FORMAT, model.cfg.model_dump(), model, meta)


def write_payload(path: str | Path, fmt: str, config: dict[str, Any], net: torch.nn.Module,
                  meta: dict[str, Any] | None = None) -> str:
    """Write ``{format, config, meta, state_dict}`` atomically and ``<path>.sha256``; returns the sha256."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    payload = {"format": fmt, "config": config, "meta": dict(meta or {}),
               "state_dict": {k: v.detach().cpu().contiguous() for k, v in net.state_dict().items()}}
    tmp = path.with_suffix(path.suffix + ".tmp")
    torch.save(payload, tmp)
    os.replace(tmp, path)
    digest = sha256_of(path)
    path.with_suffix(path.suffix + ".sha256").write_text(f"{digest}  {path.name}\n")
    return digest


PLUGINS_ROOT = Path(__file__).resolve().parents[1]  # plugins/: the keys of SHIPPED_SHA256 start here
_SHA256 = re.compile(r"[0-9a-f]{64}")


def shipped_sha256(path: str | Path) -> str | None:
    """The in-code sha256 of a shipped checkpoint (``plugins/<package>/checkpoints/<file>``, or the
    same layout under a root of ``JPPD_CHECKPOINT_DIR``: ``jppd_core.checkpoints``), else None."""
    key = relative_key(path, PLUGINS_ROOT)
    return SHIPPED_SHA256.get(key) if key is not None else None


def verify_checkpoint(path: str | Path, expect_sha256: str | None = None, trust: bool = False,
                      sidecar: str | None = None) -> str:
    """Check a checkpoint file against its recorded sha256 before anything unpickles it.

    Args:
        path: the checkpoint file.
        expect_sha256: the sha256 the config gives (``checkpoint_sha256``), if any.
        trust: load a file that has no recorded sha256 at all (it is reported on stderr).
        sidecar: the sha256 a caller read from its own sidecar (e.g. an ETH/UCY ``.json``).
    Returns:
        The file's sha256.
    Raises:
        UserError: one line: no such file, a sha256 that does not match (the shipped table wins over
            any sidecar), or no recorded sha256 without ``trust``.
    """
    path = Path(path)
    if not path.is_file():
        raise UserError([f"{path}: checkpoint not found"])
    digest = sha256_of(path)
    shipped = shipped_sha256(path)
    side = path.with_suffix(path.suffix + ".sha256")
    if shipped is not None:
        recorded, source = shipped, "the shipped-checkpoint table (jppd_joint/checkpoint_manifest.py)"
    elif expect_sha256 is not None:
        recorded, source = str(expect_sha256).strip().lower(), "checkpoint_sha256"
        if not _SHA256.fullmatch(recorded):
            raise UserError([f"{path}: checkpoint_sha256: found {expect_sha256!r}; expected 64 hex digits"])
    elif sidecar is not None:
        recorded, source = sidecar, "its sidecar"
    elif side.is_file():
        recorded, source = (side.read_text().split() or [""])[0], side.name
    elif trust:
        print(f"warning: {path}: no recorded sha256; loaded unverified on trust_checkpoint "
              f"(sha256 {digest})", file=sys.stderr, flush=True)
        return digest
    else:
        raise UserError([f"{path}: no recorded sha256 (this file's is {digest}); expected the sha256 its source "
                         f"published as checkpoint_sha256 in the params, a {side.name} beside it, or "
                         f"--trust-checkpoint (trust_checkpoint: true)"])
    if recorded != digest:
        raise UserError([f"{path}: sha256 {digest} does not match {recorded} recorded in {source}; "
                         f"expected an unmodified file (refused before loading it)"])
    return digest


def _refusal(exc: Exception) -> str:
    """Why torch refused a file, in one clause: torch's advice to turn the protection off (or to
    allow-list what the file asks for) is left out, and nothing is cut mid-word."""
    advice = re.compile(r"Weights only load failed|Please file an issue|Check the documentation|weights_only`? set to|"
                        r"add_safe_globals|safe_globals|trusted source", re.I)
    paras = [" ".join(p.split()) for p in re.split(r"\n\s*\n", str(exc)) if p.strip()]
    paras = [re.split(r" was not an allowed global", re.sub(r"^.*?WeightsUnpickler error:\s*", "", p))[0]
             for p in paras]
    facts = [p for p in paras if p and not advice.search(p)]
    text = facts[0] if facts else (paras[0] if paras else type(exc).__name__)
    text = re.split(r"(?<=[.!?]) ", text, maxsplit=1)[0].rstrip(".")
    if len(text) > 160:
        text = text[:text.rfind(" ", 0, 157)] + " ..."
    return text if facts else f"{type(exc).__name__}: {text}"


def read_payload(path: Path, fmt: str, expect_sha256: str | None = None, trust: bool = False,
                 what: str = "") -> dict[str, Any]:
    """The checkpoint file's payload, verified (``verify_checkpoint``) before torch unpickles it
    weights-only, and of format ``fmt``; UserError in one line naming ``path`` (``what`` says
    which command writes that format)."""
    verify_checkpoint(path, expect_sha256, trust)
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # weights_only refuses anything but tensors and plain containers
        raise UserError([f"{path}: refused, not a weights-only checkpoint ({_refusal(exc)}); expected tensors "
                         f"and plain containers only"]) from None
    if not isinstance(payload, dict) or payload.get("format") != fmt:
        raise UserError([f"{path}: format: expected {fmt!r}{what}"])
    return payload


def check_state_dict(path: Path, expected: dict[str, torch.Tensor], state: Any) -> None:
    """UserError (one line per problem, each naming ``path``; five, then a count) unless ``state``
    holds exactly ``expected``'s tensors, with their shapes and finite floating-point values."""
    if not isinstance(state, dict):
        raise UserError([f"{path}: state_dict: expected a mapping of tensors"])
    problems = []
    for name, ref in expected.items():
        got = state.get(name)
        if not isinstance(got, torch.Tensor):
            problems.append(f"{path}: state_dict.{name}: missing")
        elif got.shape != ref.shape:
            problems.append(f"{path}: state_dict.{name}: shape {tuple(got.shape)}; expected {tuple(ref.shape)}")
        elif got.is_floating_point() and not bool(torch.isfinite(got).all()):
            problems.append(f"{path}: state_dict.{name}: non-finite values")
    problems += [f"{path}: state_dict.{name}: unexpected" for name in state if name not in expected]
    if problems:
        more = len(problems) - 5
        raise UserError(problems[:5] + ([f"and {more} more"] if more > 0 else []))


def load_checkpoint(path: str | Path, expect_sha256: str | None = None,
                    trust: bool = False) -> tuple[JointModel, dict[str, Any]]:
    """Verify (``verify_checkpoint``) and load a checkpoint; raises ``UserError`` naming the file and the problem."""
    path = Path(path)
    payload = read_payload(path, FORMAT, expect_sha256, trust)
    try:
        cfg = ModelConfig.model_validate(payload.get("config"))
    except ValidationError as exc:
        raise UserError([f"{path}: config.{'.'.join(map(str, e['loc']))}: {e['msg']}" for e in exc.errors()]) from None
    model = JointModel(cfg)
    check_state_dict(path, model.state_dict(), payload.get("state_dict"))
    model.load_state_dict(payload["state_dict"])
    model.eval()
    return model, dict(payload.get("meta") or {})
