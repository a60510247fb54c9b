"""The JPPD model's two ETH/UCY rows, retrained at H = 8, K = 12, 0.4 s: ``diffusion_predictor`` and ``jppd``.

``diffusion_predictor`` is a ``predictor``-role model (BLADE stage 1); ``jppd`` is a ``joint``-role
model whose robot row is masked as absent in training and in sampling (there is no robot in these
recordings), so only its participant rows are generated. Same CDiT, flow matching and sampler as
the native models (``jppd_joint``).

Adapter (ETH/UCY windows -> the model's batch format, ``features.py`` layout):

- One sample = one group of co-present pedestrians (the windows of one scene ending at the same
  frame, ``social_lstm.group_ids``), up to ``n_max`` of them, in slots 0.. ordered by the distance
  of their last observed position to the sample's centre person (the centre is slot 0). Row 0 of
  the joint tensor is the robot: always absent (``robot_valid`` False, ``loss_mask`` False).
- Canonical frame, centred on the centre person: origin = its last observed position, x along its
  last backward-difference velocity ``(p[H-1] - p[H-2]) / dt``; when that speed is below
  ``MIN_HEADING_SPEED`` the heading is noise, so the axes stay the world's (rotation = identity).
  ``to_canonical`` / ``to_world`` are exact inverses (float64).
- Condition per slot: the history positions relative to the centre (H, 2) [m], all valid; features
  radius ``PEDESTRIAN_RADIUS`` (the recordings have none), the last backward-difference velocity
  [m/s], class ``pedestrian``. Ego features all zero (no robot, no goal). Static grid empty: the
  value ``features.build_condition`` gives without geometry (1.0 = clipped free distance).
- Target y0 (the native convention): each slot's displacements from its last observed position
  over the K future steps, canonical frame, metres.
- Training: every training window is the centre of one sample (with its ``n_max - 1`` nearest
  group members), so each pedestrian is seen as centre once per window. Prediction: per group,
  the first window not yet predicted becomes a centre with its ``n_max - 1`` nearest members;
  the sample's predictions are kept for the members not predicted by an earlier sample, until
  every window has one (groups of at most ``n_max``: one sample, centred on their first window).

Training (``train_diffusion``): the flow-matching term L_FM of ``training.losses.joint_loss`` only
(same random draws, same masked mean; ``flow_matching_loss`` equals ``joint_loss``'s ``main`` part
with the robot row absent, tested). The occupancy BCE, U_safe and CLF terms are off: all three
are about a robot (its path, its goal) and there is none. AdamW, the native warm-up + cosine
schedule (``training.loop._lr``), gradient-norm clip 1.0, ``sigma_data`` from the training
targets (``training.dataset.sigma_data``). Sampling: ``flow.sample``, 10 Euler steps (the native
planners' default), S samples per group, noise from the protocol's seeded generator.

Parameters (``DiffusionRowParams``):

| name | default | meaning |
|---|---|---|
| ``n_max`` | 12 | participant slots per sample |
| ``d_model`` / ``blocks`` / ``heads`` | 128 / 4 / 4 | CDiT size (the native default) |
| ``steps`` | ``DEFAULT_STEPS`` | AdamW steps (the fixed training budget, ~10 min at 1 thread) |
| ``batch`` | 64 | samples per step |
| ``lr`` / ``weight_decay`` / ``warmup`` | 3e-4 / 1e-4 / 200 | AdamW, linear warm-up then cosine to lr / 10 |
| ``sampler_steps`` / ``method`` | 10 / euler | flow-sampler network evaluations, ODE method |
| ``seed`` | 0 | initialisation, batch order and training noise |
| ``threads`` | 1 | ``torch.set_num_threads`` for training and prediction |

Checkpoint: ``<model>__<training scenes>.pt`` = a ``jppd_joint.checkpoint`` file (weights-only,
with its ``.pt.sha256``) and ``<same>.json`` = format, model, config, the ``.pt`` sha256, the
training scene names and the fingerprint of their rows (``social_lstm.data_fingerprint``).
"""

