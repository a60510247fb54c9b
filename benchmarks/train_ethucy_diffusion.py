"""Train the ``diffusion_predictor`` or ``jppd`` ETH/UCY row of one split and write its checkpoint.

Usage:
    python benchmarks/train_ethucy_diffusion.py --data DIR --scene eth --model diffusion_predictor|jppd
        [--steps 8000] [--threads 1] [--seed 0] [--out plugins/jppd_ethucy/checkpoints]
        [--work /tmp/jppd_runs/ethucy_diffusion]

Trains on the windows of the split's *training* scenes only (``jppd_ethucy.loader.split_files``:
every scene but the test scenes, or ``DIR/<split>/train`` in the Social-GAN layout) at H = 8,
K = 12, 0.4 s, robot row absent, flow-matching loss only (``jppd_ethucy.diffusion_rows``). CPU,
AdamW, a fixed step budget (default: ~10 min per fold at one thread, docs/ethucy.md). Writes
``<out>/<model>__<training scenes>.pt`` (+ ``.pt.sha256``) and ``.json``, which ``jppd predict-eval
--model <model>`` loads. Resumable: the training state is saved every 500 steps under ``--work``
(outside the repository); rerunning the same command continues from it and gives the same weights
as an uninterrupted run on the same machine and thread count.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from jppd_ethucy.diffusion_rows import (
    DEFAULT_CHECKPOINT_DIR,
    ROLES,
    DiffusionRowParams,
    checkpoint_path,
    train_and_save,
)
from jppd_ethucy.loader import ANNOTATION_PERIOD_S, split_files
from jppd_ethucy.run_state import RunState
from jppd_ethucy.social_lstm import data_fingerprint

from jppd_core.errors import UserError
from jppd_core.sim.recorded import load_recording

DEFAULT_WORK = Path("/tmp/jppd_runs/ethucy_diffusion")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python benchmarks/train_ethucy_diffusion.py")
    ap.add_argument("--data", required=True, type=Path, help="ETH/UCY data directory")
    ap.add_argument("--scene", required=True,
                    help="test split whose training scenes to train on (eth, hotel, univ, ...)")
    ap.add_argument("--model", required=True, choices=sorted(ROLES))
    ap.add_argument("--out", type=Path, default=DEFAULT_CHECKPOINT_DIR, help="checkpoint directory")
    ap.add_argument("--work", type=Path, default=DEFAULT_WORK, help="resumable training state (outside the repo)")
    ap.add_argument("--steps", type=int, default=DiffusionRowParams().steps)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    try:
        test_files, train_files = split_files(args.data, args.scene)
        train = [load_recording(p, ANNOTATION_PERIOD_S) for p in train_files]
        params = DiffusionRowParams(steps=args.steps, threads=args.threads, seed=args.seed)
    except UserError as exc:
        print("\n".join(exc.lines), file=sys.stderr)
        return 2
    except ValueError as exc:  # pydantic: a negative --steps, --threads 0
        print(f"train_ethucy_diffusion: {exc}", file=sys.stderr)
        return 2
    target = checkpoint_path(args.model, [r.name for r in train], args.out)
    # The state resumes only the very same run: data, model and parameters.
    state = RunState(args.work, target.stem, {"model": args.model, "params": params.model_dump(),
                                              "fingerprint": data_fingerprint(train)})
    if (clash := state.clash()) is not None:
        print(clash, file=sys.stderr)
        return 2

    print(f"split {args.scene}: test {[p.stem for p in test_files]}, training {[r.name for r in train]}, "
          f"model {args.model} ({ROLES[args.model]} role), {params.steps} steps, {params.threads} thread(s)",
          flush=True)
    t0 = time.perf_counter()
    last = [t0, 0]

    def progress(step: int, loss: float) -> None:
        now = time.perf_counter()
        rate = (step - last[1]) / max(now - last[0], 1e-9)
        last[:] = [now, step]
        print(f"step {step}/{params.steps}  flow loss {loss:.4f}  {rate:.2f} steps/s  {now - t0:.0f} s", flush=True)

    path, _ = train_and_save(args.model, train, args.out, params, progress, resume=state.resume, save_state=state.save)
    print(f"wrote {path} ({path.stat().st_size} bytes) and {path.with_suffix('.json').name} "
          f"in {time.perf_counter() - t0:.0f} s", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
