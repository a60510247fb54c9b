"""Closed-loop comparison of one planner's parameter variants, paired on tuning seeds (resumable).

Each variant is the planner with some parameters changed (``--variant name='{"key": value}'``);
the variant ``default`` (no change) is always run and is the reference. Every variant plays the
same episodes: ``--episodes`` per shared-space family (blind_corner, plaza_crossing,
corridor_bottleneck), suite seed ``--suite-seed`` (default 10: episode seeds 2000 and up, never
evaluation seeds), the scenarios' own stack otherwise. One JSON line per episode is appended to
``--out`` as soon as it ends, so a rerun resumes. ``--report`` prints the table of a finished (or
partial) file: outcome rates, near misses, minimum clearance, hard brakes, minADE, and per variant the
paired differences against ``default`` (exact McNemar p for success and collision, percentile
bootstrap 95 % intervals of the mean difference for the rest, over the episodes all variants
have played). ``--workers N`` plays N episodes at a time (the records are the same as with one).

    python benchmarks/planner_variants.py --planner jppd --episodes 10 \\
        --variant guide_rows_all='{"guide_rows": "all"}' --variant risk_over_own='{"risk_over": "own"}' \\
        --out /tmp/jppd_runs/jppd_variants.jsonl
    python benchmarks/planner_variants.py --out /tmp/jppd_runs/jppd_variants.jsonl --report
    python benchmarks/planner_variants.py --planner jppd --episodes 10 --workers 2 \\
        --variant agent_time='{"checkpoint": "jppd_agent_time.pt"}' \\
        --variant agent_short='{"checkpoint": "jppd_agent_short.pt"}' --out /tmp/jppd_runs/jppd_layouts.jsonl
"""

from __future__ import annotations

import argparse
import collections
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np

REPO = Path(__file__).resolve().parents[1]
FAMILIES = ("blind_corner", "plaza_crossing", "corridor_bottleneck")
MIN_SUITE_SEED = 5  # episode seeds 200 s + e: suite seed 5 starts at 1000 (EVALUATION.md)


def _variants(specs: list[str]) -> tuple[dict[str, dict[str, Any]], list[str]]:
    """The variants (``default`` first) and one line per malformed ``--variant``."""
    out: dict[str, dict[str, Any]] = {"default": {}}
    problems = []
    for spec in specs:
        name, sep, text = spec.partition("=")
        try:
            params = json.loads(text) if sep else None
        except json.JSONDecodeError:
            params = None
        if not name or name in out or not isinstance(params, dict):
            problems.append(f"--variant {spec!r}: expected NAME='{{\"key\": value}}' (a JSON object), "
                            "NAME new and not default")
            continue
        out[name] = params
    return out, problems


def _stack(sc: Any, registry: Any, planner: str, params: dict[str, Any]) -> Any:
    """The scenario's stack with ``planner`` (and ``params``) as its planner."""
    from jppd_core.config import ComponentSpec
    from jppd_core.loop import build_stack

    return build_stack(sc, registry, overrides={"planner": ComponentSpec(type=planner, params=params)})


def _unbuildable(planner: str, variants: dict[str, dict[str, Any]]) -> list[str]:
    """One line per variant whose parameters the planner refuses (checked before anything runs)."""
    from jppd_core.errors import UserError
    from jppd_core.registry import Registry
    from jppd_core.scenario_loading import load_scenario

    registry = Registry.load()
    sc = load_scenario(REPO / "scenarios" / f"{FAMILIES[0]}.yaml")
    problems = []
    for name, params in variants.items():
        try:
            _stack(sc, registry, planner, params)
        except UserError as exc:
            problems.append(f"{'--planner ' + planner if name == 'default' else '--variant ' + name}: {exc}")
            if name == "default":
                break
    return problems


def _play(job: tuple[str, dict[str, Any], str, int, int, str]) -> dict[str, Any]:
    """One episode of one variant: the JSON record (run in a worker process)."""
    from jppd_core.loop import ClosedLoop
    from jppd_core.registry import Registry
    from jppd_core.runner import episode_record
    from jppd_core.scenario_loading import load_scenario
    from jppd_core.streams import episode_seed

    name, params, family, e, suite_seed, planner = job
    sc = load_scenario(REPO / "scenarios" / f"{family}.yaml")
    history = ClosedLoop(sc, _stack(sc, Registry.load(), planner, params)).run(episode_seed(suite_seed, e, sc.seeds.episode_stride))
    return {**episode_record(history, sc, suite_seed, e), "variant": name, "params": params}


