"""The three domain-correction regimes of issue 7 for the ``diffusion_predictor`` and ``jppd`` rows.

Same CDiT, adapter (``diffusion_rows``: samples of co-present people, the centre person's
canonical frame), flow-matching loss and sampler as the real-only rows; what changes is the data:

| regime | data | loss | starts from |
|---|---|---|---|
| ``zero_shot`` | synthetic windows only (``synthetic.load_synthetic``) | L_FM | random init |
| ``mmd`` | synthetic windows + unlabelled real tracks of the split's *training* scenes | L_FM + lambda MMD^2 | the zero-shot weights |
| ``finetune`` | the split's training scenes (labelled: history + future) | L_FM | the zero-shot weights |

- ``jppd`` (joint role) on synthetic samples: the robot row is present (``synthetic.robot_condition``:
  ego features and the robot's target row from the episode) and dropped as absent for a
  ``robot_mask_rate`` share of the samples (the native ``LossWeights.robot_mask_rate``, 0.15), as in
  native joint training. On real samples (finetune, and always at test time) it is absent.
  ``diffusion_predictor`` (predictor role) never sees a robot. That is the only difference
  between the two rows.
- ``mmd``: the statistics (``mmd.trajectory_statistics``: speed, acceleration, curvature,
  pairwise distance) of the model's one-step clean estimate ``Y0_hat = Y_rho + (1 - rho) v`` of the
  participants' futures (each person's last observed position followed by its 12 predicted
  positions, 0.4 s apart; pairwise distances within a sample), on the samples of the batch with
  ``rho >= mmd_rho_min`` (below it ``Y0_hat`` is close to the conditional mean, whose
  statistics are not those of a trajectory), against the same statistics of the real training
  scenes' tracks (each window's last observed + 12 future positions, pairwise within a group;
  a fixed seeded pool of ``real_pool`` values per statistic, drawn once): ``statistics_mmd2`` = the
  sum over ``mmd_statistics`` of ``mmd.mmd2`` with ``mmd_samples`` values per set and statistic
  per step and bandwidths ``mmd_scales`` x the median distance between values of the pooled sets
  (``pooled_scale``, the median heuristic). Not ``mmd.stats_mmd2``'s real-set MAD: with a
  bandwidth much smaller than the gap the gradient of MMD^2 mostly spreads the generated values
  (measured on the 2 m/s vs 1 m/s toy: MMD^2 did not decrease, the median speed rose). The real
  tracks are unlabelled in the sense that no real future is paired with its history: only the
  marginal statistics enter. The test scenes are never read
  (the caller passes the training recordings; ``jppd predict-train`` takes them
  from ``loader.split_files``).
- ``finetune``: the real-only rows' training (``diffusion_rows.training_samples``), starting from
  the zero-shot weights and their ``sigma_data``, for a fixed budget at a lower learning rate.

Parameters (``RegimeParams``; the model, optimiser and sampler are ``DiffusionRowParams``, whose
defaults per regime are ``default_params``):

| name | default | meaning |
|---|---|---|
| ``mmd_lambda`` | 0.2 | weight of MMD^2 (summed over the 4 statistics) beside L_FM (~1 in normalised units); chosen, not tuned |
| ``mmd_rho_min`` | 0.5 | only samples with flow time rho >= this enter the MMD term |
| ``mmd_samples`` | 512 | values per statistic and set in one MMD^2 (the kernel is O(n^2)) |
| ``mmd_scales`` | (0.5, 1, 2) | bandwidths in units of ``pooled_scale`` |
| ``mmd_statistics`` | all four | the statistics summed into MMD^2 |
| ``real_pool`` | 20000 | values per real statistic kept (seeded draw, once) |
| ``robot_mask_rate`` | 0.15 | jppd: share of synthetic samples trained with the robot row absent |

``default_params(regime)``: zero_shot = the real-only rows' ``DiffusionRowParams`` (8000 steps,
lr 3e-4, warm-up 200); mmd and finetune = 3000 steps, lr 1e-4, warm-up 100 (the same schedule
shape), batch 64, the same model size (it must match the zero-shot checkpoint).

Checkpoints (``checkpoint_path``): ``<model>@zero_shot__synthetic.pt`` (trained once, valid for
every split: it reads no real data) and ``<model>@<regime>__<training scenes>.pt`` for ``mmd`` and
``finetune``; the ``diffusion_rows`` file pair (``save_row``: weights + ``.pt.sha256`` + ``.json``)
with ``meta.regime``, the synthetic set's fingerprint, the training scenes' fingerprint and the
sha256 of the zero-shot checkpoint a correction started from. The protocol's names are
``<model>@<regime>`` (``regime_factory``).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, Literal

import numpy as np
import torch
from pydantic import BaseModel, ConfigDict, Field

from jppd_core.errors import UserError
from jppd_core.sim.recorded import Recording
from jppd_joint import flow
from jppd_joint.checkpoint import JointModel, sha256_of
from jppd_joint.training.dataset import sigma_data

from . import diffusion_rows as dr
from .adamw_loop import run_adamw
from .checkpoint_hint import CheckpointNeeded
from .mmd import STATISTICS, mmd2, subsample, trajectory_statistics
from .social_lstm import data_fingerprint, group_ids
from .synthetic import SyntheticSet, robot_condition
from .windows import OBS_STEPS, PRED_STEPS, ObservedWindows, Windows, make_windows

REGIMES = ("zero_shot", "mmd", "finetune")
MODELS = tuple(dr.ROLES)  # diffusion_predictor, jppd
SYNTHETIC_STEM = "synthetic"


class RegimeParams(BaseModel):
    """The regimes' own settings (table in the module docstring)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    mmd_lambda: float = Field(0.2, ge=0)
    mmd_rho_min: float = Field(0.5, ge=0, lt=1)
    mmd_samples: int = Field(512, ge=2)
    mmd_scales: tuple[float, ...] = (0.5, 1.0, 2.0)
    mmd_statistics: tuple[Literal["speed", "accel", "curvature", "pairwise"], ...] = STATISTICS
    real_pool: int = Field(20000, ge=2)
    robot_mask_rate: float = Field(0.15, ge=0, le=1)