from __future__ import annotations

import hashlib
import json
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np
import torch
from pydantic import BaseModel, ConfigDict, Field, ValidationError

from jppd_core.checkpoints import checkpoint_dir
from jppd_core.errors import UserError
from jppd_core.sim.recorded import Recording
from jppd_joint import flow
from jppd_joint.checkpoint import JointModel, load_checkpoint, save_checkpoint
from jppd_joint.features import AGENT_FEATURES, CLASS_CODES, EGO_FEATURES, SDF_CLIP
from jppd_joint.model import Encoding
from jppd_joint.model_config import ModelConfig
from jppd_joint.training.dataset import sigma_data

from .social_lstm import data_fingerprint, group_ids
from .adamw_loop import run_adamw
from .checkpoint_hint import CheckpointNeeded
from .sidecar import read_verified
from .windows import OBS_STEPS, PRED_STEPS, ObservedWindows, Windows, backward_velocity, make_windows

FORMAT = "jppd-ethucy-diffusion/1"
ROLES: dict[str, Literal["predictor", "joint"]] = {"diffusion_predictor": "predictor", "jppd": "joint"}
# JPPD_CHECKPOINT_DIR's jppd_ethucy/checkpoints if set, else the clone's (jppd_core.checkpoints)
DEFAULT_CHECKPOINT_DIR = checkpoint_dir("jppd_ethucy", Path(__file__).resolve().parent)
DT = 0.4  # [s] between annotated steps
PEDESTRIAN_RADIUS = 0.25  # [m] the recordings give none; the replay's default body radius
MIN_HEADING_SPEED = 0.2  # [m/s] below this the last step's direction is annotation noise
DEFAULT_STEPS = 8000  # ~7-9 min per fold at 1 thread on the idle 2-core VM, from measured rates (docs/ethucy.md)
PREDICT_ROWS = 2048  # (sample x S) rows denoised at once: bounds memory


