"""``jppd data ...``: ``generate`` (the training-data campaign), ``dagger`` (closed-loop data of a learned
planner, labelled by the teacher) and ``expert-eval`` (reference rows)."""

from __future__ import annotations

import argparse
import json
import shlex
from pathlib import Path

from jppd_core.errors import UserError

from .dagger import DAGGER_MIN_SEED, dagger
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
    d = sub.add_parser("dagger", help="resumable DAgger round: the learned planner drives (with DART noise), "
                       "the rollout teacher labels the states it visits")
    d.add_argument("--checkpoint", required=True, help="the learner's checkpoint (a path, or a shipped file name)")
    d.add_argument("--out", required=True, type=Path, help="output directory (labels/, manifest.jsonl)")
    d.add_argument("--episodes", type=int, default=200, help="number of learner episodes (default 200)")
    d.add_argument("--workers", type=int, default=2, help="worker processes (default 2)")
    d.add_argument("--seed-base", type=int, default=DAGGER_MIN_SEED,
                   help=f"episode seed of index 0 (>= {DAGGER_MIN_SEED}: tuning seeds only)")
    d.add_argument("--noise", type=float, default=0.2, help="std of the Gaussian added to the learner's command [m/s] "
                   "(default 0.2)")
    d.add_argument("--label-every", type=int, default=5,
                   help="label every K cycles, and every cycle near people (default 5)")
    d.add_argument("--planner", default="jppd", help="the registered learned planner (default jppd)")
    d.add_argument("--families", default=None, help=f"comma-separated subset of {','.join(FAMILIES)} (default all, "
                   "drawn with the campaign's shares)")
    d.add_argument("--round", type=int, default=1, help="DAgger round number recorded in the manifest (default 1)")
    d.add_argument("--time-limit-cap", type=float, default=TIME_LIMIT_CAP_S,
                   help=f"upper bound of each episode's time limit [s] (default {TIME_LIMIT_CAP_S:g})")
    d.add_argument("--quiet", action="store_true", help="no progress lines")
    e = sub.add_parser("expert-eval", help="closed-loop reference rows of the privileged experts "
                       "(expert: batched; teacher: real-world rollouts) beside registered planners")
    e.add_argument("--families", default="corridor_bottleneck,blind_corner,plaza_crossing")
    e.add_argument("--planners", default="expert,orca,straight",
                   help="comma-separated: expert, teacher, a registered planner, or NAME:CHECKPOINT "
                        "(e.g. jppd:/tmp/jppd_runs/dagger_r1.pt) for a learned planner with that checkpoint")
    e.add_argument("--episodes", type=int, default=20)
    e.add_argument("--seed-start", type=int, default=MIN_SEED)
    e.add_argument("--workers", type=int, default=2)
    e.add_argument("--out", type=Path, default=None, help="write the rows as JSON here")
    e.add_argument("--records", type=Path, default=None,
                   help="append per-episode records (JSONL) here as they finish; a rerun resumes")
    e.add_argument("--params", default=None, metavar="JSON",
                   help='parameters of the NAME:CHECKPOINT planners, e.g. \'{"brake_comfort": 0.5}\' '
                        "(kept in each of their records; a rerun resumes only records with the same)")
    return p


def main(argv: list[str]) -> int:
    """Entry point of ``jppd data``; bad input raises UserError (the core CLI exits 2)."""
    args = build_parser().parse_args(argv)
    if args.command == "generate":
        counts = generate(args.out, args.episodes, args.workers, args.seed_base, progress=not args.quiet,
                          time_limit_cap=args.time_limit_cap)
        print(json.dumps(counts))
        return 1 if counts["failed"] else 0
    if args.command == "dagger":
        families = [f for f in args.families.split(",") if f] if args.families else None
        counts = dagger(args.out, args.checkpoint, args.episodes, args.workers, args.seed_base, args.noise,
                        args.label_every, args.planner, families, args.round, args.time_limit_cap,
                        progress=not args.quiet, command=shlex.join(["jppd", "data", *argv]))
        print(json.dumps(counts))
        return 1 if counts["failed"] else 0
    if args.command == "expert-eval":
        from .evaluate import reference

        families = [f for f in args.families.split(",") if f]
        unknown = [f for f in families if f not in FAMILIES]
        if unknown or args.episodes < 1:
            raise UserError([f"--families: unknown scenario {f!r}; known: {', '.join(FAMILIES)}" for f in unknown]
                            + ([f"--episodes: expected a positive integer, got {args.episodes}"] if args.episodes < 1 else []))
        params = None
        if args.params is not None:
            try:
                params = json.loads(args.params)
            except json.JSONDecodeError as exc:
                raise UserError([f"--params: not valid JSON ({exc.msg})"]) from None
            if not isinstance(params, dict):
                raise UserError([f"--params: expected a JSON object of planner parameters, got {args.params}"])
        rows = reference(families, [p for p in args.planners.split(",") if p], args.episodes,
                         args.seed_start, args.workers, args.records, params)
        text = json.dumps(rows, indent=2)
        if args.out is not None:
            args.out.parent.mkdir(parents=True, exist_ok=True)
            args.out.write_text(text + "\n")
        print(text)
        return 0
    raise UserError("jppd data: expected a command: generate | dagger | expert-eval")