def run(planner: str, variants: dict[str, dict[str, Any]], episodes: int, suite_seed: int, out: Path,
        workers: int = 1) -> None:
    """Play the missing episodes, episode index first (so a partial file is still paired)."""
    done = {(r["variant"], r["family"], r["episode"]) for r in _records(out)}
    jobs = [(name, params, family, e, suite_seed, planner)
            for e in range(episodes) for family in FAMILIES for name, params in variants.items()
            if (name, family, e) not in done]
    if workers > 1:
        import multiprocessing

        pool = multiprocessing.get_context("spawn").Pool(workers)
        records = pool.imap_unordered(_play, jobs)
    else:
        pool, records = None, map(_play, jobs)
    try:
        for record in records:  # only this process writes, one whole line per episode
            with out.open("a") as f:
                f.write(json.dumps(record) + "\n")
            print(f"{record['variant']} {record['family']} episode {record['episode']}: "
                  f"{'success' if record['success'] else 'collision' if record['collision'] else 'timeout'}",
                  flush=True)
    finally:
        if pool is not None:
            pool.terminate()


def _records(path: Path) -> list[dict[str, Any]]:
    if not path.exists():
        return []
    rows = []
    for line in path.read_text().splitlines():
        try:
            rows.append(json.loads(line))
        except json.JSONDecodeError:  # a line torn by an interrupted run
            continue
    return rows


def _nanmean(xs: list[Any]) -> float:
    x = np.array([np.nan if v is None else v for v in xs], dtype=float)
    return float(np.nanmean(x)) if np.isfinite(x).any() else float("nan")


def _bootstrap(d: np.ndarray, rng: np.random.Generator, n: int = 4000) -> tuple[float, float]:
    means = rng.choice(d, (n, len(d))).mean(axis=1)
    return float(np.percentile(means, 2.5)), float(np.percentile(means, 97.5))


def report(path: Path) -> None:
    from scipy.stats import binomtest

    by: dict[str, dict[tuple, dict]] = collections.defaultdict(dict)
    for r in _records(path):
        by[r["variant"]][(r["family"], r["episode"])] = r
    if "default" not in by:
        print(f"{path}: no episodes of the variant default", file=sys.stderr)
        raise SystemExit(2)
    keys = sorted(set.intersection(*(set(v) for v in by.values())))
    print(f"{path}: {len(keys)} episodes played by every variant "
          f"({dict(collections.Counter(k[0] for k in keys))})\n")
    print("| variant | success | collision | timeout | near misses /ep | min clearance m | hard brakes /ep "
          "| minADE m |")
    print("|---|---|---|---|---|---|---|---|")
    for v, rows in by.items():
        rs = [rows[k] for k in keys]
        print(f"| {v} | {np.mean([r['success'] for r in rs]):.2f} | {np.mean([r['collision'] for r in rs]):.2f} "
              f"| {np.mean([r['timeout'] for r in rs]):.2f} | {np.mean([r['near_misses'] for r in rs]):.2f} "
              f"| {np.mean([r['min_clearance_m'] for r in rs]):.3f} | {np.mean([r['hard_brakes'] for r in rs]):.2f} "
              f"| {_nanmean([r.get('pred_min_ade_m') for r in rs]):.3f} |")
    rng = np.random.default_rng(0)
    print("\nPaired against default (variant minus default):\n")
    for v in by:
        if v == "default":
            continue
        parts = []
        for f in ("success", "collision"):
            gained = sum(bool(by[v][k][f]) and not bool(by["default"][k][f]) for k in keys)
            lost = sum(not bool(by[v][k][f]) and bool(by["default"][k][f]) for k in keys)
            p = binomtest(gained, gained + lost).pvalue if gained + lost else 1.0
            parts.append(f"{f} +{gained} / -{lost} (McNemar p = {p:.2f})")
        for f in ("near_misses", "min_clearance_m", "hard_brakes"):
            d = np.array([by[v][k][f] - by["default"][k][f] for k in keys], dtype=float)
            lo, hi = _bootstrap(d, rng)
            parts.append(f"{f} {d.mean():+.3f} [{lo:+.3f}, {hi:+.3f}]")
        print(f"- {v}: " + "; ".join(parts))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--planner", default="jppd")
    ap.add_argument("--variant", action="append", default=[], help="NAME='{json planner params}' (repeatable)")
    ap.add_argument("--episodes", type=int, default=10, help="per family")
    ap.add_argument("--suite-seed", type=int, default=10)
    ap.add_argument("--out", type=Path, required=True, help="JSON lines, appended (resumable)")
    ap.add_argument("--workers", type=int, default=1, help="parallel episodes (processes)")
    ap.add_argument("--report", action="store_true", help="only print the table of --out")
    args = ap.parse_args()
    if args.report:
        report(args.out)
        return 0
    if args.suite_seed < MIN_SUITE_SEED:
        print(f"--suite-seed: {args.suite_seed} gives evaluation episode seeds (0-999); use {MIN_SUITE_SEED} or more",
              file=sys.stderr)
        return 2
    variants, problems = _variants(args.variant)
    if not problems:
        problems = _unbuildable(args.planner, variants)
    for line in problems[:5]:
        print(line, file=sys.stderr)
    if len(problems) > 5:
        print(f"and {len(problems) - 5} more", file=sys.stderr)
    if problems:
        return 2
    run(args.planner, variants, args.episodes, args.suite_seed, args.out, max(1, args.workers))
    report(args.out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
