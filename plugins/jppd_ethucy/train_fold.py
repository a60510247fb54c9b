"""Train every learned ETH/UCY model one fold needs (``jppd predict-train``, ``train_cli.py``).

A fold is a test split of a data directory (flat ``DIR/<scene>.txt`` or the Social-GAN layout
``DIR/<split>/{train,val,test}/*.txt``, ``loader.split_files``); every model is trained on the
fold's *training* scenes only and written under the name ``predict-eval`` looks for, keyed by
those scenes (``<model>__<training scenes, sorted, joined by +>.pt`` + sidecars), so a data
layout other than the six scenes shipped here gets checkpoints of its own.

| row | reads | starts from | default steps |
|---|---|---|---|
| ``social_lstm`` (also serves ``social_lstm_mean``) | training scenes | random init | 3000 |
| ``diffusion_predictor``, ``jppd`` | training scenes | random init | 8000 |
| ``<row>@zero_shot`` | synthetic episodes only (one per model, every fold shares it) | random init | 8000 |
| ``<row>@mmd`` | synthetic episodes + training scenes' track statistics | ``<row>@zero_shot`` | 3000 |
| ``<row>@finetune`` | training scenes | ``<row>@zero_shot`` | 3000 |
| ``jppd_native@mmd``, ``jppd_native@finetune`` (the replay planner) | synthetic episodes + training scenes | the shipped ``jppd.pt`` | 3000 |

``<row>`` is ``diffusion_predictor`` or ``jppd``. A zero-shot checkpoint reads no real data, so
when the checkpoint folder has none the shipped one serves (``regimes.zero_shot_path``).

Skipping: a model whose checkpoint in the folder records this fold's training-data fingerprint
(``social_lstm.data_fingerprint``; a zero-shot one: any) is up to date and not retrained unless
``force``. Resuming: the diffusion, regime and native runs save their state every 500 steps under
``work`` (``run_state.RunState``); rerunning the same command continues from it; a state of
another run (data, model or parameters) is refused.
"""

from __future__ import annotations

import hashlib
import json
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from pydantic import ValidationError

from jppd_core.errors import UserError
from jppd_core.sim.recorded import Recording, load_recording

from .loader import ANNOTATION_PERIOD_S, split_files

ROWS = ("diffusion_predictor", "jppd")
MODELS: tuple[str, ...] = (
    "social_lstm", *ROWS,
    *(f"{m}@zero_shot" for m in ROWS),
    *(f"{m}@{r}" for m in ROWS for r in ("mmd", "finetune")),
    "jppd_native@mmd", "jppd_native@finetune",
)  # in training order: a zero-shot row before the corrections that start from it
DEFAULT_WORK = Path("/tmp/jppd_runs/ethucy_train")


@dataclass
class TrainOptions:
    """What every model of one run shares. ``steps`` None: each model's default budget."""

    out: Path  # checkpoint folder
    work: Path = DEFAULT_WORK  # resumable training states (outside the repository)
    synthetic: Path | None = None  # a `jppd data generate` output (zero_shot, mmd, jppd_native@*)
    limit: int | None = None  # read only the first N synthetic episodes
    steps: int | None = None
    mmd_lambda: float = 0.2
    threads: int = 1
    seed: int = 0
    force: bool = False  # retrain even when up to date
    _cache: dict[str, Any] = field(default_factory=dict, repr=False)


@dataclass(frozen=True)
class Fold:
    """One test split of a data directory: its test scene names and training recordings."""

    data: Path
    split: str
    test: tuple[str, ...]
    train: tuple[Recording, ...]

    @property
    def fingerprint(self) -> str:
        from .social_lstm import data_fingerprint

        return data_fingerprint(self.train)


def load_fold(data: str | Path, split: str) -> Fold:
    """The fold's training recordings (the test scenes are never read). UserError as ``split_files``."""
    test_files, train_files = split_files(data, split)
    if not train_files:
        raise UserError(f"--scene {split}: no training scenes in {data} (every other <scene>.txt, or {split}/train/)")
    return Fold(Path(data), split, tuple(p.stem for p in test_files),
                tuple(load_recording(p, ANNOTATION_PERIOD_S) for p in train_files))


def parse_models(text: str) -> tuple[list[str], list[str]]:
    """(models in training order, problems) of ``--models`` (``all`` or comma separated names)."""
    names = [n.strip() for n in text.split(",") if n.strip()]
    if names == ["all"]:
        return list(MODELS), []
    bad = [f"--models {n}: unknown; expected all or some of {', '.join(MODELS)}" for n in names if n not in MODELS]
    if not names:
        bad.append("--models: empty; expected all or a comma separated list")
    return [m for m in MODELS if m in names], bad


