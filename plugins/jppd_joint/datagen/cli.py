"""``jppd data ...``: ``generate`` (the training-data campaign) and ``expert-eval`` (reference row)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from jppd_core.errors import UserError

from .generate import FAMILIES, MIN_SEED, TIME_LIMIT_CAP_S, generate


class _Parser(argparse.ArgumentParser):
    """argparse that raises UserError (exit 2, one line) instead of printing usage and exiting."""

    def error(self, message: str) -> None:  # type: ignore[override]
        raise UserError(f"{self.prog}: {message}")


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="jppd data", description="training data for JPPD")
    sub = p.add_subparsers(dest="command", parser_class=_Parser)
    g = sub.add_parser("generate", help="resumable campaign of synchronized robot-participant rollouts")
    g.add_argument("--out", required=True, type=Path, help="output directory (episodes/, manifest.jsonl)")
    g.add_argument("--episodes", type=int, default=2000, help="number of episodes (default 2000)")
    g.add_argument("--workers", type=int, default=2, help="worker processes (default 2)")
    g.add_argument("--seed-base", type=int, default=MIN_SEED, help=f"episode seed of index 0 (>= {MIN_SEED})")
    g.add_argument("--quiet", action="store_true", help="no progress lines")
    g.add_argument("--time-limit-cap", type=float, default=TIME_LIMIT_CAP_S,
                   help=f"upper bound of each episode's time limit [s] (default {TIME_LIMIT_CAP_S:g}; "
                        "a resumed campaign must use the same)")
    e = sub.add_parser("expert-eval", help="closed-loop reference rows of the privileged experts "
                       "(expert: batched; teacher: real-world rollouts) beside registered planners")
    e.add_argument("--families", default="corridor_bottleneck,blind_corner,plaza_crossing")
    e.add_argument("--planners", default="expert,orca,straight")
    e.add_argument("--episodes", type=int, default=20)
    e.add_argument("--seed-start", type=int, default=MIN_SEED)
    e.add_argument("--workers", type=int, default=2)
    e.add_argument("--out", type=Path, default=None, help="write the rows as JSON here")
    e.add_argument("--records", type=Path, default=None,
                   help="append per-episode records (JSONL) here as they finish; a rerun resumes")
    return p


def main(argv: list[str]) -> int:
    """Entry point of ``jppd data``; bad input raises UserError (the core CLI exits 2)."""
    args = build_parser().parse_args(argv)
    if args.command == "generate":
        counts = generate(args.out, args.episodes, args.workers, args.seed_base, progress=not args.quiet,
                          time_limit_cap=args.time_limit_cap)
        print(json.dumps(counts))
        return 1 if counts["failed"] else 0
    if args.command == "expert-eval":
        from .evaluate import reference

        families = [f for f in args.families.split(",") if f]
        unknown = [f for f in families if f not in FAMILIES]
        if unknown or args.episodes < 1:
            raise UserError([f"--families: unknown scenario {f!r}; known: {', '.join(FAMILIES)}" for f in unknown]
                            + ([f"--episodes: expected a positive integer, got {args.episodes}"] if args.episodes < 1 else []))
        rows = reference(families, [p for p in args.planners.split(",") if p], args.episodes,
                         args.seed_start, args.workers, args.records)
        text = json.dumps(rows, indent=2)
        if args.out is not None:
            args.out.parent.mkdir(parents=True, exist_ok=True)
            args.out.write_text(text + "\n")
        print(text)
        return 0
    raise UserError("jppd data: expected a command: generate | expert-eval")
