"""Where a plugin's checkpoints are found: a clone's ``plugins/<package>/checkpoints``, or
``JPPD_CHECKPOINT_DIR`` for an installed wheel.

The checkpoints (about 150 MB: ``jppd_joint`` 40 MB, ``jppd_ethucy`` 110 MB) are not package data:
a wheel carrying them would make every install, the torch-free core included, pay for them, and
exceeds the size a package index takes by default. They live in the repository, so a clone and an
editable install (``pip install -e .``) find them beside the code. An installed wheel finds them
through ``JPPD_CHECKPOINT_DIR``: one or more folders (``os.pathsep``-separated) laid out like the
clone's ``plugins/`` folder, ``<root>/<package>/checkpoints/<file>`` (so pointing it at a clone's
``plugins/`` works). Folders named there are searched first, the package's own folder last; a file
not found anywhere is a one-line error naming every folder that was searched.

The shipped-checkpoint sha256 table (``jppd_joint.checkpoint_manifest``) is keyed by
``<package>/checkpoints/<file>`` relative to such a root, so a copy under ``JPPD_CHECKPOINT_DIR``
is verified against it exactly as the clone's file is (``relative_key``).

Only paths here: no torch, no unpickling (that is ``jppd_joint.checkpoint``).
"""

from __future__ import annotations

import os
from pathlib import Path

from jppd_core.errors import UserError

ENV_CHECKPOINT_DIR = "JPPD_CHECKPOINT_DIR"
SUBDIR = "checkpoints"


def checkpoint_roots() -> list[Path]:
    """The folders named by ``JPPD_CHECKPOINT_DIR`` (``~`` expanded; empty entries dropped), in order."""
    raw = os.environ.get(ENV_CHECKPOINT_DIR, "")
    return [Path(p).expanduser() for p in raw.split(os.pathsep) if p.strip()]


def checkpoint_dirs(package: str, package_dir: str | Path) -> list[Path]:
    """Where ``package``'s checkpoints are searched, in order: ``<root>/<package>/checkpoints`` for
    each root of ``JPPD_CHECKPOINT_DIR``, then ``<package_dir>/checkpoints`` (the clone's)."""
    dirs = [root / package / SUBDIR for root in checkpoint_roots()]
    dirs.append(Path(package_dir) / SUBDIR)
    return dirs


def checkpoint_dir(package: str, package_dir: str | Path) -> Path:
    """The first of ``checkpoint_dirs`` that exists (else the package's own, which writers create)."""
    dirs = checkpoint_dirs(package, package_dir)
    return next((d for d in dirs if d.is_dir()), dirs[-1])


def not_found_lines(name: str, package: str, package_dir: str | Path, key: str | None = None,
                    hint: str | None = None) -> list[str]:
    """The error for a checkpoint ``name`` found nowhere, as one line (one problem, one line):
    where it looked and how to fix it."""
    where = ", ".join(str(d) for d in checkpoint_dirs(package, package_dir))
    head = f"{key}: " if key else ""
    fix = (f"an installed jppd ships no checkpoints: set {ENV_CHECKPOINT_DIR} to a folder laid out "
           f"like a clone's plugins/ folder ({ENV_CHECKPOINT_DIR}=/path/to/jppd/plugins), "
           f"give the checkpoint's path")
    return [f"{head}checkpoint {name} not found: not a file, nor in {where}; {fix}" + (f", or {hint}" if hint else "")]


def find_checkpoint(name: str | Path, package: str, package_dir: str | Path, key: str | None = None,
                    hint: str | None = None) -> Path:
    """``name`` if it is a file, else the first ``<dir>/<name>`` of ``checkpoint_dirs``.

    Args:
        name: a path, or a bare file name of a shipped checkpoint (``jppd.pt``).
        package: the plugin package the checkpoint belongs to (``jppd_joint``).
        package_dir: that package's folder (``Path(__file__).parent`` of one of its modules).
        key: the config key that named it, for the message (``planner.params.checkpoint``).
        hint: how else to get one, appended to the message (``train one with ...``).
    Raises:
        UserError: found nowhere; the lines name every folder searched and ``JPPD_CHECKPOINT_DIR``.
    """
    path = Path(name)
    if path.is_file():
        return path
    if not path.is_absolute():
        for d in checkpoint_dirs(package, package_dir):
            if (d / path).is_file():
                return d / path
    raise UserError(not_found_lines(str(name), package, package_dir, key, hint))


def relative_key(path: str | Path, default_root: str | Path) -> str | None:
    """``<package>/checkpoints/<file>`` of a file under ``default_root`` (a clone's ``plugins/``) or
    under a root of ``JPPD_CHECKPOINT_DIR``; None for a file elsewhere."""
    p = Path(path).resolve()
    for root in [Path(default_root), *checkpoint_roots()]:
        try:
            rel = p.relative_to(root.resolve())
        except (ValueError, OSError):
            continue
        parts = rel.parts
        if len(parts) == 3 and parts[1] == SUBDIR:
            return rel.as_posix()
    return None


__all__ = ["ENV_CHECKPOINT_DIR", "checkpoint_dir", "checkpoint_dirs", "checkpoint_roots", "find_checkpoint",
           "not_found_lines", "relative_key"]
