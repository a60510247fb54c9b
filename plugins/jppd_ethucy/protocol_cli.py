"""``jppd predict-eval --data DIR --scene NAME [--model constant_velocity] [--samples 20] [--checkpoint-dir DIR]``."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from jppd_core.errors import UserError

from .models import MODELS
from .protocol import evaluate_split, load_predictor


class _Parser(argparse.ArgumentParser):
    """argparse that raises UserError (exit 2, one line) instead of printing usage and exiting."""

    def error(self, message: str) -> None:  # type: ignore[override]
        raise UserError(f"{self.prog}: {message}")


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="jppd predict-eval", description="ETH/UCY prediction protocol (8 observed, 12 predicted, 0.4 s)")
    p.add_argument("--data", required=True, type=Path, help="directory of <scene>.txt files")
    p.add_argument("--scene", required=True, action="append",
                   help="test split: eth | hotel | univ | zara1 | zara2 or a scene file stem (repeatable, or comma separated)")
    p.add_argument("--model", default="constant_velocity", help=f"one of {', '.join(sorted(MODELS))}")
    p.add_argument("--samples", type=int, default=20, help="samples per window for minADE/minFDE (default 20)")
    p.add_argument("--seed", type=int, default=0, help="sampling seed of the model")
    p.add_argument("--checkpoint-dir", type=Path, default=None,
                   help="folder of the learned rows' checkpoints (those `jppd predict-train --checkpoint-dir` wrote); "
                        "default: the shipped plugins/jppd_ethucy/checkpoints")
    p.add_argument("--json", type=Path, default=None, help="also write the rows as JSON here")
    return p


def main(argv: list[str]) -> int:
    args = build_parser().parse_args(argv)
    scenes = [s for arg in args.scene for s in arg.split(",") if s]
    if args.samples < 1:
        raise UserError(f"--samples {args.samples}: expected a positive integer")
    # Every split's model first, so each missing checkpoint is reported (one line each) before any work.
    predictors, problems = [], []
    for s in scenes:
        try:
            predictors.append(load_predictor(args.data, s, args.model, args.checkpoint_dir))
        except UserError as exc:
            problems += [line for line in exc.lines if line not in problems]
    if problems:
        raise UserError(problems)
    rows = [evaluate_split(args.data, s, args.model, args.samples, args.seed, predictor=m)
            for s, m in zip(scenes, predictors)]
    print(f"| split | model | windows | minADE_{args.samples} | minFDE_{args.samples} | mean ADE | mean FDE |")
    print("|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r.split} | {r.model} | {r.windows} | {r.min_ade:.3f} | {r.min_fde:.3f} | {r.mean_ade:.3f} | {r.mean_fde:.3f} |")
    if args.json is not None:
        args.json.write_text(json.dumps([r.as_dict() for r in rows], indent=2) + "\n")
    return 0
