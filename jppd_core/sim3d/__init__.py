"""The second world engine: MuJoCo (``world: {engine: mujoco}``), behind the same loop.

``jppd_core.sim3d.world.MujocoWorld`` plays the episodes of ``jppd_core.sim.world.World`` (the
same participants and their decisions, the same sensors' noise, the same metrics inputs) with
the robot as a wheeled base on MuJoCo contacts, participants and props as MuJoCo geoms, a LiDAR
by MuJoCo ray casting and collisions judged by MuJoCo contacts. The ``mujoco`` package is the
optional ``[mujoco]`` extra; nothing here imports it unless a MuJoCo world is built.

The engine lives outside ``jppd_core/sim`` so that ``simulator_fingerprint()`` (which hashes
that folder) and every 2D episode stay what they were; ``engine_fingerprint`` names this code.
"""

from __future__ import annotations

import hashlib
import importlib
from pathlib import Path
from types import ModuleType

from jppd_core import errors

INSTALL_HINT = "pip install 'jppd[mujoco]'"


def require_mujoco() -> ModuleType:
    """The ``mujoco`` module, or a one-line ``UserError`` (exit 2) naming the install command."""
    try:
        return importlib.import_module("mujoco")
    except ImportError as exc:
        raise errors.UserError(f"world.engine: mujoco needs the mujoco package, which is not installed "
                               f"({exc}); install it with {INSTALL_HINT}") from exc


def engine_fingerprint() -> str:
    """``mujoco-<version>-<hash>``: sha256 (16 hex) of ``jppd_core/sim/*.py`` and ``jppd_core/sim3d/*.py``
    (the participants' decisions live in the first) with the MuJoCo version, so 2D and MuJoCo
    records never share a ``simulator`` value."""
    mujoco = require_mujoco()
    h = hashlib.sha256()
    root = Path(__file__).resolve().parent
    for folder in (root.parent / "sim", root):
        for path in sorted(folder.glob("*.py")):
            h.update(f"{folder.name}/{path.name}".encode() + b"\0" + path.read_bytes() + b"\0")
    return f"mujoco-{mujoco.__version__}-{h.hexdigest()[:16]}"


__all__ = ["INSTALL_HINT", "engine_fingerprint", "require_mujoco"]
