"""``jppd predict-train --data DIR --scene SPLIT [--models all] [--checkpoint-dir DIR] [--synthetic SIMDIR] ...``.

Trains every learned model a fold needs (``train_fold.py``) for whatever data directory it is
given, writing the checkpoints ``jppd predict-eval --checkpoint-dir DIR`` (and the replay's
``jppd@<regime>`` planners) load. Bad input: exit 2, one line per problem.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from jppd_core.errors import UserError

from .protocol_cli import _Parser
from .train_fold import DEFAULT_WORK, MODELS, TrainOptions, load_fold, missing_inputs, parse_models, train_fold


def _default_out() -> Path:
    from jppd_core.checkpoints import checkpoint_dir

    return checkpoint_dir("jppd_ethucy", Path(__file__).resolve().parent)


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="jppd predict-train",
                description="train the learned ETH/UCY rows of one or more folds (training scenes only)")
    p.add_argument("--data", required=True, type=Path,
                   help="directory of <scene>.txt files, or of the Social-GAN <split>/{train,val,test}/ folders")
    p.add_argument("--scene", required=True, action="append",
                   help="test split(s) whose training scenes to train on: eth | hotel | univ | zara1 | zara2 or a "
                        "scene file stem (repeatable, or comma separated)")
    p.add_argument("--models", default="all", help=f"all (default) or a comma separated list of {', '.join(MODELS)}")
    p.add_argument("--checkpoint-dir", "--out", dest="out", type=Path, default=None,
                   help="where the checkpoints are written (default: the shipped plugins/jppd_ethucy/checkpoints)")
    p.add_argument("--synthetic", type=Path, default=None,
                   help="a `jppd data generate` output: needed by <row>@zero_shot, <row>@mmd and jppd_native@*")
    p.add_argument("--limit", type=int, default=None, help="read only the first N synthetic episodes")
    p.add_argument("--steps", type=int, default=None, help="training steps of every model (default: each model's own)")
    p.add_argument("--mmd-lambda", type=float, default=0.2, help="MMD weight of the @mmd rows (default 0.2)")
    p.add_argument("--threads", type=int, default=1, help="torch threads (default 1)")
    p.add_argument("--seed", type=int, default=0, help="training seed (default 0)")
    p.add_argument("--work", type=Path, default=DEFAULT_WORK, help=f"resumable training states (default {DEFAULT_WORK})")
    p.add_argument("--force", action="store_true", help="retrain models whose checkpoint is up to date")
    return p


def main(argv: list[str]) -> int:
    args = build_parser().parse_args(argv)
    models, problems = parse_models(args.models)
    if args.limit is not None and args.limit < 1:
        problems.append(f"--limit {args.limit}: expected a positive integer")
    if args.synthetic is not None and not (args.synthetic / "manifest.jsonl").is_file():
        problems.append(f"{args.synthetic / 'manifest.jsonl'}: not found (--synthetic must be a `jppd data generate` output)")
    opts = TrainOptions(out=args.out if args.out is not None else _default_out(), work=args.work,
                        synthetic=args.synthetic, limit=args.limit, steps=args.steps, mmd_lambda=args.mmd_lambda,
                        threads=args.threads, seed=args.seed, force=args.force)
    explicit = args.models.strip() != "all"
    if explicit:
        problems += [f"--models {m}: {why}" for m in models if (why := missing_inputs(m, models, opts)) is not None]
    scenes = [s for arg in args.scene for s in arg.split(",") if s]
    folds = []
    for s in scenes:
        try:
            folds.append(load_fold(args.data, s))
        except UserError as exc:
            problems += exc.lines
    if problems:
        raise UserError(problems)
    for fold in folds:
        print(f"split {fold.split}: test {list(fold.test)} (not read), training {[r.name for r in fold.train]}, "
              f"checkpoints in {opts.out}", flush=True)
        train_fold(fold, models, opts, explicit)
    return 0
