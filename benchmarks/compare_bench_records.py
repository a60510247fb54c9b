"""Paired old-vs-new comparison of two ``jppd bench`` output folders run on the same seeds.

Pairs the episode records by (method, family, seed, episode), reports how many paired records
are identical in every field but ``simulator`` (the simulator fingerprint), and per method and
family the success and collision shares (Wilson 95 % intervals), near misses per episode and the
median minimum clearance of each side, with the wall time per episode from ``timings.jsonl``.

    python benchmarks/compare_bench_records.py OLD_OUT NEW_OUT [--markdown]
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
from pathlib import Path


def load(path: Path) -> dict[tuple, dict]:
    out = {}
    if not path.exists():
        return out
    for line in path.read_text().splitlines():
        try:
            r = json.loads(line)
        except ValueError:
            continue  # a torn last line of an interrupted run
        out[(r["method"], r["family"], int(r["seed"]), int(r["episode"]))] = r
    return out


def wilson(k: int, n: int, z: float = 1.959964) -> tuple[float, float]:
    if n == 0:
        return (math.nan, math.nan)
    p = k / n
    d = 1 + z * z / n
    c = (p + z * z / (2 * n)) / d
    h = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / d
    return (max(0.0, c - h), min(1.0, c + h))


def share(rows: list[dict], key: str) -> str:
    k, n = sum(bool(r[key]) for r in rows), len(rows)
    lo, hi = wilson(k, n)
    return f"{100 * k / n:.1f} % [{100 * lo:.1f}, {100 * hi:.1f}]" if n else "n/a"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("old", type=Path)
    ap.add_argument("new", type=Path)
    args = ap.parse_args()
    old, new = load(args.old / "episodes.jsonl"), load(args.new / "episodes.jsonl")
    t_old = load(args.old / "timings.jsonl")
    t_new = load(args.new / "timings.jsonl")
    keys = sorted(set(old) & set(new))
    same = [k for k in keys if {f: v for f, v in old[k].items() if f != "simulator"}
            == {f: v for f, v in new[k].items() if f != "simulator"}]
    sims = sorted({r.get("simulator", "(none)") for r in old.values()}), sorted({r.get("simulator", "(none)") for r in new.values()})
    print(f"old: {len(old)} records (simulator {', '.join(sims[0])}); new: {len(new)} records (simulator {', '.join(sims[1])})")
    print(f"paired: {len(keys)}; identical in every field but 'simulator': {len(same)} of {len(keys)}")
    for k in keys:
        if k not in same:
            diff = sorted(f for f in set(old[k]) | set(new[k]) if f != "simulator" and old[k].get(f) != new[k].get(f))
            print(f"  differs: {k}: {', '.join(diff)}")
    print()
    print("| method | family | n | side | success | collision | near misses / episode | median min clearance [m] | wall s / episode |")
    print("|---|---|---|---|---|---|---|---|---|")
    for m, f in sorted({(k[0], k[1]) for k in keys}):
        ks = [k for k in keys if k[:2] == (m, f)]
        for side, recs, tim in (("old", old, t_old), ("new", new, t_new)):
            rows = [recs[k] for k in ks]
            nm = statistics.mean(r["near_misses"] for r in rows)
            mc = statistics.median(r["min_clearance_m"] for r in rows if r["min_clearance_m"] is not None)
            walls = [tim[k]["wall_s"] for k in ks if k in tim]
            wall = f"{statistics.mean(walls):.2f}" if walls else "n/a"
            print(f"| {m} | {f} | {len(ks)} | {side} | {share(rows, 'success')} | {share(rows, 'collision')} | "
                  f"{nm:.2f} | {mc:.3f} | {wall} |")


if __name__ == "__main__":
    main()
