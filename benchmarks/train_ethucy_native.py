"""Train the closed-loop JPPD planner's domain corrections (issue 7, item 4): jppd@mmd, jppd@finetune.

Usage:
    python benchmarks/train_ethucy_native.py --data DIR --synthetic SIMDIR --scene univ --regime mmd|finetune
        [--steps 3000] [--threads 1] [--seed 0] [--out plugins/jppd_ethucy/checkpoints]
        [--work /tmp/jppd_runs/ethucy_native]

Both start from the shipped native ``jppd.pt`` (trained on the synthetic episodes only: that is
the zero-shot regime) and read the split's *training* scenes only (``loader.split_files``; the
test scenes are never loaded): ``mmd`` their track statistics beside the native loss on the
synthetic windows, ``finetune`` windows of them with a recorded person standing in for the robot
(its row not imitated), half of every batch (``jppd_ethucy.native_regimes``). ``SIMDIR`` is the
``jppd data generate`` output the base model was trained on (its native windows cache is reused).
Writes ``<out>/jppd_native@<regime>__<training scenes>.pt`` (+ ``.sha256``), which
``python -m jppd_ethucy.replay_eval --planners jppd@<regime>`` loads. Resumable: the state is
saved every 500 steps under ``--work``; rerunning the same command continues from it.
"""

from __future__ import annotations

import argparse
import hashlib
import sys
import time
from pathlib import Path

from jppd_core.errors import UserError
from jppd_core.sim.recorded import load_recording
from jppd_ethucy import native_regimes as nr
from jppd_ethucy.diffusion_rows import DEFAULT_CHECKPOINT_DIR
from jppd_ethucy.loader import ANNOTATION_PERIOD_S, split_files
from jppd_ethucy.run_state import RunState, progress_printer
from jppd_ethucy.social_lstm import data_fingerprint
from jppd_joint.checkpoint import load_checkpoint
from jppd_joint.planner import resolve_checkpoint
from jppd_joint.training.dataset import build_windows

DEFAULT_WORK = Path("/tmp/jppd_runs/ethucy_native")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python benchmarks/train_ethucy_native.py")
    ap.add_argument("--data", type=Path, required=True, help="ETH/UCY data directory")
    ap.add_argument("--synthetic", type=Path, required=True, help="the recorded sim episodes jppd.pt was trained on")
    ap.add_argument("--scene", required=True, help="test split whose training scenes to use (univ for the replay)")
    ap.add_argument("--regime", required=True, choices=("mmd", "finetune"))
    ap.add_argument("--out", type=Path, default=DEFAULT_CHECKPOINT_DIR)
    ap.add_argument("--work", type=Path, default=DEFAULT_WORK)
    ap.add_argument("--steps", type=int, default=None)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    try:
        p = nr.NativeParams(threads=args.threads, seed=args.seed, **({} if args.steps is None else {"steps": args.steps}))
        test_files, train_files = split_files(args.data, args.scene)
        train = [load_recording(f, ANNOTATION_PERIOD_S) for f in train_files]
        manifest = args.synthetic / "manifest.jsonl"
        if not manifest.is_file():
            raise UserError(f"{manifest}: not found (--synthetic must be a `jppd data generate` output)")
        base, _ = load_checkpoint(resolve_checkpoint(nr.BASE_CHECKPOINT))
        t_load = time.perf_counter()
        synthetic = build_windows(args.synthetic, base.cfg.feature_spec())
        tag = f"{args.synthetic.name} manifest sha256 {hashlib.sha256(manifest.read_bytes()).hexdigest()[:16]}"
        print(f"synthetic: {len(synthetic['ego'])} native windows ({time.perf_counter() - t_load:.1f} s)", flush=True)
    except UserError as exc:
        print("\n".join(exc.lines), file=sys.stderr)
        return 2
    except ValueError as exc:  # pydantic: a negative --steps, --threads 0
        print(f"train_ethucy_native: {exc}", file=sys.stderr)
        return 2
    target = nr.checkpoint_path(args.regime, [r.name for r in train], args.out)
    state = RunState(args.work, target.stem, {"regime": args.regime, "params": p.model_dump(),
                                               "real": data_fingerprint(train), "synthetic": tag})
    if (clash := state.clash()) is not None:
        print(clash, file=sys.stderr)
        return 2
    print(f"jppd@{args.regime} (native), split {args.scene}: test {[f.stem for f in test_files]} (not read), "
          f"training {[r.name for r in train]}, {p.steps} steps, {p.threads} thread(s)", flush=True)
    t0 = time.perf_counter()
    progress = progress_printer(p.steps, ("main", "occ", "mmd", "total"))

    try:
        path, _ = nr.train_and_save(args.regime, train, synthetic, tag, args.out, p, progress=progress,
                                    resume=state.resume, save_state=state.save)
    except UserError as exc:
        print("\n".join(exc.lines), file=sys.stderr)
        return 2
    print(f"wrote {path} ({path.stat().st_size} bytes) in {time.perf_counter() - t0:.0f} s", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
