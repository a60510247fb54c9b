"""``jppd sarl-train CONFIG [--set key=value ...] [--work DIR] [--out FILE] [--stop-after N]``.

Trains (or resumes: rerun the same command) SARL: imitation of ``orca``, then TD RL
(``jppd_sarl.training``); configs/train_sarl.yaml is the full budget (about 60 min of one CPU
core), configs/train_sarl_pilot.yaml a short pilot. Bad input: exit 2, one line per problem.
"""

from __future__ import annotations

import argparse
import shlex
from pathlib import Path

import yaml

from jppd_core.errors import UserError


class _Parser(argparse.ArgumentParser):
    """argparse that raises UserError (exit 2, one line) instead of printing usage and exiting."""

    def error(self, message: str) -> None:  # type: ignore[override]
        raise UserError(f"{self.prog}: {message}")


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="jppd sarl-train", description="train (or resume) the sarl planner: imitation of orca, "
                "then temporal-difference RL; rerun the same command to resume")
    p.add_argument("config", type=Path, help="training YAML (configs/train_sarl.yaml)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a key, dotted for nested ones (rl.episodes=200; values parsed as YAML; repeatable)")
    p.add_argument("--work", default=None, help="work_dir: resumable state, log.jsonl, curves.png (outside the repository)")
    p.add_argument("--out", default=None, help="output: the checkpoint written at the end")
    p.add_argument("--seed-base", type=int, default=None, help="episode seed of the first demonstration (>= 1000)")
    p.add_argument("--stop-after", type=int, default=None, metavar="N",
                   help="stop once N units of the schedule are done (state saved; rerun without it to go on)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    return p


def main(argv: list[str]) -> int:
    args = build_parser().parse_args(argv)
    overrides: dict = {}
    for item in args.set:
        key, sep, value = item.partition("=")
        if not sep or not key:
            raise UserError([f"--set {item}: expected KEY=VALUE"])
        overrides[key] = yaml.safe_load(value)
    for key, value in (("work_dir", args.work), ("output", args.out), ("seed_base", args.seed_base)):
        if value is not None:
            overrides[key] = value
    if args.stop_after is not None and args.stop_after < 0:
        raise UserError([f"--stop-after {args.stop_after}: expected a count >= 0"])
    from jppd_sarl.train_config import load_train_config
    from jppd_sarl.training import TrainingRun  # torch: only once the config is valid

    cfg = load_train_config(args.config, overrides)
    out = TrainingRun(cfg, command=shlex.join(["jppd", "sarl-train", *argv]), quiet=args.quiet).run(args.stop_after)
    if out is not None:
        print(f"checkpoint {out}")
    return 0