class DiffusionRowParams(BaseModel):
    """Model size, training budget and sampler of the two rows (table in the module docstring)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    n_max: int = Field(12, ge=1, le=64)
    d_model: int = Field(128, ge=8)
    blocks: int = Field(4, ge=1)
    heads: int = Field(4, ge=1)
    steps: int = Field(DEFAULT_STEPS, ge=0)
    batch: int = Field(64, ge=1)
    lr: float = Field(3e-4, gt=0)
    weight_decay: float = Field(1e-4, ge=0)
    warmup: int = Field(200, ge=0)
    sampler_steps: int = Field(10, ge=1, le=200)
    method: Literal["euler", "midpoint", "heun"] = "euler"
    seed: int = 0
    threads: int = Field(1, ge=1)


def model_config(model: str, params: DiffusionRowParams, sigma: float = 1.0) -> ModelConfig:
    """The ModelConfig of row ``model`` (H = 8, K = 12, dt = 0.4 s; role from ``ROLES``)."""
    if model not in ROLES:
        raise UserError(f"--model {model}: expected one of {', '.join(ROLES)}")
    return ModelConfig(n_max=params.n_max, history=OBS_STEPS, horizon=PRED_STEPS, dt=DT, d_model=params.d_model,
                       blocks=params.blocks, heads=params.heads, sigma_data=sigma, role=ROLES[model])


# --- the canonical frame -----------------------------------------------------------------------


def canonical_frames(centre_history: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """(origin (B, 2) [m], rotation (B, 2, 2)) of centre histories (B, H, 2) [m].

    ``rotation`` takes world vectors to the canonical frame (x along the last backward-difference
    velocity; identity below ``MIN_HEADING_SPEED``). Only observed positions are read.
    """
    v = backward_velocity(centre_history, dt)[:, -1]  # (B, 2) [m/s]
    ang = np.where(np.hypot(v[:, 0], v[:, 1]) >= MIN_HEADING_SPEED, np.arctan2(v[:, 1], v[:, 0]), 0.0)
    c, s = np.cos(ang), np.sin(ang)
    rot = np.stack([np.stack([c, s], -1), np.stack([-s, c], -1)], -2)
    return centre_history[:, -1].copy(), rot


def to_canonical(points: np.ndarray, origin: np.ndarray, rot: np.ndarray) -> np.ndarray:
    """World points (B, ..., 2) [m] -> canonical (B, ..., 2) of frames origin (B, 2), rot (B, 2, 2)."""
    shape = (points.shape[0],) + (1,) * (points.ndim - 2) + (2,)
    return rotate(points - origin.reshape(shape), rot)


def to_world(points: np.ndarray, origin: np.ndarray, rot: np.ndarray) -> np.ndarray:
    """Canonical points (B, ..., 2) [m] -> world; the inverse of ``to_canonical``."""
    shape = (points.shape[0],) + (1,) * (points.ndim - 2) + (2,)
    return rotate(points, np.swapaxes(rot, -1, -2)) + origin.reshape(shape)


def rotate(vectors: np.ndarray, rot: np.ndarray) -> np.ndarray:
    """rot[b] @ v for every vector v (B, ..., 2) of sample b; rot (B, 2, 2)."""
    return np.einsum("bij,b...j->b...i", rot, vectors)


# --- samples: groups -> slots --------------------------------------------------------------------


def _group_members(groups: np.ndarray) -> list[np.ndarray]:
    """Window indices of every group, groups in order of first appearance, members in window order."""
    order = np.argsort(groups, kind="stable")
    return np.split(order, np.flatnonzero(np.diff(groups[order])) + 1)


def _nearest(last: np.ndarray, members: np.ndarray, centre: int, n_max: int) -> np.ndarray:
    """Up to n_max window indices of ``members``: ``centre`` first, then by distance of last positions."""
    d = np.linalg.norm(last[members] - last[centre], axis=-1)
    d[members == centre] = -1.0  # the centre leads even when someone stands on the same spot
    return members[np.argsort(d, kind="stable")[:n_max]]


def training_slots(observed: ObservedWindows, n_max: int) -> np.ndarray:
    """(W, n_max) window index per slot (-1 empty): sample w is centred on window w."""
    last = observed.history[:, -1]
    out = np.full((observed.count, n_max), -1, np.int64)
    for members in _group_members(group_ids(observed)):
        for c in members:
            m = _nearest(last, members, int(c), n_max)
            out[c, : len(m)] = m
    return out


def prediction_slots(observed: ObservedWindows, n_max: int) -> tuple[np.ndarray, np.ndarray]:
    """(slots (B, n_max) window index or -1, keep (B, n_max) bool): every window kept exactly once.

    Per group: the first window not yet kept is a centre, its n_max - 1 nearest members fill the
    other slots, and the sample's predictions are kept for the members no earlier sample kept.
    """
    last = observed.history[:, -1]
    slots, keep = [], []
    for members in _group_members(group_ids(observed)):
        done: set[int] = set()
        for c in members:
            if int(c) in done:
                continue
            m = _nearest(last, members, int(c), n_max)
            row, k = np.full(n_max, -1, np.int64), np.zeros(n_max, bool)
            row[: len(m)] = m
            k[: len(m)] = [int(i) not in done for i in m]
            done.update(int(i) for i in m)
            slots.append(row)
            keep.append(k)
    if not slots:
        return np.zeros((0, n_max), np.int64), np.zeros((0, n_max), bool)
    return np.stack(slots), np.stack(keep)


@dataclass(frozen=True)
class SampleBatch:
    """B samples in the model's format (``training.dataset.FIELDS``) and their frames.

    fields: ego (B, 11), agent_hist (B, N, H, 2) [m], hist_valid (B, N, H), agent_feat (B, N, 7),
    valid (B, N), grid (B, G, G); with a future also y0 (B, N + 1, K, 2) [m] and loss_mask
    (B, N + 1, K), row 0 the (absent) robot. Canonical frame, float64 / bool.
    origin (B, 2) [m] and rot (B, 2, 2): the canonical frames; slots (B, N) window indices (-1 empty).
    """

    fields: dict[str, np.ndarray]
    origin: np.ndarray
    rot: np.ndarray
    slots: np.ndarray


def build_samples(history: np.ndarray, slots: np.ndarray, cfg: ModelConfig, future: np.ndarray | None = None,
                  dt: float = DT) -> SampleBatch:
    """Samples of windows history (W, H, 2) [m] (world) arranged by slots (B, n_max); future (W, K, 2) optional.

    The condition reads ``history`` only; ``future`` fills y0 and loss_mask alone.
    """
    b, n = slots.shape
    h = history.shape[1]
    if n != cfg.n_max or h != cfg.history:
        raise ValueError(f"slots of {n} and histories of {h} steps; the model has {cfg.n_max} and {cfg.history}")
    present = slots >= 0
    idx = np.where(present, slots, 0)
    origin, rot = canonical_frames(history[idx[:, 0]], dt)
    hist = to_canonical(history[idx], origin, rot) * present[..., None, None]  # (B, N, H, 2)
    vel = rotate(backward_velocity(history, dt)[:, -1][idx], rot)  # (B, N, 2)
    feat = np.zeros((b, n, AGENT_FEATURES))
    feat[..., 0] = PEDESTRIAN_RADIUS
    feat[..., 1:3] = vel
    feat[..., 3 + CLASS_CODES["pedestrian"]] = 1.0
    feat *= present[..., None]
    fields = {"ego": np.zeros((b, EGO_FEATURES)), "agent_hist": hist,
              "hist_valid": np.repeat(present[..., None], h, axis=-1), "agent_feat": feat, "valid": present.copy(),
              # no static geometry: what build_condition writes for an empty map (distance clipped, / clip)
              "grid": np.full((b, cfg.grid, cfg.grid), SDF_CLIP / SDF_CLIP)}
    if future is not None:
        k = future.shape[1]
        y0 = np.zeros((b, n + 1, k, 2))
        y0[:, 1:] = rotate(future[idx] - history[idx][:, :, -1:], rot) * present[..., None, None]
        mask = np.zeros((b, n + 1, k), bool)
        mask[:, 1:] = present[..., None]
        fields.update(y0=y0, loss_mask=mask)
    return SampleBatch(fields, origin, rot, slots)


def tensors(fields: dict[str, np.ndarray], idx: np.ndarray | None = None) -> dict[str, torch.Tensor]:
    """Float32 / bool tensors of the fields (rows ``idx`` when given)."""
    out = {}
    for k, v in fields.items():
        a = v if idx is None else v[idx]
        out[k] = torch.from_numpy(np.ascontiguousarray(a if a.dtype == bool else a.astype(np.float32, copy=False)))
    return out


# --- training --------------------------------------------------------------------------------------


def flow_matching_loss(model: JointModel, batch: dict[str, torch.Tensor], sigma: float,
                       generator: torch.Generator) -> torch.Tensor:
    """L_FM of ``training.losses.joint_loss`` with the robot row absent (the same draws in the same order).

    ``batch``: the FIELDS as tensors [m]. Only present participant (slot, step) entries count.
    """
    y0 = batch["y0"] / sigma
    b = y0.shape[0]
    torch.rand(b, generator=generator)  # joint_loss's robot-mask draw: kept so the streams stay aligned
    robot_valid = torch.zeros(b, dtype=torch.bool)
    enc = model.net.encode(batch, robot_valid)
    mask = batch["loss_mask"].float() * enc.valid[..., None].float()
    z = torch.randn(y0.shape, generator=generator)
    rho = torch.rand(b, generator=generator)
    v = model.net.denoise(flow.interpolate(y0, z, rho), rho, enc)
    return flow.flow_loss(v, y0, z, mask)


def training_samples(windows: Windows, cfg: ModelConfig) -> dict[str, np.ndarray]:
    """The FIELDS of one sample per training window (centred on it), float32 / bool."""
    obs = windows.observed
    s = build_samples(obs.history, training_slots(obs, cfg.n_max), cfg, windows.future, obs.dt)
    return {f: (v if v.dtype == bool else v.astype(np.float32)) for f, v in s.fields.items()}


def train_diffusion(windows: Windows, model: str, params: DiffusionRowParams | None = None,
                    progress: Callable[[int, float], None] | None = None, log_every: int = 100,
                    resume: Callable[[], dict[str, Any] | None] | None = None,
                    save_state: Callable[[dict[str, Any]], None] | None = None,
                    state_every: int = 500) -> tuple[JointModel, list[float]]:
    """Train row ``model`` on ``windows`` (the training scenes' only) for ``params.steps`` AdamW steps.

    Args:
        windows: observed + future of the training scenes (8 + 12 steps).
        progress: called as progress(step, mean loss of the last log_every steps).
        resume / save_state: optional resumable state (model, optimiser, step, generators, losses):
            ``resume()`` returns a saved state or None; ``save_state(state)`` every ``state_every``.
    Returns:
        (the model in eval mode, the L_FM of every step).
    Raises:
        UserError: no training window, or windows of the wrong length.
    """
    p = params or DiffusionRowParams()
    obs = windows.observed
    if obs.count == 0:
        raise UserError(f"{model}: the training scenes have no complete window")
    if obs.history.shape[1] != OBS_STEPS or windows.future.shape[1] != PRED_STEPS:
        raise UserError(f"{model}: windows of {obs.history.shape[1]}+{windows.future.shape[1]} steps; "
                        f"expected {OBS_STEPS}+{PRED_STEPS}")
    torch.set_num_threads(p.threads)
    data = training_samples(windows, model_config(model, p))
    state = resume() if resume is not None else None
    sigma = float(state["sigma"]) if state else sigma_data(data)
    torch.manual_seed(p.seed)
    net = JointModel(model_config(model, p, sigma))
    n = len(data["ego"])

    def batch_loss(rng: np.random.Generator, gen: torch.Generator, _mmd_rng: np.random.Generator):
        loss = flow_matching_loss(net, tensors(data, rng.integers(0, n, p.batch)), sigma, gen)
        return loss, {"flow": float(loss.detach())}

    shown = None if progress is None else (lambda step, means: progress(step, means["flow"]))
    log = run_adamw(net, p, batch_loss, p.seed, state=state, extra_state={"sigma": sigma}, progress=shown,
                    log_every=log_every, save_state=save_state, state_every=state_every)
    return net, [r["flow"] for r in log]


# --- prediction ------------------------------------------------------------------------------------


@torch.no_grad()
def sample_displacements(model: JointModel, fields: dict[str, torch.Tensor], z: torch.Tensor, steps: int = 10,
                         method: str = "euler") -> torch.Tensor:
    """(B, S, A, K, 2) [m] canonical displacements for noise z (B, S, A, K, 2), A = 1 + present slots.

    The robot row is encoded as absent for either role; rows beyond A - 1 slots are dropped
    before denoising (exact: tokens carry no slot index and absent rows are masked).
    """
    b, s, a, k, _ = z.shape
    net = model.net
    enc = net.encode(fields, torch.zeros(b, dtype=torch.bool))
    encm = Encoding(enc.global_, enc.agent[:, :a], enc.valid[:, :a]).repeat(s)
    attn = net.attention_valid(encm.valid)
    rho_t = torch.empty(b * s)

    def field(y: torch.Tensor, rho: float) -> torch.Tensor:
        return net.denoise(y, rho_t.fill_(rho), encm, attn)

    y = flow.sample(field, z.reshape(b * s, a, k, 2), steps, method)
    return (model.cfg.sigma_data * y).reshape(b, s, a, k, 2)


class DiffusionRow:
    """A trained row behind the protocol's ``predict``: S flow samples per group, world frame."""

    deterministic = False

    def __init__(self, model: JointModel, sampler_steps: int = 10, method: str = "euler", threads: int = 1):
        self.model = model.eval()
        self.cfg = model.cfg
        self.sampler_steps, self.method, self.threads = sampler_steps, method, threads

    def predict(self, observed: ObservedWindows, samples: int, horizon: int,
                rng: np.random.Generator) -> np.ndarray:
        """(S, W, K, 2) [m] futures of every window; noise drawn from ``rng`` sample by sample."""
        cfg = self.cfg
        if horizon > cfg.horizon:
            raise UserError(f"{cfg.role} model: trained for {cfg.horizon} steps; asked for {horizon}")
        if observed.history.shape[1] != cfg.history:
            raise UserError(f"{cfg.role} model: trained on {cfg.history} observed steps; "
                            f"got {observed.history.shape[1]}")
        if not math.isclose(observed.dt, cfg.dt):
            raise UserError(f"{cfg.role} model: trained at {cfg.dt} s between steps; the windows have {observed.dt} s")
        torch.set_num_threads(self.threads)
        slots, keep = prediction_slots(observed, cfg.n_max)
        batch = build_samples(observed.history, slots, cfg, dt=observed.dt)
        count = (slots >= 0).sum(1)
        # One draw per sample in sample order, before batching: the noise cannot depend on the batching.
        noise = [rng.standard_normal((samples, 1 + int(c), cfg.horizon, 2)) for c in count]
        out = np.full((samples, observed.count, horizon, 2), np.nan)
        for c in np.unique(count):  # samples with equal occupancy batch without padding
            members = np.flatnonzero(count == c)
            per = max(PREDICT_ROWS // samples, 1)
            for lo in range(0, len(members), per):
                idx = members[lo:lo + per]
                z = torch.from_numpy(np.stack([noise[i] for i in idx]).astype(np.float32))
                disp = sample_displacements(self.model, tensors(batch.fields, idx), z, self.sampler_steps,
                                            self.method).double().numpy()[:, :, 1:, :horizon]  # (b, S, c, K, 2)
                # displacements canonical -> world (rotation only); added to the world start positions
                world = rotate(np.swapaxes(disp, 1, 2), np.swapaxes(batch.rot[idx], -1, -2))  # (b, c, S, K, 2)
                for j, i in enumerate(idx):
                    win = slots[i, :c][keep[i, :c]]
                    start = observed.history[win, -1]  # (n, 2) [m] world, exact
                    out[:, win] = np.swapaxes(world[j, keep[i, :c]] + start[:, None, None], 0, 1)
        if np.isnan(out).any():  # every window belongs to exactly one kept slot
            raise RuntimeError("diffusion row: a window received no prediction")
        return out


# --- checkpoints -------------------------------------------------------------------------------


def checkpoint_path(model: str, train_scenes: Sequence[str], directory: str | Path | None = None) -> Path:
    """``<directory>/<model>__<sorted training scenes joined by +>.pt`` (hashed when long)."""
    stem = "+".join(sorted(train_scenes))
    if len(stem) > 120 or not stem:
        stem = "h" + hashlib.sha256(stem.encode()).hexdigest()[:16]
    return Path(directory if directory is not None else DEFAULT_CHECKPOINT_DIR) / f"{model}__{stem}.pt"


def save_row(path: str | Path, model_name: str, net: JointModel, params: DiffusionRowParams,
             meta: dict[str, Any]) -> str:
    """Write the weights (``jppd_joint.checkpoint`` format) and ``path.json``; return the sha256."""
    path = Path(path)
    digest = save_checkpoint(path, net, meta)
    side = {"format": FORMAT, "model": model_name, "config": net.cfg.model_dump(), "params": params.model_dump(),
            "sha256": digest, "meta": meta}
    path.with_suffix(".json").write_text(json.dumps(side, indent=2) + "\n")
    return digest


def load_row(path: str | Path, model_name: str) -> tuple[JointModel, DiffusionRowParams, dict[str, Any]]:
    """Load and verify ``path`` + ``path.json`` for row ``model_name``; UserError naming the problem."""
    path = Path(path)
    side = path.with_suffix(".json")
    info, digest = read_verified(path, model_name, {"format": FORMAT, "model": model_name})
    try:
        params = DiffusionRowParams.model_validate(info.get("params"))
    except ValidationError as exc:
        raise UserError([f"{side}: params.{'.'.join(map(str, e['loc']))}: {e['msg']}" for e in exc.errors()]) from None
    net, _ = load_checkpoint(path, expect_sha256=digest)  # weights only, shapes, finiteness
    cfg = net.cfg
    fits = (cfg.role, cfg.history, cfg.horizon) == (ROLES[model_name], OBS_STEPS, PRED_STEPS)
    if not fits or not math.isclose(cfg.dt, DT):
        raise UserError(f"{path}: a {cfg.role} model at H {cfg.history}, K {cfg.horizon}, dt {cfg.dt} s; "
                        f"{model_name} needs {ROLES[model_name]} at H {OBS_STEPS}, K {PRED_STEPS}, dt {DT} s")
    return net, params, dict(info.get("meta") or {})


def train_and_save(model: str, train: Sequence[Recording], out_dir: str | Path | None = None,
                   params: DiffusionRowParams | None = None,
                   progress: Callable[[int, float], None] | None = None, **resumable: Any) -> tuple[Path, JointModel]:
    """Train row ``model`` on the training recordings' windows and write the checkpoint named after them."""
    p = params or DiffusionRowParams()
    t0 = time.perf_counter()
    windows = make_windows(list(train), OBS_STEPS, PRED_STEPS)
    net, losses = train_diffusion(windows, model, p, progress, **resumable)
    path = checkpoint_path(model, [r.name for r in train], out_dir)
    meta = {"train_scenes": sorted(r.name for r in train), "train_fingerprint": data_fingerprint(train),
            "train_windows": windows.observed.count, "steps": p.steps, "loss_terms": ["flow_matching"],
            "final_loss": float(np.mean(losses[-100:])) if losses else None,
            "train_seconds": round(time.perf_counter() - t0, 1), "torch": str(torch.__version__)}
    save_row(path, model, net, p, meta)
    return path, net


def diffusion_factory(train: list[Recording], model: str, checkpoint_dir: str | Path | None = None,
                      train_if_missing: bool = False) -> DiffusionRow:
    """The protocol's row ``model``: the checkpoint of exactly these training scenes.

    Raises:
        CheckpointNeeded: no checkpoint, or one trained on other data (one line with the command).
        UserError: a checkpoint that fails verification (naming the file).
    """
    path = checkpoint_path(model, [r.name for r in train], checkpoint_dir)
    scenes = ", ".join(sorted(r.name for r in train))
    if not path.is_file():
        if not train_if_missing:
            raise CheckpointNeeded(model, path, f"no checkpoint for the training scenes {scenes}")
        train_and_save(model, train, path.parent)
    net, params, meta = load_row(path, model)
    if meta.get("train_fingerprint") != data_fingerprint(train):
        raise CheckpointNeeded(model, path, f"trained on different data than these training scenes ({scenes})")
    return DiffusionRow(net, params.sampler_steps, params.method, params.threads)


__all__ = ["DEFAULT_CHECKPOINT_DIR", "ROLES", "DiffusionRow", "DiffusionRowParams", "SampleBatch",
           "build_samples", "canonical_frames", "checkpoint_path", "diffusion_factory", "flow_matching_loss",
           "load_row", "model_config", "prediction_slots", "sample_displacements", "save_row", "to_canonical",
           "to_world", "train_and_save", "train_diffusion", "training_samples", "training_slots"]
