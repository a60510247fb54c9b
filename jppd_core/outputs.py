"""Output folders of ``jppd run`` and ``jppd bench``: proven writable before the first episode.

An unwritable ``--out`` (a read-only file system, ``/proc/x``, a path through a regular file) used
to fail with a traceback after every episode had been simulated, losing them all. ``OutputLock``
keeps a second run out of a folder that one is writing.
"""

from __future__ import annotations

import os
import sys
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


LOCK_NAME = ".jppd.lock"


class OutputLock:
    """An exclusive lock on an output folder, held while one ``jppd bench`` / ``jppd run`` writes it.

    ``OUT/.jppd.lock`` is locked with ``flock`` (the kernel drops the lock when its holder dies, so a
    lock left by a killed run is taken over) and names its holder (pid, command, start time) for
    the refusal message; it is emptied when released.
    """

    def __init__(self, out: Path, command: str):
        import fcntl
        import json
        import time

        self.path = out / LOCK_NAME
        self._fd: int | None = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(self._fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            holder = _holder(self._fd)
            os.close(self._fd)
            self._fd = None
            who = (f"pid {holder.get('pid', '?')}, {holder.get('command', 'jppd')}, since "
                   f"{holder.get('started_utc', '?')}") if holder else "a process that holds its lock"
            raise UserError(f"--out {out}: found another run writing there ({who}); expected one run per "
                            f"output folder: wait for it to end, or give another --out") from None
        old = _holder(self._fd)
        if old.get("pid") and old.get("pid") != os.getpid() and not _alive(int(old["pid"])):
            print(f"note: {self.path}: took over the lock of pid {old['pid']} ({old.get('command', 'jppd')}), "
                  f"which is not running", file=sys.stderr)
        os.ftruncate(self._fd, 0)
        os.pwrite(self._fd, (json.dumps({"pid": os.getpid(), "command": command, "started_utc": time.strftime(
            "%Y-%m-%dT%H:%M:%SZ", time.gmtime())}) + "\n").encode(), 0)
        os.fsync(self._fd)

    def release(self) -> None:
        if self._fd is None:
            return
        try:
            os.ftruncate(self._fd, 0)  # a clean end leaves no holder to take over
        except OSError:
            pass
        os.close(self._fd)  # closing drops the flock
        self._fd = None

    def __enter__(self) -> "OutputLock":
        return self

    def __exit__(self, *exc: object) -> None:
        self.release()


def _holder(fd: int) -> dict:
    import json

    try:
        data = json.loads(os.pread(fd, 4096, 0) or b"{}")
    except (OSError, ValueError):
        return {}
    return data if isinstance(data, dict) else {}


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True
