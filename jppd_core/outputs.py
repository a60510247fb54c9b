"""Output folders of ``jppd run`` and ``jppd bench``: proven writable before the first episode.

An unwritable ``--out`` (a read-only file system, ``/proc/x``, a path through a regular file) used
to fail with a traceback after every episode had been simulated, losing them all.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

from jppd_core.errors import UserError


def ensure_writable_dir(out: Path, flag: str = "--out") -> None:
    """Create ``out`` (with its parents) and write, fsync and remove a probe file in it.

    Folders this call created are removed again when the check fails, so a refusal leaves
    nothing behind.

    Args:
        out: the output folder.
        flag: how the user named it, for the message (``--out``, or ``runs/NAME (the default)``).
    Raises:
        UserError: one line ``FLAG OUT: found REASON; expected a folder this user can write``.
    """
    created: list[Path] = []
    p = Path(os.path.abspath(out))
    while not os.path.lexists(p) and p.parent != p:
        created.append(p)
        p = p.parent
    try:
        out.mkdir(parents=True, exist_ok=True)
        fd, probe = tempfile.mkstemp(prefix=".jppd-write-check-", dir=out)
        try:
            os.write(fd, b"ok\n")
            os.fsync(fd)
        finally:
            os.close(fd)
            os.unlink(probe)
    except OSError as exc:
        for folder in created:  # deepest first
            try:
                folder.rmdir()
            except OSError:
                break
        reason = (exc.strerror or type(exc).__name__).lower()
        if out.exists() and not out.is_dir():
            reason = "a file, not a folder"
        where = f" at {exc.filename}" if exc.filename and os.path.abspath(exc.filename) != os.path.abspath(out) else ""
        raise UserError(f"{flag} {out}: found '{reason}'{where}; expected a folder this user can create "
                        f"and write (nothing was run)") from None