def default_params(regime: str, **overrides: Any) -> dr.DiffusionRowParams:
    """``DiffusionRowParams`` of a regime: zero_shot = the real-only rows' budget; corrections 3000 steps at 1e-4."""
    check_regime(regime)
    base: dict[str, Any] = {} if regime == "zero_shot" else {"steps": 3000, "lr": 1e-4, "warmup": 100}
    return dr.DiffusionRowParams(**{**base, **overrides})


def check_regime(regime: str, model: str | None = None) -> None:
    if regime not in REGIMES:
        raise UserError(f"--regime {regime}: expected one of {', '.join(REGIMES)}")
    if model is not None and model not in dr.ROLES:
        raise UserError(f"--model {model}: expected one of {', '.join(dr.ROLES)}")


def parse_name(name: str) -> tuple[str, str]:
    """``'jppd@mmd'`` -> ('jppd', 'mmd'); UserError for anything else."""
    model, _, regime = name.partition("@")
    check_regime(regime, model)
    return model, regime


# --- training samples ------------------------------------------------------------------------------


def synthetic_fields(syn: SyntheticSet, model: str, cfg: Any,
                     chunk: int = 20000) -> tuple[dict[str, np.ndarray], np.ndarray]:
    """(FIELDS of one sample per synthetic window, robot present (W,) bool) for row ``model``.

    The participants go through ``diffusion_rows.build_samples`` exactly like real windows; for
    ``jppd`` the robot's ego features and target row are filled from the episode. Built in chunks
    of about ``chunk`` windows split between scenes (groups never span scenes), so the float64
    intermediates stay small (the full float32 set of 2000 episodes is over 1 GB).
    """
    obs = syn.windows.observed
    scene = np.asarray(obs.scene)
    starts = np.flatnonzero(np.concatenate([[True], scene[1:] != scene[:-1]]))  # windows are ordered by scene
    bounds, lo = [], 0
    for s0 in list(starts[1:]) + [obs.count]:
        if s0 - lo >= chunk or s0 == obs.count:
            bounds.append((lo, int(s0)))
            lo = int(s0)
    parts: dict[str, list[np.ndarray]] = {}
    for lo, hi in bounds:
        idx = np.arange(lo, hi)
        sub = ObservedWindows(obs.history[idx], tuple(obs.scene[lo:hi]), obs.frame[idx], obs.pid[idx], obs.dt)
        s = dr.build_samples(sub.history, dr.training_slots(sub, cfg.n_max), cfg, syn.windows.future[idx], sub.dt)
        f = s.fields
        if dr.ROLES[model] == "joint":
            # sample w is centred on window w; every member of a sample shares its episode and cycle
            ego, y0, mask = robot_condition(syn.robot.take(idx), s.rot, cfg.horizon, cfg.dt)
            f["ego"], f["y0"][:, 0], f["loss_mask"][:, 0] = ego, y0, mask
        for k, v in f.items():
            parts.setdefault(k, []).append(v if v.dtype == bool else v.astype(np.float32))
    robot_ok = np.full(obs.count, dr.ROLES[model] == "joint")
    return {k: np.concatenate(v) for k, v in parts.items()}, robot_ok


