"""Older simulators whose episodes the current one reproduces bit for bit.

A change to ``jppd_core/sim`` that only makes it faster changes ``simulator_fingerprint()`` while
every episode stays the same; data, records and cached twins made before it stay valid. This table
says so, per current fingerprint (so any later change to the simulator voids it until it is
checked again). Each entry was checked with ``python benchmarks/sim_identity.py --old-tree
<worktree of the older commit>`` (every history array of 14 closed-loop episodes, robot runs and
twins, plus snapshot/restore segments at 16 and 64 participants, identical). It lives outside
``jppd_core/sim`` because the fingerprint hashes that folder.
"""

from __future__ import annotations

from jppd_core.sim import simulator_fingerprint

# current fingerprint -> {older fingerprint: the commit it was checked at, and against}
IDENTICAL_EPISODES: dict[str, dict[str, str]] = {
    "2a01a1367891a242": {"72593dfbfa1ef5f4": "de83da2, checked against 9ac6a6c on 2026-12-21 (issue 18)"},
    # issue 18 item 1, the one-row ORCA and the actuator on Python floats (9b320a1): all 16 cases
    # identical against 69dd11a and against 6d4458c (both 2a01a1367891a242); 72593dfbfa1ef5f4
    # through 2a01a1367891a242's own entry.
    "7ebfb9140ff45159": {
        "2a01a1367891a242": "9b320a1, checked against 69dd11a and 6d4458c on 2026-12-21 (issue 18)",
        "72593dfbfa1ef5f4": "9b320a1 = 2a01a1367891a242 (checked as above) = 72593dfbfa1ef5f4 (de83da2's entry)",
    },
    # issue 18, the participants' many-row ORCA solved row by row on Python floats (linearProgram2
    # and 3), cached static columns (walls' projections, line of sight) and observer terms (56db7cb,
    # 05f7761): all 16 cases identical against 605f482 (7ebfb9140ff45159), twice on this code and
    # once on 56db7cb's ORCA change alone; the older fingerprints through 7ebfb9140ff45159's entry.
    "9f89d85b053888b8": {
        "7ebfb9140ff45159": "05f7761, checked against 605f482 on 2026-12-21 (issue 18)",
        "2a01a1367891a242": "05f7761 = 7ebfb9140ff45159 (checked as above) = 2a01a1367891a242 (9b320a1's entry)",
        "72593dfbfa1ef5f4": "05f7761 = 7ebfb9140ff45159 (checked as above) = 72593dfbfa1ef5f4 (9b320a1's entry)",
    },
    # 69e3a9a: the two caches of 05f7761 each held in one tuple; all 16 cases identical against
    # 605f482 again, so 9f89d85b053888b8 (checked against the same tree) plays the same episodes.
    "706f28cd69801b56": {
        "9f89d85b053888b8": "69e3a9a = 7ebfb9140ff45159 = 9f89d85b053888b8 (both checked against 605f482)",
        "7ebfb9140ff45159": "69e3a9a, checked against 605f482 on 2026-12-21 (issue 18)",
        "2a01a1367891a242": "69e3a9a = 7ebfb9140ff45159 (checked as above) = 2a01a1367891a242 (9b320a1's entry)",
        "72593dfbfa1ef5f4": "69e3a9a = 7ebfb9140ff45159 (checked as above) = 72593dfbfa1ef5f4 (9b320a1's entry)",
    },
    # issue 18, the physics substeps' pymunk calls made straight into its C library (space_calls.py,
    # the same C calls with the same arguments): all 16 cases identical against c9dd172
    # (706f28cd69801b56); the older fingerprints through 706f28cd69801b56's entry.
    "c9ab42ea17922bf9": {
        "706f28cd69801b56": "space_calls (on c9dd172), checked against c9dd172 on 2026-12-21 (issue 18)",
        "9f89d85b053888b8": "space_calls = 706f28cd69801b56 (checked as above) = 9f89d85b053888b8 (69e3a9a's entry)",
        "7ebfb9140ff45159": "space_calls = 706f28cd69801b56 (checked as above) = 7ebfb9140ff45159 (69e3a9a's entry)",
        "2a01a1367891a242": "space_calls = 706f28cd69801b56 (checked as above) = 2a01a1367891a242 (69e3a9a's entry)",
        "72593dfbfa1ef5f4": "space_calls = 706f28cd69801b56 (checked as above) = 72593dfbfa1ef5f4 (69e3a9a's entry)",
    },
}


def same_episodes(fingerprint: str) -> bool:
    """Whether a record made on the simulator ``fingerprint`` is what this simulator plays."""
    current = simulator_fingerprint()
    return fingerprint == current or fingerprint in IDENTICAL_EPISODES.get(current, {})


__all__ = ["IDENTICAL_EPISODES", "same_episodes"]
