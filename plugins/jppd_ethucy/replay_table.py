"""The closed-loop replay table from ``replay_eval`` rows (issue 7, item 4).

``python -m jppd_ethucy.replay_table ROWS.jsonl [MORE.jsonl ...] [--reference jppd@zero_shot]``
prints one markdown row per planner over the episodes every planner ran (paired by scene and
start time) and without a ``start_occupied`` start (a recorded person where the robot appears:
every planner "collides" at once). Success and collision carry 95 % Wilson intervals; the paired
columns compare each planner with ``--reference`` on the same episodes (Newcombe interval of the
difference in success rate, exact McNemar p). Participant-side metrics need a counterfactual twin,
which a recording cannot have: induced deviation is n/a.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from jppd_core.stats import mcnemar_exact, newcombe_paired_interval, paired_table, wilson_interval

Key = tuple[str, float]


def load_rows(paths: Sequence[Path]) -> dict[str, dict[Key, dict]]:
    """{planner: {(scene, start time): row}}; a later duplicate of an episode replaces an earlier one."""
    out: dict[str, dict[Key, dict]] = {}
    for path in paths:
        for line in Path(path).read_text().splitlines():
            if line.strip():
                r = json.loads(line)
                out.setdefault(r["planner"], {})[(r.get("scene") or "students003", float(r["start_time"]))] = r
    return out


def common_episodes(rows: dict[str, dict[Key, dict]]) -> list[Key]:
    """Episodes every planner ran, without occupied starts, sorted."""
    keys = set.intersection(*(set(v) for v in rows.values())) if rows else set()
    return sorted(k for k in keys if not any(rows[p][k]["start_occupied"] for p in rows))


def _pct(k: int, n: int) -> str:
    lo, hi = wilson_interval(k, n)
    return f"{k}/{n} ({100 * k / n:.0f} %, {100 * lo:.0f}-{100 * hi:.0f})" if n else "n/a"


def _mean(values: list[float], fmt: str = "{:.2f}") -> str:
    v = [x for x in values if x is not None and not math.isnan(x)]
    return fmt.format(float(np.mean(v))) if v else "n/a"


def table(rows: dict[str, dict[Key, dict]], reference: str | None) -> list[str]:
    """Markdown lines of the replay table (header included)."""
    keys = common_episodes(rows)
    n = len(keys)
    header = ("| planner | episodes | success (95 % CI) | collisions (at fault / not) | timeouts | "
              "time to goal [s] (successes) | min clearance [m] (median) | near misses / episode | "
              "closed-loop minADE / mean ADE [m] | induced deviation | success vs reference (paired diff, 95 % CI; McNemar p) |")
    lines = [header, "|---|---|---|---|---|---|---|---|---|---|---|"]
    ref = [rows[reference][k]["success"] for k in keys] if reference in rows else None
    for planner in sorted(rows):
        rs = [rows[planner][k] for k in keys]
        ok = [bool(r["success"]) for r in rs]
        col = [r for r in rs if r["collision"]]
        fault = sum(bool(r["robot_at_fault"]) for r in col)
        timeouts = sum(not r["success"] and not r["collision"] for r in rs)
        paired = "-"
        if ref is not None and planner != reference and n:
            a, b, c, d = paired_table(ok, ref)
            lo, hi = newcombe_paired_interval(a, b, c, d)
            paired = f"{100 * (b - c) / n:+.0f} pp ({100 * lo:+.0f} to {100 * hi:+.0f}); p = {mcnemar_exact(b, c):.2f}"
        ade = f"{_mean([r['pred_min_ade_m'] for r in rs], '{:.3f}')} / {_mean([r['pred_mean_ade_m'] for r in rs], '{:.3f}')}"
        clear = f"{float(np.median([r['min_clearance_m'] for r in rs])):.2f}" if rs else "n/a"
        lines.append(f"| {planner} | {n} | {_pct(sum(ok), n)} | {len(col)} ({fault} / {len(col) - fault}) | {timeouts} | "
                     f"{_mean([r['time_to_goal_s'] for r in rs if r['success']], '{:.1f}')} | {clear} | "
                     f"{_mean([r['near_misses'] for r in rs])} | {ade} | n/a | {paired} |")
    return lines


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m jppd_ethucy.replay_table")
    p.add_argument("rows", nargs="+", type=Path, help="replay_eval --out files")
    p.add_argument("--reference", default="jppd@zero_shot", help="planner the paired column compares with")
    args = p.parse_args(argv)
    missing = [str(f) for f in args.rows if not f.is_file()]
    if missing:
        print("\n".join(f"{m}: no such file (replay_eval --out)" for m in missing), file=sys.stderr)
        return 2
    rows = load_rows(args.rows)
    keys = common_episodes(rows)
    print(f"{len(keys)} paired episodes ({', '.join(sorted({k[0] for k in keys}))}); "
          f"left out for an occupied start: {sorted({k for v in rows.values() for k, r in v.items() if r['start_occupied']})}")
    print("\n".join(table(rows, args.reference)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