def real_fields(windows: Windows, cfg: Any) -> tuple[dict[str, np.ndarray], np.ndarray]:
    """(the real-only rows' training FIELDS, robot present = all False)."""
    f = dr.training_samples(windows, cfg)
    return f, np.zeros(len(f["ego"]), bool)


def real_statistics(train: Sequence[Recording], pool: int = 20000, seed: int = 0,
                    future: int = PRED_STEPS) -> dict[str, torch.Tensor]:
    """The four statistics of the training recordings' tracks (last observed + ``future`` steps), float32.

    Only ``train`` is read (the caller passes the split's training scenes, never its test scenes).
    """
    w = make_windows(list(train), OBS_STEPS if future == PRED_STEPS else 1, future)
    if w.observed.count == 0:
        raise UserError("mmd: the training scenes have no complete window")
    traj = np.concatenate([w.observed.history[:, -1:], w.future], axis=1)  # (W, K + 1, 2)
    stats = trajectory_statistics(torch.from_numpy(traj), w.observed.dt, groups=group_ids(w.observed))
    rng = np.random.default_rng(seed)
    return {k: subsample(v, pool, rng).float() for k, v in stats.items()}


def predicted_statistics(y0_hat: torch.Tensor, batch: dict[str, torch.Tensor], dt: float) -> dict[str, torch.Tensor]:
    """Statistics of the participants' predicted tracks: Y0_hat (B, A, K, 2) [m] canonical displacements.

    Each present slot's track = its last observed position (``agent_hist[:, :, -1]``) followed by
    that position + the displacements; pairwise distances within a sample (same frames).
    """
    valid = batch["valid"]  # (B, N)
    last = batch["agent_hist"][:, :, -1]  # (B, N, 2)
    pts = torch.cat([last[:, :, None], last[:, :, None] + y0_hat[:, 1:]], dim=2)  # (B, N, K + 1, 2)
    groups = torch.arange(valid.shape[0])[:, None].expand_as(valid)[valid].numpy()
    return trajectory_statistics(pts[valid], dt, groups=groups)


def pooled_scale(x: torch.Tensor, y: torch.Tensor, pairs: int = 4096, rng: np.random.Generator | None = None) -> float:
    """Median distance between values of the pooled, detached sets x (n,) and y (m,) (the median heuristic).

    Unlike the real set's spread alone, it grows with the gap between the two sets, so the kernel
    still pulls the generated values toward the real ones when they start far away (with a
    bandwidth much smaller than the gap the gradient of MMD^2 mostly spreads the generated set).
    Floored at 1e-3.
    """
    rng = rng if rng is not None else np.random.default_rng(0)
    v = torch.cat([x.detach().reshape(-1), y.detach().reshape(-1).to(x.dtype)])
    i, j = rng.integers(0, v.shape[0], (2, pairs))
    return max(float((v[torch.as_tensor(i)] - v[torch.as_tensor(j)]).abs().median()), 1e-3)


def statistics_mmd2(pred: dict[str, torch.Tensor], real: dict[str, torch.Tensor], names: Sequence[str],
                    scales: Sequence[float], samples: int, rng: np.random.Generator) -> dict[str, torch.Tensor]:
    """MMD^2 per statistic (``mmd.mmd2``) and their sum (``"total"``); bandwidths = scales x ``pooled_scale``.

    Each set is subsampled to ``samples`` values; a statistic with fewer than 2 values is skipped.
    """
    out: dict[str, torch.Tensor] = {}
    for name in names:
        x, y = subsample(pred[name], samples, rng), subsample(real[name], samples, rng)
        if x.shape[0] < 2 or y.shape[0] < 2:
            continue
        unit = pooled_scale(x, y, rng=rng)
        out[name] = mmd2(x, y.to(x.dtype), [s * unit for s in scales])
    out["total"] = torch.stack(list(out.values())).sum() if out else torch.zeros(())
    return out


# --- the loss ----------------------------------------------------------------------------------------


