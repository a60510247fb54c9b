"""Failure-case table (issue 24 item 3): each failed episode's dominant cause, from bench records alone.

    python benchmarks/failure_cases.py RUN_DIR_OR_EPISODES [--json OUT.json]

Reads a ``jppd bench`` run's ``episodes.jsonl`` (a run folder, the file itself, or a committed
``episodes.jsonl.gz``), classifies every collision and timeout by the rules below, and prints a
markdown table: per mode (the suite's family label) and method, episodes, failures, failures by
cause and the dominant cause. Nothing is re-simulated: the rules read the record's outcome fields
and its ``failure_context`` (``jppd_core/failure_context.py``, docs/metrics.md). Bad input exits 2
with one line per problem.

Rules, first match wins (times are seconds before contact):

| cause | rule |
|---|---|
| ``reversal`` | touched a participant that turned round (> 120 deg within 0.3 s) at most ``REVERSAL_RECENT_S`` before contact: the forecast's horizon held the old direction |
| ``outside_slots`` | touched a participant whose clearance rank among those visible exceeded the method's slots at some sample in the last ``SLOT_WINDOW_S`` (JPPD rule: smallest clearance first) |
| ``late_detection`` | touched a participant first seen less than ``LATE_S`` before contact (occluded until then) |
| ``track_loss`` | touched a participant seen earlier but not in line of sight at contact, or back in sight for less than ``LATE_S`` |
| ``head_on`` | touched a participant moving against the robot (relative heading >= ``HEAD_ON_DEG``) |
| ``participant_other`` | any other contact with a participant (crossing, from behind, robot or participant at rest) |
| ``box_corner`` / ``box_face`` | touched a box or polygon prop at a vertex / along an edge |
| ``round_prop`` / ``wall`` | touched a disc prop / a wall |
| ``deadlock`` | timeout with blockage (stall, or a participant held up) over at least ``DEADLOCK_SHARE`` of the episode |
| ``timeout_moving`` | any other timeout |
"""

from __future__ import annotations

import argparse
import gzip
import json
import sys
from collections import Counter, defaultdict
from pathlib import Path
from typing import Any, Iterable

REVERSAL_RECENT_S = 2.0  # [s] the 1.6 s planning horizon plus the 0.3 s turn, rounded up
SLOT_WINDOW_S = 2.0  # [s] a participant left out this recently was dropped while the plan committed
LATE_S = 1.0  # [s] seen for less than this before contact: too late to brake from 1 m/s at 1.5 m/s^2
HEAD_ON_DEG = 135.0  # [deg] relative heading at contact from which an encounter is head-on
DEADLOCK_SHARE = 0.5  # blockage over at least this share of the episode's duration

# Participant slots of each planner (docs/metrics.md, dropped_agents); None: every tracked participant.
SLOTS: dict[str, int | None] = {
    "jppd": 12, "jppd_uni": 12, "jppd_fixedrep": 12, "jppd_noguide": 12, "blade_separate": 12,
    "mpc_cv": 6, "sicnav": 4,
    "orca": None, "straight": None, "dwa": None, "vo": None,
}
CAUSES = ("reversal", "outside_slots", "late_detection", "track_loss", "head_on", "participant_other",
          "box_corner", "box_face", "round_prop", "wall", "deadlock", "timeout_moving")


def slots_of(method: str) -> int | None:
    """The participant slots of ``method``'s planner (``planner+filter``: the planner's)."""
    return SLOTS.get(method.split("+", 1)[0])


def classify(record: dict[str, Any]) -> str | None:
    """The dominant cause of one episode record's failure (one of ``CAUSES``), None for a success.

    Raises:
        KeyError / TypeError: a record without the fields the rules read (``read_records`` checks).
    """
    if record["success"]:
        return None
    ctx = record["failure_context"]
    if record["timeout"] and not record["collision"]:
        duration = float(record["duration_s"] or 0.0)
        return "deadlock" if duration > 0 and record["blockage_s"] >= DEADLOCK_SHARE * duration else "timeout_moving"
    static = ctx["static"]
    if static is not None:
        if static["shape"] in ("box", "polygon"):
            return "box_corner" if static["corner"] else "box_face"
        return "round_prop" if static["shape"] == "disc" else "wall"
    if ctx["participant"] is None:  # a collision the loop did not attribute
        return "participant_other"
    if ctx["reversal_s"] is not None and ctx["reversal_s"] <= REVERSAL_RECENT_S:
        return "reversal"
    slots = slots_of(str(record.get("method") or record.get("planner") or ""))
    window = int(SLOT_WINDOW_S / 0.5) + 1  # ranks are sampled every 0.5 s from contact
    ranks = [r for r in (ctx["clearance_rank"] or [])[:window] if r is not None]
    if slots is not None and any(r > slots for r in ranks):
        return "outside_slots"
    first, seen = ctx["first_visible_s"], ctx["visible_s"]
    if first is None or first < LATE_S:
        return "late_detection"
    if ctx["lost_s"] is not None or (seen is not None and seen < LATE_S):
        return "track_loss"
    heading = ctx["relative_heading_deg"]
    if heading is not None and heading >= HEAD_ON_DEG:
        return "head_on"
    return "participant_other"


