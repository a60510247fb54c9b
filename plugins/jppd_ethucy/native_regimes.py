"""The closed-loop JPPD planner under the three training regimes (issue 7, item 4).

The closed-loop replay runs the *native* JPPD model (0.1 s control period, H = 8, K = 16, the
robot at the origin of the canonical frame, ``jppd_joint.features``), not the protocol's
0.4 s rows of ``regimes``. Its three regimes:

| regime | checkpoint | data | loss | starts from |
|---|---|---|---|---|
| ``zero_shot`` | the shipped ``jppd.pt`` | synthetic episodes only | the native joint loss | (it is the native training) |
| ``mmd`` | ``jppd_native@mmd__<training scenes>.pt`` | synthetic windows + unlabelled real track statistics | joint loss + lambda MMD^2 | ``jppd.pt`` |
| ``finetune`` | ``jppd_native@finetune__<training scenes>.pt`` | synthetic windows + real windows, half of each batch | joint loss | ``jppd.pt`` |

- **Real windows** (``real_windows``): the recordings of the split's *training* scenes
  (never its test scenes) are interpolated to the control period exactly as the simulator
  replays them (``RecordedStreams``: linear between annotations, the segment's slope as
  velocity). Each recorded person in turn stands in for the robot (the "ego": the canonical
  frame's origin and heading, its velocity in the ego features, its last recorded position as
  the goal; radius, speed limit and base of ``NATIVE_ROBOT``, the replay's robot), one window
  every ``EGO_STRIDE`` cycles; everybody else present is a participant, built by
  ``training.dataset.episode_windows`` as for a simulated episode. The robot row is never
  imitated (``loss_mask[:, 0]`` False, so no flow, safety or CLF term on it): a pedestrian is not
  the robot. Windows in the first H - 1 cycles of an ego's track are dropped (the others'
  histories would be cut at the track's start).
- **MMD** (``mmd_term``): the statistics (``mmd.trajectory_statistics``) of the participant
  rows of the one-step clean estimate, taken at the annotation rate (every 4th step: the current
  position and 0.4, 0.8, 1.2, 1.6 s), against those of 5-frame windows of the real training
  tracks, on the samples with ``rho >= mmd_rho_min``; bandwidths and weighting as
  ``regimes.statistics_mmd2``. At 0.1 s the interpolated real tracks would have zero
  acceleration between annotations, which is an artefact of the interpolation, not walking.
- Budget: ``NativeParams`` (3000 AdamW steps, lr 1e-4, warm-up 100, batch 64).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch
from pydantic import BaseModel, ConfigDict, Field

from jppd_core.errors import UserError
from jppd_core.sim.recorded import RecordedStreams, Recording
from jppd_joint.checkpoint import JointModel, load_checkpoint, save_checkpoint, sha256_of
from jppd_joint.features import CLASS_CODES, FeatureSpec
from jppd_joint.planner import resolve_checkpoint
from jppd_joint.safety_cost import CostWeights
from jppd_joint.training.dataset import FIELDS, episode_windows
from jppd_joint.training.losses import LossWeights, joint_loss

from . import diffusion_rows as dr
from .adamw_loop import run_adamw
from .checkpoint_hint import CheckpointNeeded
from .regimes import REGIMES, RegimeParams, predicted_statistics, real_statistics, statistics_mmd2
from .social_lstm import data_fingerprint

NATIVE_ROBOT = {"radius": 0.2, "max_speed": 1.0, "holonomic": True}  # scenarios/ethucy_replay.yaml's robot
PERSON_RADIUS = 0.25  # [m] every recorded person (as in the replay scenario)
EGO_STRIDE = 4  # [cycles] between two windows of one ego: one per annotation at 0.1 s
ANNOTATION_STEPS = 4  # control cycles per annotation period (0.4 s / 0.1 s)
BASE_CHECKPOINT = "jppd.pt"  # the shipped native model: trained on synthetic episodes only
STEM = "jppd_native"


class NativeParams(BaseModel):
    """Budget and weights of a native correction run."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    steps: int = Field(3000, ge=1)
    batch: int = Field(64, ge=2)
    lr: float = Field(1e-4, gt=0)
    warmup: int = Field(100, ge=0)
    weight_decay: float = Field(1e-4, ge=0)
    real_share: float = Field(0.5, gt=0, lt=1)  # finetune: real windows per batch
    mmd: RegimeParams = RegimeParams()  # the MMD settings of the protocol's regime (its robot_mask_rate unused)
    seed: int = 0
    threads: int = Field(1, ge=1)


