"""The teacher's table in docs/results/jppd.md from committed expert-eval records.

    python benchmarks/teacher_table.py docs/results/records/teacher_v1/episodes.jsonl.gz

Reads the per-episode records that ``jppd data expert-eval --records FILE`` appends (plain or
gzipped JSONL) and prints one markdown row per family and planner: success, collisions, robot at
fault, timeouts, near misses and hard brakes per 100 episodes, mean time to goal, wall time per
simulated second and the teacher's cost per deliberation.

    python benchmarks/teacher_table.py NEW.jsonl.gz --paired OLD.jsonl.gz

``--paired`` adds, per family, the success of the episodes both files played on the same seeds
(one planner each): NEW's gains and losses against OLD and the exact McNemar p.
"""

from __future__ import annotations

import argparse
import gzip
import json
import sys
from pathlib import Path


def read_records(path: Path) -> list[dict]:
    """Episode records of a JSONL or JSONL.gz file, in file order."""
    data = gzip.decompress(path.read_bytes()) if path.suffix == ".gz" else path.read_bytes()
    return [json.loads(line) for line in data.decode().splitlines() if line.strip()]


def table(records: list[dict]) -> str:
    from jppd_joint.datagen.evaluate import _row

    keys = list(dict.fromkeys((r["family"], r["planner"]) for r in records))
    head = ("| family | planner | episodes | success | collision | at fault | timeout | near misses /100 | "
            "hard brakes /100 | time to goal [s] | wall / sim s | ms per deliberation |")
    lines = [head, "|" + "---|" * 12]
    for family, planner in keys:
        row = _row(family, planner, [r for r in records if r["family"] == family and r["planner"] == planner])
        delib = f"{row['ms_per_deliberation']:.0f}" if "ms_per_deliberation" in row else "-"
        lines.append(f"| {family} | {planner} | {row['episodes']} | {100 * row['success']:.0f} % | "
                     f"{100 * row['collision']:.0f} % | {row['robot_at_fault']} | {100 * row['timeout']:.0f} % | "
                     f"{row['near_misses_per_100']:.0f} | {row['hard_brakes_per_100']:.0f} | "
                     f"{row['mean_time_s']:.1f} | {row['wall_per_sim_s']:.2f} | {delib} |")
    return "\n".join(lines)


def paired(new: list[dict], old: list[dict]) -> str:
    """Per family: success on the seeds both record sets hold (one planner in each)."""
    from jppd_core.stats import mcnemar_exact, paired_table

    lines = ["| family | pairs | success new / old | new only | old only | McNemar p |", "|---|---|---|---|---|---|"]
    for family in dict.fromkeys(r["family"] for r in new):
        a = {r["seed"]: r["outcome"] == "success" for r in new if r["family"] == family}
        b = {r["seed"]: r["outcome"] == "success" for r in old if r["family"] == family}
        seeds = sorted(a.keys() & b.keys())
        if not seeds:
            continue
        both, gain, loss, _ = paired_table([a[s] for s in seeds], [b[s] for s in seeds])
        lines.append(f"| {family} | {len(seeds)} | {both + gain} / {both + loss} | {gain} | {loss} | "
                     f"{mcnemar_exact(gain, loss):.3f} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("records", type=Path, help="expert-eval records (JSONL or JSONL.gz)")
    parser.add_argument("--paired", type=Path, help="records of another planner on the same seeds")
    args = parser.parse_args(argv)
    missing = [f"{p}: no such file" for p in (args.records, args.paired) if p is not None and not p.is_file()]
    if missing:
        print("\n".join(missing), file=sys.stderr)
        return 2
    records = read_records(args.records)
    print(table(records))
    if args.paired is not None:
        print()
        print(paired(records, read_records(args.paired)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
