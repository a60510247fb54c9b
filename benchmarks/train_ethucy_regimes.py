"""Train one domain-correction row (issue 7): ``diffusion_predictor`` or ``jppd`` in regime zero_shot, mmd or finetune.

Usage:
    python benchmarks/train_ethucy_regimes.py --model diffusion_predictor|jppd --regime zero_shot
        --synthetic SIMDIR [--data DIR --scene SPLIT (ignored)] [--steps 8000] [--limit N]
    python benchmarks/train_ethucy_regimes.py --model M --regime mmd --synthetic SIMDIR --data DIR --scene SPLIT
        [--steps 3000] [--lambda 0.2]
    python benchmarks/train_ethucy_regimes.py --model M --regime finetune --data DIR --scene SPLIT [--steps 3000]
    common: [--threads 1] [--seed 0] [--out plugins/jppd_ethucy/checkpoints] [--work /tmp/jppd_runs/ethucy_regimes]

``zero_shot`` reads the synthetic episodes only (``SIMDIR`` = a ``jppd data generate`` output,
episode seeds >= 1000) and does not depend on the split: train it once per model and every split
reuses ``<out>/<model>@zero_shot__synthetic.pt``. ``mmd`` and ``finetune`` start from that
checkpoint (it must exist in ``--out``) and read the split's *training* scenes only
(``jppd_ethucy.loader.split_files``; the test scenes are never loaded): ``mmd`` their unlabelled
track statistics beside the synthetic flow loss, ``finetune`` their windows with the supervised
flow loss. Writes ``<out>/<model>@<regime>__<training scenes>.pt`` (+ ``.pt.sha256``, ``.json``),
which ``jppd predict-eval --model <model>@<regime>`` loads (docs/ethucy.md). Resumable: the
training state is saved every 500 steps under ``--work`` (outside the repository); rerunning the
same command continues from it; a state of another run is refused (exit 2).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from jppd_ethucy import regimes as rg
from jppd_ethucy.diffusion_rows import DEFAULT_CHECKPOINT_DIR, ROLES
from jppd_ethucy.loader import ANNOTATION_PERIOD_S, split_files
from jppd_ethucy.run_state import RunState, progress_printer
from jppd_ethucy.social_lstm import data_fingerprint
from jppd_ethucy.synthetic import load_synthetic

from jppd_core.errors import UserError
from jppd_core.sim.recorded import load_recording

DEFAULT_WORK = Path("/tmp/jppd_runs/ethucy_regimes")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python benchmarks/train_ethucy_regimes.py")
    ap.add_argument("--model", required=True, choices=sorted(ROLES))
    ap.add_argument("--regime", required=True, choices=rg.REGIMES)
    ap.add_argument("--synthetic", type=Path, default=None, help="recorded sim episodes (zero_shot, mmd)")
    ap.add_argument("--data", type=Path, default=None, help="ETH/UCY data directory (mmd, finetune)")
    ap.add_argument("--scene", default=None, help="test split whose training scenes to use (mmd, finetune)")
    ap.add_argument("--out", type=Path, default=DEFAULT_CHECKPOINT_DIR, help="checkpoint directory")
    ap.add_argument("--work", type=Path, default=DEFAULT_WORK, help="resumable training state (outside the repo)")
    ap.add_argument("--steps", type=int, default=None, help="AdamW steps (default: 8000 zero_shot, 3000 otherwise)")
    ap.add_argument("--limit", type=int, default=None, help="read only the first N synthetic episodes")
    ap.add_argument("--lambda", dest="lam", type=float, default=rg.RegimeParams().mmd_lambda, help="MMD weight (mmd)")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    try:
        if args.regime in ("zero_shot", "mmd") and args.synthetic is None:
            raise UserError(f"--regime {args.regime} needs --synthetic SIMDIR (recorded sim episodes)")
        if args.regime in ("mmd", "finetune") and (args.data is None or args.scene is None):
            raise UserError(f"--regime {args.regime} needs --data DIR and --scene SPLIT")
        train, test_names = [], []
        if args.regime != "zero_shot":
            test_files, train_files = split_files(args.data, args.scene)
            test_names = [p.stem for p in test_files]
            train = [load_recording(p, ANNOTATION_PERIOD_S) for p in train_files]
        over = {"threads": args.threads, "seed": args.seed} | ({} if args.steps is None else {"steps": args.steps})
        params = rg.default_params(args.regime, **over)
        rp = rg.RegimeParams(mmd_lambda=args.lam)
        if args.regime != "zero_shot":
            rg.load_zero_shot(args.model, args.out)  # fail before reading the synthetic set
        t_load = time.perf_counter()
        syn = load_synthetic(args.synthetic, args.limit) if args.regime != "finetune" else None
        if syn is not None:
            print(f"synthetic: {syn.episodes} episodes, {syn.windows.observed.count} windows "
                  f"({time.perf_counter() - t_load:.1f} s)", flush=True)
    except UserError as exc:
        print("\n".join(exc.lines), file=sys.stderr)
        return 2
    except ValueError as exc:  # pydantic: a negative --steps, --threads 0
        print(f"train_ethucy_regimes: {exc}", file=sys.stderr)
        return 2
    target = rg.checkpoint_path(args.model, args.regime, [r.name for r in train], args.out)
    # The state resumes only the very same run: data, model, regime and parameters.
    state = RunState(args.work, target.stem,
                     {"model": args.model, "regime": args.regime, "params": params.model_dump(),
                      "regime_params": rp.model_dump(), "real": data_fingerprint(train) if train else None,
                      "synthetic": syn.fingerprint if syn else None})
    if (clash := state.clash()) is not None:
        print(clash, file=sys.stderr)
        return 2

    split = "none (synthetic only: every split reuses it)" if args.regime == "zero_shot" else \
        f"{args.scene}: test {test_names} (not read), training {[r.name for r in train]}"
    print(f"{args.model}@{args.regime}, split {split}, {params.steps} steps, {params.threads} thread(s)", flush=True)
    t0 = time.perf_counter()
    progress = progress_printer(params.steps, ("flow", "mmd", "total"))

    try:
        path, _ = rg.train_and_save_regime(args.model, args.regime, args.out, synthetic=syn, train=train,
                                           params=params, rp=rp, progress=progress, resume=state.resume,
                                           save_state=state.save)
    except UserError as exc:
        print("\n".join(exc.lines), file=sys.stderr)
        return 2
    print(f"wrote {path} ({path.stat().st_size} bytes) and {path.with_suffix('.json').name} "
          f"in {time.perf_counter() - t0:.0f} s", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