# --- real windows ----------------------------------------------------------------------------------


def resample(recording: Recording, dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The recording on a dt [s] grid from its first to its last annotation, as the simulator replays it.

    Returns: positions (T, P, 2) [m], velocities (T, P, 2) [m/s], active (T, P) bool, P = tracks.
    """
    streams = RecordedStreams(recording.tracks, recording.seconds_per_frame, start_time=0.0)
    t_first = float(streams.first.min())
    times = t_first + dt * np.arange(int(np.floor((float(streams.last.max()) - t_first) / dt + 1e-6)) + 1)
    n_t, n_p = len(times), streams.count
    pos, vel = np.zeros((n_t, n_p, 2)), np.zeros((n_t, n_p, 2))
    act = np.zeros((n_t, n_p), bool)
    for i, (tr, ts) in enumerate(zip(streams.tracks, streams.times)):
        on = (times >= ts[0] - 1e-9) & (times <= ts[-1] + 1e-9)
        t = times[on]
        act[on, i] = True
        pos[on, i, 0] = np.interp(t, ts, tr.positions[:, 0])
        pos[on, i, 1] = np.interp(t, ts, tr.positions[:, 1])
        if len(ts) > 1:  # the slope of the segment t lies in (the one starting at t at a knot);
            # zero at the first and last annotation, as RecordedStreams.state reports it
            k = np.clip(np.searchsorted(ts, t + 1e-9, side="right") - 1, 0, len(ts) - 2)
            inner = (t > ts[0]) & (t < ts[-1])
            slope = (tr.positions[k + 1] - tr.positions[k]) / (ts[k + 1] - ts[k])[:, None]
            vel[np.flatnonzero(on), i] = np.where(inner[:, None], slope, 0.0)
    return pos, vel, act


def real_windows(recordings: Sequence[Recording], spec: FeatureSpec, stride: int = EGO_STRIDE) -> dict[str, np.ndarray]:
    """Native training FIELDS of the recordings, each person in turn as the ego (module docstring)."""
    parts: dict[str, list[np.ndarray]] = {f: [] for f in FIELDS}
    for rec in recordings:
        pos, vel, act = resample(rec, spec.dt)
        for ego in range(pos.shape[1]):
            span = np.flatnonzero(act[:, ego])
            if len(span) < spec.history + spec.horizon + 1:
                continue
            cyc = slice(span[0], span[-1] + 1)
            others = np.flatnonzero(act[cyc].any(axis=0) & (np.arange(pos.shape[1]) != ego))
            v = vel[cyc, ego]
            ep = {"robot_pos": pos[cyc, ego], "robot_vel": v, "robot_heading": np.arctan2(v[:, 1], v[:, 0]),
                  "part_pos": pos[cyc][:, others], "part_vel": vel[cyc][:, others],
                  "part_active": act[cyc][:, others], "part_visible": act[cyc][:, others],
                  "part_radii": np.full(len(others), PERSON_RADIUS),
                  "part_class": np.full(len(others), CLASS_CODES["pedestrian"]),
                  "goal": pos[span[-1], ego], "robot_radius": NATIVE_ROBOT["radius"],
                  "max_speed": NATIVE_ROBOT["max_speed"], "holonomic": NATIVE_ROBOT["holonomic"],
                  "static_segments": np.zeros((0, 2, 2)), "static_discs": np.zeros((0, 3))}
            w = episode_windows(ep, spec, stride)
            if not w:
                continue
            keep = np.arange(0, len(w["ego"]) * stride, stride) >= spec.history - 1
            for f in FIELDS:
                parts[f].append(w[f][keep])
    if sum(len(w) for w in parts["ego"]) == 0:  # also when no track was long enough at all
        raise UserError("native regimes: the training scenes have no track long enough for a window")
    out = {f: np.concatenate(v) for f, v in parts.items()}
    out["loss_mask"][:, 0] = False  # a pedestrian is not the robot: its row is never imitated
    return out


def mmd_term(y0_hat: torch.Tensor, rho: torch.Tensor, batch: dict[str, torch.Tensor], sigma: float, dt: float,
             real: dict[str, torch.Tensor], p: RegimeParams, rng: np.random.Generator) -> dict[str, torch.Tensor] | None:
    """MMD^2 of the participant rows' statistics at the annotation rate (None: no sample with rho high enough).

    ``real``: ``regimes.real_statistics(train, future=ANNOTATION_STEPS)`` (5-frame windows, 1.6 s).
    """
    sel = rho >= p.mmd_rho_min
    if int(sel.sum()) == 0:
        return None
    step = ANNOTATION_STEPS
    coarse = y0_hat[sel][:, :, step - 1::step] * sigma  # (B', A, K / 4, 2) [m]
    sub = {k: batch[k][sel] for k in ("valid", "agent_hist")}
    pred = predicted_statistics(coarse, sub, dt * step)
    return statistics_mmd2(pred, real, p.mmd_statistics, p.mmd_scales, p.mmd_samples, rng)


# --- training --------------------------------------------------------------------------------------


def _tensors(fields: dict[str, np.ndarray], idx: np.ndarray) -> dict[str, torch.Tensor]:
    return {f: torch.from_numpy(np.ascontiguousarray(fields[f][idx])) for f in FIELDS}


def _cat(a: dict[str, torch.Tensor], b: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    return {f: torch.cat([a[f], b[f]]) for f in FIELDS}


def train_native(regime: str, base: JointModel, synthetic: dict[str, np.ndarray], p: NativeParams, *,
                 real: dict[str, np.ndarray] | None = None, real_stats: dict[str, torch.Tensor] | None = None,
                 progress: Callable[[int, dict[str, float]], None] | None = None, log_every: int = 100,
                 resume: Callable[[], dict[str, Any] | None] | None = None,
                 save_state: Callable[[dict[str, Any]], None] | None = None,
                 state_every: int = 500) -> tuple[JointModel, list[dict[str, float]]]:
    """Correct the native model ``base`` in ``regime`` (mmd: ``real_stats``; finetune: ``real``).

    Each step draws a batch of synthetic windows (finetune: ``real_share`` of it real windows
    instead) and takes one AdamW step on the native ``joint_loss`` (+ ``mmd_lambda`` x MMD^2).
    The same seed and data give the same weights; resumable through ``resume`` / ``save_state``.
    """
    if regime not in ("mmd", "finetune"):
        raise UserError(f"native regime {regime}: only mmd and finetune are trained (zero_shot is {BASE_CHECKPOINT})")
    if (regime == "mmd") != (real_stats is not None) or (regime == "finetune") != (real is not None):
        raise UserError(f"native {regime}: " + ("needs the real statistics" if regime == "mmd" else "needs real windows"))
    torch.set_num_threads(p.threads)
    sigma = base.cfg.sigma_data
    net = JointModel(base.cfg)
    net.load_state_dict(base.state_dict())
    weights, cost = LossWeights(), CostWeights()
    n_syn = len(synthetic["ego"])
    n_real = max(1, round(p.batch * p.real_share)) if real is not None else 0

    def batch_loss(rng: np.random.Generator, gen: torch.Generator, mmd_rng: np.random.Generator):
        batch = _tensors(synthetic, rng.integers(0, n_syn, p.batch - n_real))
        if real is not None:
            batch = _cat(batch, _tensors(real, rng.integers(0, len(real["ego"]), n_real)))
        extras: dict[str, torch.Tensor] = {}
        loss, parts = joint_loss(net, batch, sigma, weights, cost, gen, extras)
        if real_stats is not None and p.mmd.mmd_lambda > 0:
            m = mmd_term(extras["y0_hat"], extras["rho"], batch, sigma, net.cfg.dt, real_stats, p.mmd, mmd_rng)
            if m is not None:
                loss = loss + p.mmd.mmd_lambda * m["total"]
                parts["mmd"] = float(m["total"].detach())
        return loss, parts

    state = resume() if resume is not None else None
    log = run_adamw(net, p, batch_loss, p.seed, state=state, progress=progress, log_every=log_every,
                    save_state=save_state, state_every=state_every)
    return net, log


# --- checkpoints -----------------------------------------------------------------------------------


def checkpoint_path(regime: str, train_scenes: Sequence[str], directory: str | Path | None = None) -> Path:
    """The native planner checkpoint of ``regime``: the shipped ``jppd.pt`` for zero_shot."""
    if regime not in REGIMES:
        raise UserError(f"jppd@{regime}: expected one of {', '.join(REGIMES)}")
    if regime == "zero_shot":
        return resolve_checkpoint(BASE_CHECKPOINT)
    return dr.checkpoint_path(f"{STEM}@{regime}", train_scenes, directory)


def planner_checkpoint(regime: str, train: Sequence[Recording], directory: str | Path | None = None) -> Path:
    """The checkpoint the replay's ``jppd@<regime>`` planner loads.

    Raises:
        CheckpointNeeded: missing or of other data (one line with the command that trains it).
    """
    path = checkpoint_path(regime, [r.name for r in train], directory)
    if regime == "zero_shot":
        return path
    if not path.is_file():
        raise CheckpointNeeded(f"{STEM}@{regime}", path, "no checkpoint")
    _, meta = load_checkpoint(path)
    if meta.get("regime") != regime or meta.get("train_fingerprint") != data_fingerprint(train):
        raise CheckpointNeeded(f"{STEM}@{regime}", path, "not a checkpoint of this regime and these training scenes")
    return path


def train_and_save(regime: str, train: Sequence[Recording], synthetic: dict[str, np.ndarray], synthetic_tag: str,
                   out_dir: str | Path | None = None, p: NativeParams | None = None,
                   **kwargs: Any) -> tuple[Path, JointModel]:
    """Train ``jppd@regime`` (native) on the split's training recordings and write its checkpoint."""
    p = p or NativeParams()
    t0 = time.perf_counter()
    base_path = resolve_checkpoint(BASE_CHECKPOINT)
    base, _ = load_checkpoint(base_path)
    spec = base.cfg.feature_spec()
    meta: dict[str, Any] = {"regime": regime, "params": p.model_dump(), "train_scenes": sorted(r.name for r in train),
                            "train_fingerprint": data_fingerprint(train), "synthetic": synthetic_tag,
                            "synthetic_windows": len(synthetic["ego"]), "init_checkpoint": base_path.name,
                            "init_sha256": sha256_of(base_path), "torch": str(torch.__version__)}
    real = stats = None
    if regime == "finetune":
        real = real_windows(train, spec)
        meta["real_windows"] = len(real["ego"])
    else:
        stats = real_statistics(train, p.mmd.real_pool, p.seed, future=ANNOTATION_STEPS)
        meta["real_statistic_values"] = {k: int(v.shape[0]) for k, v in stats.items()}
    net, log = train_native(regime, base, synthetic, p, real=real, real_stats=stats, **kwargs)
    last = log[-100:]
    meta["final_loss"] = {k: float(np.nanmean([r.get(k, np.nan) for r in last])) for k in last[-1]}
    meta["train_seconds"] = round(time.perf_counter() - t0, 1)
    path = checkpoint_path(regime, meta["train_scenes"], out_dir)
    save_checkpoint(path, net, meta)
    return path, net


__all__ = ["NATIVE_ROBOT", "NativeParams", "checkpoint_path", "mmd_term", "planner_checkpoint",
           "real_windows", "resample", "train_and_save", "train_native"]