def checkpoint_file(model: str, fold: Fold, out: Path) -> Path:
    """Where ``model``'s checkpoint for ``fold`` is written (the name predict-eval / replay looks for)."""
    scenes = [r.name for r in fold.train]
    if model == "social_lstm":
        from .social_lstm import checkpoint_path

        return checkpoint_path(scenes, out)
    if model.startswith("jppd_native@"):
        from .native_regimes import checkpoint_path as native_path

        return native_path(model.split("@")[1], scenes, out)
    if "@" in model:
        from .regimes import checkpoint_path as regime_path

        base, regime = model.split("@")
        return regime_path(base, regime, scenes, out)
    from .diffusion_rows import checkpoint_path as row_path

    return row_path(model, scenes, out)


def up_to_date(model: str, fold: Fold, out: Path, shipped_ok: bool = True) -> Path | None:
    """The checkpoint that already serves ``model`` for ``fold`` (its recorded training-data
    fingerprint is the fold's; a zero-shot one in ``out``, or shipped when ``shipped_ok``), else None."""
    if model.endswith("@zero_shot"):
        from .regimes import checkpoint_path, zero_shot_path

        base = model.split("@")[0]
        path = zero_shot_path(base, out) if shipped_ok else checkpoint_path(base, "zero_shot", (), out)
        return path if path.is_file() else None
    path = checkpoint_file(model, fold, out)
    if not path.is_file():
        return None
    if model.startswith("jppd_native@"):
        from jppd_joint.checkpoint import load_checkpoint

        _, meta = load_checkpoint(path)
    else:
        side = path.with_suffix(".json")
        try:
            meta = json.loads(side.read_text()).get("meta") or {} if side.is_file() else {}
        except (json.JSONDecodeError, AttributeError):
            meta = {}
    return path if meta.get("train_fingerprint") == fold.fingerprint else None


def missing_inputs(model: str, models: Sequence[str], opts: TrainOptions) -> str | None:
    """Why ``model`` cannot be trained with these options (None: it can)."""
    base = model.split("@")[0]
    if model.endswith("@zero_shot"):
        from .regimes import zero_shot_path

        if opts.synthetic is None and not zero_shot_path(base, opts.out).is_file():
            return "needs --synthetic SIMDIR (a `jppd data generate` output)"
        return None
    if opts.synthetic is None and (model.endswith("@mmd") or model.startswith("jppd_native@")):
        return "needs --synthetic SIMDIR (a `jppd data generate` output)"
    if base in ROWS and "@" in model:
        from .regimes import zero_shot_path

        scheduled = f"{base}@zero_shot" in models and opts.synthetic is not None
        if not scheduled and not zero_shot_path(base, opts.out).is_file():
            return f"starts from {base}@zero_shot, which is neither in {opts.out} nor shipped: add it to --models " \
                   f"with --synthetic SIMDIR"
    return None


Progress = Callable[[int, Any], None]


def _progress(total: int) -> Progress:
    """``progress(step, loss or {part: loss})``: prints the step, the losses, steps/s and elapsed s."""
    t0 = time.perf_counter()
    last = [t0, 0]

    def progress(step: int, loss: Any) -> None:
        now = time.perf_counter()
        rate = (step - last[1]) / max(now - last[0], 1e-9)
        last[:] = [now, step]
        parts = loss.items() if isinstance(loss, dict) else [("loss", loss)]
        shown = "  ".join(f"{k} {float(v):.4f}" for k, v in parts)
        print(f"  step {step}/{total}  {shown}  {rate:.2f} steps/s  {now - t0:.0f} s", flush=True)

    return progress


def _state(opts: TrainOptions, target: Path, key: dict[str, Any]) -> Any:
    from .run_state import RunState

    state = RunState(opts.work, target.stem, key)
    if (clash := state.clash()) is not None:
        raise UserError(clash)
    return state


def _synthetic_set(opts: TrainOptions) -> Any:
    """The protocol-rate synthetic windows (``synthetic.load_synthetic``), read once per run."""
    if "protocol" not in opts._cache:
        from .synthetic import load_synthetic

        t0 = time.perf_counter()
        syn = load_synthetic(opts.synthetic, opts.limit)
        print(f"synthetic: {syn.episodes} episodes, {syn.windows.observed.count} windows "
              f"({time.perf_counter() - t0:.1f} s)", flush=True)
        opts._cache["protocol"] = syn
    return opts._cache["protocol"]


def _native_synthetic(opts: TrainOptions) -> tuple[dict[str, Any], str]:
    """The native windows of the synthetic episodes (``training.dataset.build_windows``) and their tag."""
    if "native" not in opts._cache:
        from jppd_joint.checkpoint import load_checkpoint
        from jppd_joint.planner import resolve_checkpoint
        from jppd_joint.training.dataset import build_windows

        from .native_regimes import BASE_CHECKPOINT

        assert opts.synthetic is not None
        manifest = opts.synthetic / "manifest.jsonl"
        if not manifest.is_file():
            raise UserError(f"{manifest}: not found (--synthetic must be a `jppd data generate` output)")
        base, _ = load_checkpoint(resolve_checkpoint(BASE_CHECKPOINT))
        t0 = time.perf_counter()
        windows = build_windows(opts.synthetic, base.cfg.feature_spec(), limit=opts.limit)
        tag = f"{opts.synthetic.name} manifest sha256 {hashlib.sha256(manifest.read_bytes()).hexdigest()[:16]}"
        print(f"synthetic: {len(windows['ego'])} native windows ({time.perf_counter() - t0:.1f} s)", flush=True)
        opts._cache["native"] = (windows, tag)
    return opts._cache["native"]