def regime_loss(model: JointModel, batch: dict[str, torch.Tensor], robot_ok: torch.Tensor, sigma: float,
                generator: torch.Generator, robot_mask_rate: float = 0.15,
                real_stats: dict[str, torch.Tensor] | None = None, rp: RegimeParams | None = None,
                rng: np.random.Generator | None = None) -> tuple[torch.Tensor, dict[str, float]]:
    """L_FM (+ lambda MMD^2 when ``real_stats``) of one batch; returns (loss, parts).

    robot_ok (B,) bool: the sample has a robot row (synthetic jppd). For the joint role the robot
    is encoded present where robot_ok and a uniform draw >= robot_mask_rate (the native draw);
    with robot_ok all False this is ``diffusion_rows.flow_matching_loss`` exactly (same draws).
    """
    rp = rp or RegimeParams()
    y0 = batch["y0"] / sigma
    b = y0.shape[0]
    draw = torch.rand(b, generator=generator)
    robot_valid = robot_ok & (draw >= robot_mask_rate) if model.cfg.role == "joint" else torch.zeros(b, dtype=torch.bool)
    enc = model.net.encode(batch, robot_valid)
    mask = batch["loss_mask"].float() * enc.valid[..., None].float()
    z = torch.randn(y0.shape, generator=generator)
    rho = torch.rand(b, generator=generator)
    y_t = flow.interpolate(y0, z, rho)
    v = model.net.denoise(y_t, rho, enc)
    l_fm = flow.flow_loss(v, y0, z, mask)
    parts = {"flow": float(l_fm.detach())}
    if real_stats is None or rp.mmd_lambda == 0:
        return l_fm, parts
    sel = rho >= rp.mmd_rho_min
    if int(sel.sum()) == 0:
        parts["mmd"] = float("nan")
        return l_fm, parts
    y0_hat = flow.clean_estimate(y_t, v, rho)[sel] * sigma  # metres
    sub = {k: t[sel] for k, t in batch.items() if k in ("valid", "agent_hist")}
    pred = predicted_statistics(y0_hat, sub, model.cfg.dt)
    m = statistics_mmd2(pred, real_stats, rp.mmd_statistics, rp.mmd_scales, rp.mmd_samples,
                        rng if rng is not None else np.random.default_rng(0))
    parts["mmd"] = float(m["total"].detach())
    parts.update({f"mmd_{k}": float(m[k].detach()) for k in STATISTICS if k in m})
    return l_fm + rp.mmd_lambda * m["total"], parts


# --- training ------------------------------------------------------------------------------------


def train_regime(model: str, regime: str, fields: dict[str, np.ndarray], robot_ok: np.ndarray,
                 params: dr.DiffusionRowParams, rp: RegimeParams | None = None, init: JointModel | None = None,
                 real_stats: dict[str, torch.Tensor] | None = None,
                 progress: Callable[[int, dict[str, float]], None] | None = None, log_every: int = 100,
                 resume: Callable[[], dict[str, Any] | None] | None = None,
                 save_state: Callable[[dict[str, Any]], None] | None = None,
                 state_every: int = 500) -> tuple[JointModel, list[dict[str, float]]]:
    """Train row ``model`` in ``regime`` on prepared samples for ``params.steps`` AdamW steps.

    Args:
        fields / robot_ok: ``synthetic_fields`` (zero_shot, mmd) or ``real_fields`` (finetune).
        init: the zero-shot model a correction starts from (its weights and sigma_data); None
            for zero_shot (random init, sigma from the samples).
        real_stats: ``real_statistics`` of the training scenes (mmd only).
        progress: progress(step, mean of each loss part over the last log_every steps).
        resume / save_state: as ``diffusion_rows.train_diffusion``.
    Returns:
        (the model in eval mode, the loss parts of every step).
    """
    check_regime(regime, model)
    rp = rp or RegimeParams()
    if (regime == "zero_shot") != (init is None):
        raise UserError(f"{regime}: " + ("starts from random weights" if regime == "zero_shot"
                                          else "starts from the zero-shot checkpoint; none given"))
    if (regime == "mmd") != (real_stats is not None):
        raise UserError(f"{regime}: real statistics are " + ("required" if regime == "mmd" else "not used"))
    if init is not None and init.cfg.role != dr.ROLES[model]:
        raise UserError(f"{regime}: the initial model is a {init.cfg.role} model; {model} needs {dr.ROLES[model]}")
    if len(fields["ego"]) == 0:
        raise UserError(f"{model}@{regime}: no training sample")
    torch.set_num_threads(params.threads)
    state = resume() if resume is not None else None
    if state:
        sigma = float(state["sigma"])
    else:
        sigma = init.cfg.sigma_data if init is not None else sigma_data(fields)
    torch.manual_seed(params.seed)
    net = JointModel(dr.model_config(model, params, sigma))
    if init is not None:
        net.load_state_dict(init.state_dict())
    n = len(fields["ego"])
    ok = torch.from_numpy(robot_ok)

    def batch_loss(rng: np.random.Generator, gen: torch.Generator, mmd_rng: np.random.Generator):
        idx = rng.integers(0, n, params.batch)
        return regime_loss(net, dr.tensors(fields, idx), ok[torch.from_numpy(idx)], sigma, gen, rp.robot_mask_rate,
                           real_stats, rp, mmd_rng)

    log = run_adamw(net, params, batch_loss, params.seed, state=state, extra_state={"sigma": sigma},
                    progress=progress, log_every=log_every, save_state=save_state, state_every=state_every)
    return net, log


