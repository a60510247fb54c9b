"""The simulator: pymunk world, reactive participants, sensors (see ``world.py``).

``simulator_fingerprint()`` names the simulator's code so that an episode record, a bench table
or a training set made on another simulator is recognisable.
"""

from __future__ import annotations

import hashlib
from pathlib import Path


def _hash_sources() -> str:
    h = hashlib.sha256()
    for path in sorted(Path(__file__).resolve().parent.glob("*.py")):
        h.update(path.name.encode())
        h.update(b"\0")
        h.update(path.read_bytes())
        h.update(b"\0")
    return h.hexdigest()[:16]


# Read when the package is imported, i.e. just before its modules load, so that a process
# reports the code it runs even if the files change while it runs.
_FINGERPRINT = _hash_sources()


def simulator_fingerprint() -> str:
    """sha256 (16 hex) of the source of every ``jppd_core/sim/*.py`` file, by sorted file name.

    Any change to the simulator's code (participants, physics, sensors, geometry) changes it;
    nothing outside this folder does. Hashed once per process, when ``jppd_core.sim`` is imported.
    """
    return _FINGERPRINT


__all__ = ["simulator_fingerprint"]
