"""A planner's parameter variants in closed loop, paired on tuning seeds: a thin wrapper over
``jppd bench scenarios/suites/tuning.yaml``.

Each variant is the planner with some parameters changed (``--variant name='{"key": value}'``);
the variant ``default`` (no change) is always run and is the reference. Every variant plays the
same episodes: ``--episodes`` per shared-space family, suite seed ``--suite-seed`` (default 10:
episode seeds 2000 and up; below 5 is refused, those are evaluation seeds). ``--out`` is the
bench's output folder: resumable, paired, one shared counterfactual twin per episode, and its
``summary.md`` (printed at the end) has per family and pooled the outcome table and each variant's
paired differences against ``default`` (McNemar p, Newcombe and bootstrap 95 % intervals).
``--report`` re-summarises a folder (finished or not) from the variants its records carry.
``--suite`` runs another suite (the bench's ``--tuning`` still refuses evaluation seeds).

    python benchmarks/planner_variants.py --planner jppd --episodes 10 \\
        --variant guide_rows_all='{"guide_rows": "all"}' --variant risk_over_own='{"risk_over": "own"}' \\
        --out /tmp/jppd_runs/jppd_variants
    python benchmarks/planner_variants.py --out /tmp/jppd_runs/jppd_variants --report

The first command is ``jppd bench scenarios/suites/tuning.yaml --seeds 10, --episodes 10
--reference default --variant default='{"planner": "jppd"}' --variant
guide_rows_all='{"planner": "jppd", "params": {"guide_rows": "all"}}' ... --out DIR`` (printed before
it runs). Files written by this script before it ran on the bench (one JSON line per episode,
``--out FILE.jsonl``) are refused: rerun the command with a folder.
"""

from __future__ import annotations

import argparse
import json
import os
import shlex
import sys
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[1]
SUITE = REPO / "scenarios" / "suites" / "tuning.yaml"
MIN_SUITE_SEED = 5  # episode seeds 200 s + e: suite seed 5 starts at 1000 (EVALUATION.md)


def variant_args(planner: str, specs: list[str]) -> tuple[list[str], list[str]]:
    """``--variant NAME='{params}'`` items as the bench's ``--variant`` items (``default`` first),
    and one line per malformed one."""
    out = [f"default={json.dumps({'planner': planner})}"]
    seen, problems = {"default"}, []
    for spec in specs:
        name, sep, text = spec.partition("=")
        try:
            params = json.loads(text) if sep else None
        except json.JSONDecodeError:
            params = None
        if not name or name in seen or not isinstance(params, dict):
            problems.append(f"--variant {spec!r}: expected NAME='{{\"key\": value}}' (a JSON object), "
                            "NAME new and not default")
            continue
        seen.add(name)
        out.append(f"{name}={json.dumps({'planner': planner, 'params': params})}")
    return out, problems


def bench_argv(variants: list[str], seeds: list[int], episodes: int, out: Path, workers: int = 1,
               summarize_only: bool = False, reference: str = "default", suite: Path = SUITE) -> list[str]:
    """The ``jppd`` arguments of the run (or, with ``summarize_only``, of its report); ``--tuning``
    makes the bench itself refuse evaluation seeds."""
    argv = ["bench", str(suite), "--tuning", "--seeds", ",".join(map(str, seeds)) + ",", "--episodes",
            str(episodes), "--reference", reference, "--out", str(out), "--workers", str(workers),
            "--methods", ",".join(v.partition("=")[0] for v in variants)]  # these alone, not the suite's
    for v in variants:
        argv += ["--variant", v]
    return argv + (["--summarize-only"] if summarize_only else [])


def recorded(out: Path) -> tuple[list[str], list[int], int]:
    """The variants (as ``--variant`` items, ``default`` first, then in the order run: the file is
    sorted by method within each family), seeds and episodes per seed of the records in ``out``
    (what ``--report`` summarises)."""
    from jppd_core.bench import read_jsonl

    rows = read_jsonl(out / "episodes.jsonl")
    specs: dict[str, Any] = {}
    for r in rows:
        if "variant" in r:
            specs.setdefault(r["method"], r["variant"])
    order = ["default", *(m for m in specs if m != "default")]
    variants = [f"{m}={json.dumps(specs[m])}" for m in order if m in specs]
    return variants, sorted({int(r["seed"]) for r in rows}), 1 + max((int(r["episode"]) for r in rows), default=0)


def bench(argv: list[str], out: Path) -> int:
    """Run ``jppd`` with ``argv`` (printed first) and print the ``summary.md`` it wrote."""
    from jppd_core.cli import main as jppd

    print("jppd " + " ".join(shlex.quote(a) for a in argv), file=sys.stderr, flush=True)
    rc = jppd(argv)
    if rc == 0 and (out / "summary.md").is_file():
        print((out / "summary.md").read_text())
    return rc


def main(argv: list[str] | None = None) -> int:
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--planner", default="jppd")
    ap.add_argument("--variant", action="append", default=[], help="NAME='{json planner params}' (repeatable)")
    ap.add_argument("--episodes", type=int, default=10, help="per family")
    ap.add_argument("--suite-seed", type=int, default=10)
    ap.add_argument("--out", type=Path, required=True, help="the bench's output folder (resumable)")
    ap.add_argument("--workers", type=int, default=1, help="parallel episodes (processes)")
    ap.add_argument("--report", action="store_true", help="only summarise the episodes in --out")
    ap.add_argument("--suite", type=Path, default=SUITE, help="the suite (default scenarios/suites/tuning.yaml)")
    args = ap.parse_args(argv)
    if args.out.is_file():
        print(f"--out: found the file {args.out} (this script's output before it ran on jppd bench); "
              f"expected a folder", file=sys.stderr)
        return 2
    if args.report:
        variants, seeds, episodes = recorded(args.out)
        if not variants or not variants[0].startswith("default="):
            print(f"--report: found no episodes of the variant default in {args.out}; expected the --out "
                  f"folder of an earlier run", file=sys.stderr)
            return 2
        return bench(bench_argv(variants, seeds, episodes, args.out, summarize_only=True, suite=args.suite), args.out)
    if args.suite_seed < MIN_SUITE_SEED:
        print(f"--suite-seed: found {args.suite_seed}, which gives evaluation episode seeds (0-999); "
              f"expected {MIN_SUITE_SEED} or more", file=sys.stderr)
        return 2
    variants, problems = variant_args(args.planner, args.variant)
    for line in problems:
        print(line, file=sys.stderr)
    if problems:
        return 2
    argv = bench_argv(variants, [args.suite_seed], args.episodes, args.out, max(1, args.workers), suite=args.suite)
    return bench(argv, args.out)


if __name__ == "__main__":
    raise SystemExit(main())