def _lines(path: Path) -> Iterable[tuple[int, str]]:
    opener = gzip.open if path.suffix == ".gz" else open
    with opener(path, "rt", encoding="utf-8") as f:
        yield from enumerate(f, 1)


def read_records(source: str) -> tuple[list[dict[str, Any]], list[str]]:
    """(records, problems) of a run folder, an ``episodes.jsonl`` or an ``episodes.jsonl.gz``."""
    path = Path(source)
    if path.is_dir():
        found = [p for p in (path / "episodes.jsonl", path / "episodes.jsonl.gz") if p.is_file()]
        if not found:
            return [], [f"{source}: found no episodes.jsonl or episodes.jsonl.gz; expected a jppd bench run folder"]
        path = found[0]
    if not path.is_file():
        return [], [f"{source}: found no such file; expected a run folder or an episodes.jsonl(.gz)"]
    records, problems = [], []
    try:
        for n, line in _lines(path):
            if not line.strip():
                continue
            try:
                rec = json.loads(line)
            except json.JSONDecodeError as e:
                problems.append(f"{path}:{n}: found invalid JSON ({e.msg}); expected one record per line")
                continue
            missing = [k for k in ("method", "family", "success", "collision", "timeout", "duration_s",
                                   "blockage_s") if not isinstance(rec, dict) or k not in rec]
            if missing:
                problems.append(f"{path}:{n}: found a record without {', '.join(missing)}; expected a jppd bench record")
                continue
            if not rec["success"] and not isinstance(rec.get("failure_context"), dict):
                problems.append(f"{path}:{n}: found a failed episode without failure_context (recorded before it "
                                f"existed?); expected records of jppd bench at or after this script's commit")
                continue
            records.append(rec)
    except (OSError, UnicodeDecodeError, EOFError, gzip.BadGzipFile) as e:
        problems.append(f"{path}: found an unreadable file ({e}); expected UTF-8 JSON lines")
    if not records and not problems:
        problems.append(f"{path}: found no records; expected at least one episode")
    return records, problems


def tabulate(records: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """One row per (mode, method) in first-seen order: episodes, failures, causes, dominant cause."""
    rows: dict[tuple[str, str], dict[str, Any]] = {}
    causes: dict[tuple[str, str], Counter] = defaultdict(Counter)
    for rec in records:
        key = (str(rec["family"]), str(rec["method"]))
        row = rows.setdefault(key, {"mode": key[0], "method": key[1], "episodes": 0, "failures": 0,
                                    "collisions": 0, "timeouts": 0})
        row["episodes"] += 1
        cause = classify(rec)
        if cause is not None:
            row["failures"] += 1
            row["collisions" if rec["collision"] else "timeouts"] += 1
            causes[key][cause] += 1
    for key, row in rows.items():
        c = causes[key]
        row["causes"] = {k: c[k] for k in CAUSES if c[k]}
        # ties go to the cause listed first in CAUSES (the failure-mode causes before the generic ones)
        row["dominant"] = max(row["causes"], key=lambda k: (row["causes"][k], -CAUSES.index(k))) if c else None
    return list(rows.values())


def markdown(rows: list[dict[str, Any]]) -> str:
    """The table as markdown."""
    out = ["| mode | method | episodes | failures (collision / timeout) | failures by cause | dominant cause |",
           "|---|---|---:|---:|---|---|"]
    for r in rows:
        by = ", ".join(f"{k} {v}" for k, v in r["causes"].items()) or "-"
        # zero failures: the 95 % upper bound 3/N (EVALUATION.md), capped at 100 % for tiny N
        zero = f" (95 % upper bound {min(100.0, 300 / r['episodes']):.0f} %)" if r["failures"] == 0 else ""
        out.append(f"| {r['mode']} | {r['method']} | {r['episodes']} | {r['failures']} ({r['collisions']} / "
                   f"{r['timeouts']}){zero} | {by} | {r['dominant'] or '-'} |")
    return "\n".join(out)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("source", help="a jppd bench run folder, its episodes.jsonl, or a committed episodes.jsonl.gz")
    ap.add_argument("--json", help="also write the rows as JSON to this file")
    args = ap.parse_args(argv)
    records, problems = read_records(args.source)
    if problems:
        for p in problems[:20]:
            print(p, file=sys.stderr)
        if len(problems) > 20:
            print(f"... and {len(problems) - 20} more problems", file=sys.stderr)
        return 2
    rows = tabulate(records)
    print(markdown(rows))
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=1, sort_keys=True) + "\n", encoding="utf-8")
    return 0


if __name__ == "__main__":
    sys.exit(main())