# --- checkpoints ---------------------------------------------------------------------------------


def checkpoint_path(model: str, regime: str, train_scenes: Sequence[str] = (), directory: str | Path | None = None) -> Path:
    """``<dir>/<model>@zero_shot__synthetic.pt`` or ``<dir>/<model>@<regime>__<training scenes>.pt``."""
    check_regime(regime, model)
    scenes = [SYNTHETIC_STEM] if regime == "zero_shot" else list(train_scenes)
    return dr.checkpoint_path(f"{model}@{regime}", scenes, directory)


def zero_shot_path(model: str, directory: str | Path | None = None) -> Path:
    """``<directory>/<model>@zero_shot__synthetic.pt``, else the shipped folder's (it reads no real
    data, so the shipped one serves any data layout); the first when neither exists."""
    path = checkpoint_path(model, "zero_shot", (), directory)
    shipped = checkpoint_path(model, "zero_shot", (), None)
    return shipped if not path.is_file() and shipped.is_file() else path


def load_zero_shot(model: str, directory: str | Path | None = None) -> tuple[Path, JointModel, dict[str, Any]]:
    """The zero-shot checkpoint a correction starts from (``zero_shot_path``).

    Raises:
        CheckpointNeeded: missing (one line with the command that trains it).
    """
    path = zero_shot_path(model, directory)
    if not path.is_file():
        raise CheckpointNeeded(f"{model}@zero_shot", path, "no checkpoint (the corrections start from it)")
    net, _, meta = load_regime(path, model, "zero_shot")
    return path, net, meta


def load_regime(path: str | Path, model: str, regime: str) -> tuple[JointModel, dr.DiffusionRowParams, dict[str, Any]]:
    """``diffusion_rows.load_row`` (sha256, role, H, K, dt) plus the regime recorded in meta."""
    net, params, meta = dr.load_row(path, model)
    if meta.get("regime") != regime:
        raise UserError(f"{path}: a {meta.get('regime') or 'real-only'} checkpoint; expected {model}@{regime}")
    return net, params, meta


def save_regime(path: Path, model: str, regime: str, net: JointModel, params: dr.DiffusionRowParams,
                rp: RegimeParams, log: list[dict[str, float]], meta: dict[str, Any]) -> str:
    """Write the checkpoint pair with the regime's meta; return the sha256."""
    last = log[-100:]
    final = {k: float(np.nanmean([r.get(k, np.nan) for r in last])) for k in last[-1]} if last else {}
    full = {"regime": regime, "regime_params": rp.model_dump(), "steps": params.steps,
            "loss_terms": ["flow_matching"] + (["mmd"] if regime == "mmd" else []), "final_loss": final,
            "torch": str(torch.__version__), **meta}
    return dr.save_row(path, model, net, params, full)


def regime_factory(train: list[Recording], name: str, checkpoint_dir: str | Path | None = None) -> dr.DiffusionRow:
    """The protocol's row ``<model>@<regime>``: its checkpoint for these training scenes.

    zero_shot reads no real data, so its one checkpoint serves every split (``zero_shot_path``:
    the shipped one when ``checkpoint_dir`` has none); mmd and finetune must have been trained on
    exactly these training scenes (fingerprint).
    Raises:
        CheckpointNeeded: no checkpoint, or one of other data (one line with the command).
    """
    model, regime = parse_name(name)
    if regime == "zero_shot":
        path = zero_shot_path(model, checkpoint_dir)
    else:
        path = checkpoint_path(model, regime, [r.name for r in train], checkpoint_dir)
    scenes = ", ".join(sorted(r.name for r in train))
    if not path.is_file():
        what = "" if regime == "zero_shot" else f" for the training scenes {scenes}"
        raise CheckpointNeeded(name, path, f"no checkpoint{what}")
    net, params, meta = load_regime(path, model, regime)
    if regime != "zero_shot" and meta.get("train_fingerprint") != data_fingerprint(train):
        raise CheckpointNeeded(name, path, f"trained on different data than these training scenes ({scenes})")
    return dr.DiffusionRow(net, params.sampler_steps, params.method, params.threads)


