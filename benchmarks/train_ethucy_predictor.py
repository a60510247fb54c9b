"""Train the ``social_lstm`` ETH/UCY predictor of one split and write its checkpoint.

Usage:
    python benchmarks/train_ethucy_predictor.py --data DIR --scene eth [--out plugins/jppd_ethucy/checkpoints]
        [--steps 4000] [--threads 1] [--seed 0]

Trains on the windows of the split's *training* scenes only (``jppd_ethucy.loader.split_files``:
every scene but the test scenes, or ``DIR/<split>/train`` in the Social-GAN layout), CPU, Adam,
a fixed step budget. Writes ``<out>/social_lstm__<training scenes>.pt`` and its ``.json`` (config,
sha256, training-data fingerprint), which ``jppd predict-eval --model social_lstm`` then loads.
Not resumable: one fold is meant to train within about 10 minutes at one thread.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from jppd_core.errors import UserError
from jppd_core.sim.recorded import load_recording
from jppd_ethucy.loader import ANNOTATION_PERIOD_S, split_files
from jppd_ethucy.social_lstm import DEFAULT_CHECKPOINT_DIR, SocialLSTMParams, train_and_save


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python benchmarks/train_ethucy_predictor.py")
    ap.add_argument("--data", required=True, type=Path, help="ETH/UCY data directory")
    ap.add_argument("--scene", required=True, help="test split whose training scenes to train on (eth, hotel, univ, ...)")
    ap.add_argument("--model", default="social_lstm", choices=["social_lstm"])
    ap.add_argument("--out", type=Path, default=DEFAULT_CHECKPOINT_DIR, help="checkpoint directory")
    ap.add_argument("--steps", type=int, default=SocialLSTMParams().steps)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    try:
        test_files, train_files = split_files(args.data, args.scene)
        train = [load_recording(p, ANNOTATION_PERIOD_S) for p in train_files]
    except UserError as exc:
        print("\n".join(exc.lines), file=sys.stderr)
        return 2
    params = SocialLSTMParams(steps=args.steps, threads=args.threads, seed=args.seed)
    print(f"split {args.scene}: test {[p.stem for p in test_files]}, training {[r.name for r in train]}", flush=True)
    t0 = time.perf_counter()

    def progress(step: int, loss: float) -> None:
        print(f"step {step}/{params.steps}  nll {loss:.4f}  {time.perf_counter() - t0:.0f} s", flush=True)

    path, _ = train_and_save(train, args.out, params, progress)
    print(f"wrote {path} ({path.stat().st_size} bytes) and {path.with_suffix('.json').name}", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
