"""``jppd train CONFIG [--set key=value ...]``: train (or resume) a JPPD model."""

from __future__ import annotations

import argparse

import yaml

from jppd_core.errors import UserError


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="jppd train", description="Train (or resume) a JPPD model from a "
                                     "training config; rerun the same command to resume.")
    parser.add_argument("config", help="training YAML (configs/train_*.yaml)")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                        help="override a top-level key, e.g. steps=200 (repeatable; values parsed as YAML)")
    parser.add_argument("--data", action="append", default=[], metavar="DIR",
                        help="a data directory, replacing the config's data key (repeatable: the base campaign "
                             "and each DAgger round's directory are aggregated)")
    parser.add_argument("--allow-stale-data", action="store_true",
                        help="train on episodes made on another simulator version (logged in log.jsonl)")
    args = parser.parse_args(argv)
    overrides: dict = {"allow_stale_data": True} if args.allow_stale_data else {}
    if args.data:
        overrides["data"] = args.data
    for item in args.set:
        key, sep, value = item.partition("=")
        if not sep or not key:
            raise UserError([f"--set {item}: expected KEY=VALUE"])
        overrides[key] = yaml.safe_load(value)
    from jppd_joint.training.config import load_train_config
    from jppd_joint.training.loop import train

    cfg = load_train_config(args.config, overrides)
    out = train(cfg)
    print(f"checkpoint {out}")
    return 0