def regime_models() -> dict[str, Callable[[list[Recording]], dr.DiffusionRow]]:
    """``{'<model>@<regime>': factory}`` for the protocol's registry (``models.MODELS``)."""
    def make(name: str) -> Callable[[list[Recording]], dr.DiffusionRow]:
        return lambda train: regime_factory(train, name)
    return {f"{m}@{r}": make(f"{m}@{r}") for m in MODELS for r in REGIMES}


def train_and_save_regime(model: str, regime: str, out_dir: str | Path | None = None, *,
                          synthetic: SyntheticSet | None = None, train: Sequence[Recording] = (),
                          params: dr.DiffusionRowParams | None = None, rp: RegimeParams | None = None,
                          progress: Callable[[int, dict[str, float]], None] | None = None,
                          **resumable: Any) -> tuple[Path, JointModel]:
    """Train ``model@regime`` and write its checkpoint into ``out_dir``.

    zero_shot needs ``synthetic``; mmd needs ``synthetic`` and the training recordings ``train``;
    finetune needs ``train``. mmd and finetune load ``<out_dir>/<model>@zero_shot__synthetic.pt``.
    """
    check_regime(regime, model)
    p = params or default_params(regime)
    rp = rp or RegimeParams()
    t0 = time.perf_counter()
    if regime in ("zero_shot", "mmd") and synthetic is None:
        raise UserError(f"{regime}: needs the synthetic episodes (--synthetic)")
    if regime in ("mmd", "finetune") and not train:
        raise UserError(f"{regime}: needs the split's training scenes")
    cfg = dr.model_config(model, p)
    init, zero_meta, zero_path = None, {}, None
    if regime != "zero_shot":
        zero_path, init, zero_meta = load_zero_shot(model, out_dir)
        if init.cfg.n_max != cfg.n_max or init.cfg.d_model != cfg.d_model or init.cfg.blocks != cfg.blocks \
                or init.cfg.heads != cfg.heads:
            raise UserError(f"{zero_path}: model size differs from the parameters of this run")
    meta: dict[str, Any] = {"train_scenes": sorted(r.name for r in train) if regime != "zero_shot" else [],
                            "train_fingerprint": data_fingerprint(train) if regime != "zero_shot" else None}
    real_stats = None
    if regime == "finetune":
        windows = make_windows(list(train), OBS_STEPS, PRED_STEPS)
        fields, robot_ok = real_fields(windows, cfg)
        meta["train_windows"] = windows.observed.count
    else:
        assert synthetic is not None
        fields, robot_ok = synthetic_fields(synthetic, model, cfg)
        meta.update(synthetic_fingerprint=synthetic.fingerprint, synthetic_episodes=synthetic.episodes,
                    synthetic_windows=synthetic.windows.observed.count)
        if regime == "mmd":
            real_stats = real_statistics(train, rp.real_pool, p.seed)
            meta["real_statistic_values"] = {k: int(v.shape[0]) for k, v in real_stats.items()}
    if zero_path is not None:
        meta.update(init_checkpoint=zero_path.name, init_sha256=sha256_of(zero_path),
                    init_synthetic_fingerprint=zero_meta.get("synthetic_fingerprint"))
    net, log = train_regime(model, regime, fields, robot_ok, p, rp, init, real_stats, progress, **resumable)
    path = checkpoint_path(model, regime, meta["train_scenes"], out_dir)
    meta["train_seconds"] = round(time.perf_counter() - t0, 1)
    save_regime(path, model, regime, net, p, rp, log, meta)
    return path, net


__all__ = ["MODELS", "REGIMES", "RegimeParams", "checkpoint_path", "default_params", "load_regime", "load_zero_shot",
           "parse_name", "predicted_statistics", "real_fields", "real_statistics", "regime_factory", "regime_loss",
           "regime_models", "save_regime", "zero_shot_path", "synthetic_fields", "train_and_save_regime", "train_regime"]