def _budget(opts: TrainOptions) -> dict[str, Any]:
    return {"threads": opts.threads, "seed": opts.seed} | ({} if opts.steps is None else {"steps": opts.steps})


def train_model(model: str, fold: Fold, opts: TrainOptions) -> Path:
    """Train ``model`` on ``fold``'s training scenes (and/or the synthetic episodes) and write its
    checkpoint into ``opts.out``; returns its path.

    Raises:
        UserError: bad parameters, unreadable inputs, or a training state of another run.
    """
    train = list(fold.train)
    try:
        if model == "social_lstm":
            from . import social_lstm as sl

            p = sl.SocialLSTMParams(**_budget(opts))
            path, _ = sl.train_and_save(train, opts.out, p, _progress(p.steps))
            return path
        if model in ROWS:
            from . import diffusion_rows as dr

            p = dr.DiffusionRowParams(**_budget(opts))
            state = _state(opts, checkpoint_file(model, fold, opts.out),
                           {"model": model, "params": p.model_dump(), "fingerprint": fold.fingerprint})
            path, _ = dr.train_and_save(model, train, opts.out, p, _progress(p.steps), resume=state.resume,
                                        save_state=state.save)
            return path
        if model.startswith("jppd_native@"):
            from . import native_regimes as nr

            regime = model.split("@")[1]
            p = nr.NativeParams(**_budget(opts))
            windows, tag = _native_synthetic(opts)
            state = _state(opts, checkpoint_file(model, fold, opts.out),
                           {"regime": regime, "params": p.model_dump(), "real": fold.fingerprint, "synthetic": tag})
            path, _ = nr.train_and_save(regime, train, windows, tag, opts.out, p, progress=_progress(p.steps),
                                        resume=state.resume, save_state=state.save)
            return path
        from . import regimes as rg

        base, regime = model.split("@")
        p = rg.default_params(regime, **_budget(opts))
        rp = rg.RegimeParams(mmd_lambda=opts.mmd_lambda)
        if regime != "zero_shot":
            zero, _, _ = rg.load_zero_shot(base, opts.out)  # fail before reading the synthetic set
            print(f"  starts from {zero}", flush=True)
        syn = _synthetic_set(opts) if regime != "finetune" else None
        real = train if regime != "zero_shot" else []
        state = _state(opts, checkpoint_file(model, fold, opts.out),
                       {"model": base, "regime": regime, "params": p.model_dump(), "regime_params": rp.model_dump(),
                        "real": fold.fingerprint if real else None, "synthetic": syn.fingerprint if syn else None})
        path, _ = rg.train_and_save_regime(base, regime, opts.out, synthetic=syn, train=real, params=p, rp=rp,
                                           progress=_progress(p.steps), resume=state.resume, save_state=state.save)
        return path
    except ValidationError as exc:  # a negative --steps, --threads 0, a negative --mmd-lambda
        raise UserError([f"{model}: {'.'.join(map(str, e['loc']))}: {e['msg']}" for e in exc.errors()]) from None


def train_fold(fold: Fold, models: Sequence[str], opts: TrainOptions, explicit: bool) -> list[tuple[str, str, Path | None]]:
    """Train each of ``models`` that is not up to date for ``fold``; returns (model, what happened, path).

    A model whose inputs are missing (``missing_inputs``) is an error when ``explicit`` (named in
    ``--models``), else skipped with a note (``--models all`` without ``--synthetic``).
    """
    done = []
    for model in models:
        why = missing_inputs(model, models, opts)
        if why is not None:
            if explicit:
                raise UserError(f"--models {model}: {why}")
            print(f"{model}: skipped, {why}", flush=True)
            done.append((model, "skipped", None))
            continue
        # With --synthetic a zero-shot row is trained into the folder unless it is already there.
        have = None if opts.force and not (model.endswith("@zero_shot") and opts.synthetic is None) \
            else up_to_date(model, fold, opts.out, shipped_ok=opts.synthetic is None)
        if have is not None:
            print(f"{model}: up to date, {have}", flush=True)
            done.append((model, "up to date", have))
            continue
        print(f"{model}: training on {', '.join(r.name for r in fold.train) if not model.endswith('@zero_shot') else 'the synthetic episodes'}",
              flush=True)
        t0 = time.perf_counter()
        path = train_model(model, fold, opts)
        print(f"{model}: wrote {path} ({path.stat().st_size} bytes) in {time.perf_counter() - t0:.0f} s", flush=True)
        done.append((model, "trained", path))
    return done
