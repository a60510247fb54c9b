"""Closed-loop tuning of one planner parameter on tuning seeds (>= 1000): a thin wrapper over
``jppd bench scenarios/suites/tuning.yaml``.

Usage:
    python benchmarks/tune_planner.py OUT KEY VALUES SEED [SEED ...]
        e.g. python benchmarks/tune_planner.py /tmp/jppd_runs/tune_wc w_consistency 0.0,1.0 1000 1001

VALUES are comma-separated JSON values; environment: PLANNER (default jppd), EXTRA (JSON of
further fixed params, e.g. '{"method": "midpoint"}'; as before, EXTRA wins over KEY), SUITE (default
scenarios/suites/tuning.yaml; its families replace the three below). SEED are
episode seeds, whole suite seeds' worth: ``200 s + 0 .. 200 s + E-1`` (1000 1001 ... 1005 is suite
seed 5 with 6 episodes). Every value is a bench variant ``KEY_VALUE`` (the first the reference)
playing one episode per (seed, family) of corridor_bottleneck, blind_corner and plaza_crossing
(the scenarios' own tracker and filter). OUT is the bench's folder: resumable, paired, and its
``summary.md`` (printed at the end) gives each value's paired differences against the first.
Output of this script from before it ran on the bench (a JSON-lines file OUT) is refused.
"""

from __future__ import annotations

import json
import os
import re
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "benchmarks"))
STRIDE = 200  # episode seed = 200 s + e in the tuning suite's scenarios


def seeds_of(episode_seeds: list[int]) -> tuple[list[int], int] | str:
    """Episode seeds as (suite seeds, episodes per seed), or the problem in one line."""
    if min(episode_seeds) < 1000:
        return "seeds: tune on episode seeds >= 1000 (0-999 are evaluation seeds)"
    by: dict[int, set[int]] = {}
    for s in episode_seeds:
        by.setdefault(s // STRIDE, set()).add(s % STRIDE)
    episodes = {len(e) for e in by.values()}
    if len(episodes) != 1 or any(e != set(range(len(e))) for e in by.values()):
        return (f"seeds: found {' '.join(map(str, episode_seeds))}; expected the episode seeds {STRIDE} s + 0 .. "
                f"{STRIDE} s + E-1 of whole suite seeds s (e.g. 1000 1001 1002: suite seed 5, 3 episodes)")
    return sorted(by), episodes.pop()


def variant_items(planner: str, key: str, values: list, extra: dict) -> list[str]:
    """One bench ``--variant`` per value, named ``KEY_VALUE`` (lowercase, [a-z0-9_.-])."""
    items, names = [], set()
    for v in values:
        name = re.sub(r"[^a-z0-9_.-]", "_", f"{key}_{json.dumps(v)}".lower())[:60]
        while name in names:
            name += "_"
        names.add(name)
        items.append(f"{name}={json.dumps({'planner': planner, 'params': {key: v, **extra}})}")
    return items


def main(argv: list[str] | None = None) -> int:
    import planner_variants

    os.environ.setdefault("OMP_NUM_THREADS", "1")
    argv = sys.argv[1:] if argv is None else argv
    if len(argv) < 4:
        print(__doc__)
        return 2
    out, key = Path(argv[0]), argv[1]
    try:
        values = [json.loads(v) for v in argv[2].split(",")]
        extra = json.loads(os.environ.get("EXTRA", "{}"))
        episode_seeds = [int(s) for s in argv[3:]]
    except ValueError as exc:
        print(f"arguments: {exc}; expected OUT KEY VALUES SEED [SEED ...] (VALUES and EXTRA JSON)", file=sys.stderr)
        return 2
    if out.is_file():
        print(f"OUT: found the file {out} (this script's output before it ran on jppd bench); expected a folder",
              file=sys.stderr)
        return 2
    seeds = seeds_of(episode_seeds)
    if isinstance(seeds, str):
        print(seeds, file=sys.stderr)
        return 2
    items = variant_items(os.environ.get("PLANNER", "jppd"), key, values, extra)
    argv = planner_variants.bench_argv(items, seeds[0], seeds[1], out, reference=items[0].partition("=")[0],
                                       suite=Path(os.environ.get("SUITE", planner_variants.SUITE)))
    return planner_variants.bench(argv, out)


if __name__ == "__main__":
    raise SystemExit(main())
