"""Social-LSTM predictor (Alahi et al., CVPR 2016) for the ETH/UCY protocol, with its checkpoints.

One LSTM per pedestrian (shared weights) reads backward-difference velocities; at every step a
social pooling grid sums the previous hidden states of the neighbours that fall in each cell of an
``grid_size`` x ``grid_size`` grid spanning ``neighbourhood_m`` metres centred on the pedestrian;
the output is a bivariate Gaussian over the next displacement. Neighbours are the other windows
of the same scene ending at the same frame (``ObservedWindows.neighbours``): they are rolled out
jointly, each sample of each group on its own.

Parameters (``SocialLSTMParams``):

| name | default | meaning |
|---|---|---|
| ``grid_size`` | 4 | N_o: pooling cells per side |
| ``neighbourhood_m`` | 4.0 | N_s [m]: side of the square pooling region centred on the pedestrian |
| ``embed_dim`` | 32 | width of the velocity and social-tensor embeddings (ReLU) |
| ``hidden_dim`` | 64 | LSTM hidden size |
| ``obs_steps`` / ``pred_steps`` | 8 / 12 | H observed, K predicted steps (training windows) |
| ``dt`` | 0.4 | [s] between annotated steps |
| ``steps`` | 3000 | Adam steps (the fixed training budget) |
| ``batch_windows`` | 256 | windows per step, drawn as whole groups (same scene and frame) |
| ``lr`` | 1e-3 | Adam learning rate |
| ``grad_clip`` | 1.0 | gradient-norm clip |
| ``rotate`` | true | random rotation of each training group (the model is translation invariant) |
| ``min_sigma`` | 0.01 | [m] floor of the Gaussian's standard deviations |
| ``seed`` | 0 | initialisation and batch-order seed |
| ``threads`` | 1 | ``torch.set_num_threads`` for training and prediction |

Checkpoint: ``<stem>.pt`` = ``torch.save`` of the state dict (loaded with ``weights_only=True``)
and ``<stem>.json`` = format, config, the ``.pt`` file's sha256, the training scene names and a
fingerprint of their rows. The stem is derived from the training scenes, so a checkpoint cannot be
used for a split whose training set differs (e.g. one that includes its test scene).
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch
from pydantic import BaseModel, ConfigDict, Field, ValidationError
from torch import nn
from torch.nn import functional as F

from jppd_core.checkpoints import checkpoint_dir
from jppd_core.errors import UserError
from jppd_core.sim.recorded import Recording
from jppd_joint.checkpoint import sha256_of

from .checkpoint_hint import CheckpointNeeded
from .sidecar import read_verified
from .windows import ObservedWindows, Windows, make_windows

FORMAT = "jppd-ethucy-social-lstm/1"
# JPPD_CHECKPOINT_DIR's jppd_ethucy/checkpoints if set, else the clone's (jppd_core.checkpoints)
DEFAULT_CHECKPOINT_DIR = checkpoint_dir("jppd_ethucy", Path(__file__).resolve().parent)
PREDICT_CHUNK = 8192  # rows (windows x samples) rolled out at once: bounds memory


class SocialLSTMParams(BaseModel):
    """Architecture and training budget of ``social_lstm`` (table in the module docstring)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    grid_size: int = Field(4, ge=1)
    neighbourhood_m: float = Field(4.0, gt=0)
    embed_dim: int = Field(32, ge=1)
    hidden_dim: int = Field(64, ge=1)
    obs_steps: int = Field(8, ge=2)
    pred_steps: int = Field(12, ge=1)
    dt: float = Field(0.4, gt=0)
    steps: int = Field(3000, ge=0)
    batch_windows: int = Field(256, ge=1)
    lr: float = Field(1e-3, gt=0)
    grad_clip: float = Field(1.0, gt=0)
    rotate: bool = True
    min_sigma: float = Field(0.01, gt=0)
    seed: int = 0
    threads: int = Field(1, ge=1)


class SocialLSTMNet(nn.Module):
    """The network: velocity embedding + social-tensor embedding -> LSTM cell -> 5 Gaussian params."""

    def __init__(self, p: SocialLSTMParams):
        super().__init__()
        self.p = p
        cells = p.grid_size * p.grid_size
        self.inp = nn.Linear(2, p.embed_dim)
        self.soc = nn.Linear(cells * p.hidden_dim, p.embed_dim)
        self.cell = nn.LSTMCell(2 * p.embed_dim, p.hidden_dim)
        self.out = nn.Linear(p.hidden_dim, 5)

    def pool(self, pos: torch.Tensor, h: torch.Tensor, pairs: tuple[torch.Tensor, torch.Tensor]) -> torch.Tensor:
        """Social tensor (B, C * hidden) of positions pos (B, 2) [m] and hidden states h (B, D).

        pairs: (i, j) index tensors (P,) of every ordered pair of distinct rows in one group; row j
        contributes h[j] to cell c of row i when j is inside i's neighbourhood.
        """
        p = self.p
        i, j = pairs
        cells = p.grid_size * p.grid_size
        rel = pos[j] - pos[i]  # (P, 2) [m]
        half = 0.5 * p.neighbourhood_m
        inside = (rel.abs() < half).all(-1)
        idx = torch.clamp(((rel + half) / (p.neighbourhood_m / p.grid_size)).floor().long(), 0, p.grid_size - 1)
        cell = idx[:, 0] * p.grid_size + idx[:, 1]
        target = (i * cells + cell)[inside]
        social = torch.zeros(pos.shape[0] * cells, h.shape[1], dtype=h.dtype)
        social = social.index_add(0, target, h[j[inside]])
        return social.reshape(pos.shape[0], cells * h.shape[1])

    def step(self, vel: torch.Tensor, pos: torch.Tensor, pairs: tuple[torch.Tensor, torch.Tensor],
             state: tuple[torch.Tensor, torch.Tensor]) -> tuple[torch.Tensor, tuple[torch.Tensor, torch.Tensor]]:
        """One step: vel (B, 2) [m/s], pos (B, 2) [m] -> raw Gaussian params (B, 5), new (h, c)."""
        social = self.pool(pos, state[0], pairs)
        x = torch.cat([F.relu(self.inp(vel)), F.relu(self.soc(social))], dim=-1)
        h, c = self.cell(x, state)
        return self.out(h), (h, c)

    def gaussian(self, raw: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """(mean (B, 2) [m], std (B, 2) [m], correlation (B,)) of the next displacement."""
        mu = raw[:, :2]
        sigma = self.p.min_sigma + F.softplus(raw[:, 2:4])
        rho = 0.95 * torch.tanh(raw[:, 4])  # bounded away from +-1: keeps the covariance invertible
        return mu, sigma, rho

    def zero_state(self, b: int) -> tuple[torch.Tensor, torch.Tensor]:
        z = torch.zeros(b, self.p.hidden_dim)
        return z, z.clone()


def bivariate_nll(mu: torch.Tensor, sigma: torch.Tensor, rho: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """(B,) negative log-likelihood of target (B, 2) under the bivariate Gaussian (mu, sigma, rho)."""
    z = (target - mu) / sigma
    one_m = 1.0 - rho**2
    q = (z[:, 0] ** 2 + z[:, 1] ** 2 - 2.0 * rho * z[:, 0] * z[:, 1]) / one_m
    return 0.5 * q + torch.log(sigma).sum(-1) + 0.5 * torch.log(one_m) + math.log(2.0 * math.pi)


def _velocities(pos: torch.Tensor, dt: float) -> torch.Tensor:
    """(B, T, 2) [m/s] backward differences of pos (B, T, 2); zero at the first step."""
    v = torch.zeros_like(pos)
    v[:, 1:] = (pos[:, 1:] - pos[:, :-1]) / dt
    return v


def group_pairs(group: np.ndarray) -> tuple[torch.Tensor, torch.Tensor]:
    """(i, j) int64 tensors (P,) of every ordered pair of distinct rows sharing a group id (B,)."""
    order = np.argsort(group, kind="stable")
    bounds = np.flatnonzero(np.diff(group[order])) + 1
    ii, jj = [], []
    for members in np.split(order, bounds):
        if len(members) > 1:
            a, b = np.meshgrid(members, members, indexing="ij")
            keep = a != b
            ii.append(a[keep])
            jj.append(b[keep])
    if not ii:
        return torch.zeros(0, dtype=torch.long), torch.zeros(0, dtype=torch.long)
    return torch.as_tensor(np.concatenate(ii)), torch.as_tensor(np.concatenate(jj))


def sequence_nll(net: SocialLSTMNet, pos: torch.Tensor, group: np.ndarray) -> torch.Tensor:
    """Mean NLL of every next displacement of pos (B, T, 2) [m], teacher forced (steps 1..T-2).

    Args:
        group: (B,) group id of each row; rows interact (social pooling) only within a group.
    """
    pairs = group_pairs(group)
    vel = _velocities(pos, net.p.dt)
    state = net.zero_state(pos.shape[0])
    losses = []
    for t in range(pos.shape[1] - 1):
        raw, state = net.step(vel[:, t], pos[:, t], pairs, state)
        if t >= 1:  # at t = 0 the input velocity is the zero placeholder
            mu, sigma, rho = net.gaussian(raw)
            losses.append(bivariate_nll(mu, sigma, rho, pos[:, t + 1] - pos[:, t]))
    return torch.stack(losses).mean()


def rollout(net: SocialLSTMNet, history: torch.Tensor, group: np.ndarray, horizon: int,
            noise: torch.Tensor | None) -> torch.Tensor:
    """(B, K, 2) [m] futures of history (B, H, 2): the Gaussian mean if noise is None, else samples.

    Args:
        noise: (K, B, 2) standard normals, one draw per predicted step (mapped through the
            Cholesky factor of each step's covariance).
        group: (B,) group id of each row (social pooling within a group only).
    """
    pairs = group_pairs(group)
    vel = _velocities(history, net.p.dt)
    state = net.zero_state(history.shape[0])
    for t in range(history.shape[1]):
        raw, state = net.step(vel[:, t], history[:, t], pairs, state)
    pos = history[:, -1]
    out = []
    for k in range(horizon):
        mu, sigma, rho = net.gaussian(raw)
        d = mu
        if noise is not None:
            z = noise[k]
            d = mu + torch.stack([sigma[:, 0] * z[:, 0],
                                  sigma[:, 1] * (rho * z[:, 0] + torch.sqrt(1.0 - rho**2) * z[:, 1])], dim=-1)
        pos = pos + d
        out.append(pos)
        if k + 1 < horizon:
            raw, state = net.step(d / net.p.dt, pos, pairs, state)
    return torch.stack(out, dim=1)


def group_ids(observed: ObservedWindows) -> np.ndarray:
    """(W,) int group of each window: windows of the same scene ending at the same frame share one."""
    keys = [(s, float(f)) for s, f in zip(observed.scene, observed.frame)]
    index: dict[tuple[str, float], int] = {}
    return np.array([index.setdefault(k, len(index)) for k in keys], dtype=np.int64)


class SocialLSTMPredictor:
    """A trained ``SocialLSTMNet`` behind the protocol's ``predict`` (sampling) and ``predict_mean``."""

    def __init__(self, net: SocialLSTMNet, mean_rollout: bool = False):
        self.net = net.eval()
        self.p = net.p
        self.mean_rollout = mean_rollout
        self.deterministic = mean_rollout

    def _chunks(self, groups: np.ndarray, rows_per_window: int) -> list[np.ndarray]:
        """Window indices split into chunks of whole groups, each ~PREDICT_CHUNK rows."""
        chunks, cur, size = [], [], 0
        order = np.argsort(groups, kind="stable")
        for members in np.split(order, np.flatnonzero(np.diff(groups[order])) + 1):
            if cur and size + len(members) * rows_per_window > PREDICT_CHUNK:
                chunks.append(np.concatenate(cur))
                cur, size = [], 0
            cur.append(members)
            size += len(members) * rows_per_window
        if cur:
            chunks.append(np.concatenate(cur))
        return chunks

    def predict(self, observed: ObservedWindows, samples: int, horizon: int,
                rng: np.random.Generator) -> np.ndarray:
        """(S, W, K, 2) [m]: S joint samples per group, or S copies of the mean rollout."""
        if self.mean_rollout:
            mean = self.predict_mean(observed, horizon)
            return np.broadcast_to(mean, (samples, *mean.shape)).copy()
        torch.set_num_threads(self.p.threads)
        w = observed.count
        out = np.zeros((samples, w, horizon, 2))
        groups = group_ids(observed)
        # One noise draw for every (step, sample, window), taken before chunking so that the
        # result does not depend on how windows are chunked.
        noise = rng.standard_normal((horizon, samples, w, 2))
        for idx in self._chunks(groups, samples):
            n = len(idx)
            hist = torch.as_tensor(observed.history[idx], dtype=torch.float32).repeat(samples, 1, 1)
            # Sample s of group g is its own scene: neighbours interact only within one sample.
            g = np.tile(groups[idx], samples) * samples + np.repeat(np.arange(samples), n)
            z = torch.as_tensor(noise[:, :, idx].reshape(horizon, samples * n, 2), dtype=torch.float32)
            with torch.no_grad():
                pred = rollout(self.net, hist, g, horizon, z)
            out[:, idx] = pred.reshape(samples, n, horizon, 2).double().numpy()
        return out

    def predict_mean(self, observed: ObservedWindows, horizon: int) -> np.ndarray:
        """(W, K, 2) [m] deterministic rollout feeding back the Gaussian means."""
        torch.set_num_threads(self.p.threads)
        groups = group_ids(observed)
        out = np.zeros((observed.count, horizon, 2))
        for idx in self._chunks(groups, 1):
            hist = torch.as_tensor(observed.history[idx], dtype=torch.float32)
            with torch.no_grad():
                out[idx] = rollout(self.net, hist, groups[idx], horizon, None).double().numpy()
        return out


def train_social_lstm(windows: Windows, params: SocialLSTMParams | None = None,
                      progress: Callable[[int, float], None] | None = None,
                      log_every: int = 100) -> tuple[SocialLSTMNet, list[float]]:
    """Train on ``windows`` (the training scenes' windows only) with Adam for ``params.steps`` steps.

    Args:
        windows: observed + future of the training scenes (H + K = obs_steps + pred_steps).
        progress: called as progress(step, mean loss of the last log_every steps).
    Returns:
        (the network in eval mode, the loss of every step).
    Raises:
        UserError: no training window, or windows of the wrong length.
    """
    p = params or SocialLSTMParams()
    obs = windows.observed
    if obs.count == 0:
        raise UserError("social_lstm: the training scenes have no complete window")
    if obs.history.shape[1] != p.obs_steps or windows.future.shape[1] != p.pred_steps:
        raise UserError(f"social_lstm: windows of {obs.history.shape[1]}+{windows.future.shape[1]} steps; "
                        f"expected {p.obs_steps}+{p.pred_steps}")
    torch.set_num_threads(p.threads)
    torch.manual_seed(p.seed)
    rng = np.random.default_rng(p.seed)
    net = SocialLSTMNet(p)
    opt = torch.optim.Adam(net.parameters(), lr=p.lr)
    full = np.concatenate([obs.history, windows.future], axis=1)  # (W, T, 2)
    groups = group_ids(obs)
    by_group = np.argsort(groups, kind="stable")
    members = np.split(by_group, np.flatnonzero(np.diff(groups[by_group])) + 1)
    order: list[int] = []
    losses: list[float] = []
    net.train()
    for step in range(p.steps):
        idx_list, size = [], 0
        while size < p.batch_windows:
            if not order:
                order = list(rng.permutation(len(members)))
            m = members[order.pop()]
            idx_list.append(m)
            size += len(m)
        idx = np.concatenate(idx_list)
        gid = np.repeat(np.arange(len(idx_list)), [len(m) for m in idx_list])
        pos = full[idx]
        # Centre each group on its mean last observed position: only relative positions matter
        # (the model is translation invariant), and rotation then keeps coordinates small.
        last = pos[:, p.obs_steps - 1]
        centre = np.stack([np.bincount(gid, last[:, d]) for d in range(2)], axis=1) / np.bincount(gid)[:, None]
        pos = pos - centre[gid][:, None]
        if p.rotate:
            a = rng.uniform(0.0, 2.0 * np.pi, len(idx_list))[gid]
            c, s = np.cos(a)[:, None], np.sin(a)[:, None]
            pos = np.stack([c * pos[..., 0] - s * pos[..., 1], s * pos[..., 0] + c * pos[..., 1]], axis=-1)
        loss = sequence_nll(net, torch.as_tensor(pos, dtype=torch.float32), gid)
        opt.zero_grad()
        loss.backward()
        nn.utils.clip_grad_norm_(net.parameters(), p.grad_clip)
        opt.step()
        losses.append(float(loss.detach()))
        if progress is not None and (step + 1) % log_every == 0:
            progress(step + 1, float(np.mean(losses[-log_every:])))
    return net.eval(), losses


# --- checkpoints -------------------------------------------------------------------------------


def data_fingerprint(recordings: Sequence[Recording]) -> str:
    """sha256 over the names and rows of recordings (order-independent)."""
    h = hashlib.sha256()
    for rec in sorted(recordings, key=lambda r: r.name):
        h.update(rec.name.encode())
        h.update(np.ascontiguousarray(rec.rows, dtype=np.float64).tobytes())
    return h.hexdigest()


def checkpoint_path(train_scenes: Sequence[str], directory: str | Path | None = None) -> Path:
    """``<directory>/social_lstm__<sorted training scenes joined by +>.pt`` (hashed when long)."""
    stem = "+".join(sorted(train_scenes))
    if len(stem) > 120 or not stem:
        stem = "h" + hashlib.sha256(stem.encode()).hexdigest()[:16]
    return Path(directory if directory is not None else DEFAULT_CHECKPOINT_DIR) / f"social_lstm__{stem}.pt"


def save_checkpoint(path: str | Path, net: SocialLSTMNet, meta: dict[str, Any]) -> str:
    """Write ``path`` (state dict) atomically and ``path.json`` (config, sha256, meta); return the sha256."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".pt.tmp")
    torch.save({k: v.detach().cpu().contiguous() for k, v in net.state_dict().items()}, tmp)
    os.replace(tmp, path)
    digest = sha256_of(path)
    side = {"format": FORMAT, "config": net.p.model_dump(), "sha256": digest, "meta": meta}
    path.with_suffix(".json").write_text(json.dumps(side, indent=2) + "\n")
    return digest


def load_checkpoint(path: str | Path) -> tuple[SocialLSTMNet, dict[str, Any]]:
    """Load and verify ``path`` + ``path.json``; UserError naming the file and the problem."""
    path = Path(path)
    side = path.with_suffix(".json")
    info, _ = read_verified(path, "social_lstm", {"format": FORMAT})
    try:
        params = SocialLSTMParams.model_validate(info.get("config"))
    except ValidationError as exc:
        raise UserError([f"{side}: config.{'.'.join(map(str, e['loc']))}: {e['msg']}" for e in exc.errors()]) from None
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # weights_only refuses anything but tensors and plain containers
        raise UserError(f"{path}: not a loadable weights-only checkpoint ({type(exc).__name__})") from None
    net = SocialLSTMNet(params)
    expected = net.state_dict()
    if not isinstance(state, dict) or set(state) != set(expected):
        raise UserError(f"{path}: state dict keys do not match the social_lstm network of {side.name}")
    for name, ref in expected.items():
        got = state[name]
        if not isinstance(got, torch.Tensor) or got.shape != ref.shape or not bool(torch.isfinite(got).all()):
            raise UserError(f"{path}: state_dict.{name}: missing, wrong shape or non-finite")
    net.load_state_dict(state)
    return net.eval(), dict(info.get("meta") or {})


def train_and_save(train: Sequence[Recording], out_dir: str | Path | None = None,
                   params: SocialLSTMParams | None = None,
                   progress: Callable[[int, float], None] | None = None) -> tuple[Path, SocialLSTMNet]:
    """Train on the training recordings' windows and write the checkpoint named after them."""
    p = params or SocialLSTMParams()
    t0 = time.perf_counter()
    windows = make_windows(list(train), p.obs_steps, p.pred_steps)
    net, losses = train_social_lstm(windows, p, progress)
    path = checkpoint_path([r.name for r in train], out_dir)
    meta = {"train_scenes": sorted(r.name for r in train), "train_fingerprint": data_fingerprint(train),
            "train_windows": windows.observed.count, "steps": p.steps,
            "final_loss": float(np.mean(losses[-100:])) if losses else None,
            "train_seconds": round(time.perf_counter() - t0, 1), "torch": torch.__version__}
    save_checkpoint(path, net, meta)
    return path, net


def social_lstm_factory(train: list[Recording], checkpoint_dir: str | Path | None = None,
                        mean_rollout: bool = False, train_if_missing: bool = False) -> SocialLSTMPredictor:
    """The protocol's ``social_lstm`` model: the checkpoint of exactly these training scenes.

    Raises:
        CheckpointNeeded: no checkpoint, or one trained on other data (one line with the command).
        UserError: a checkpoint that fails verification (naming the file).
    """
    path = checkpoint_path([r.name for r in train], checkpoint_dir)
    scenes = ", ".join(sorted(r.name for r in train))
    if not path.is_file():
        if not train_if_missing:
            raise CheckpointNeeded("social_lstm", path, f"no checkpoint for the training scenes {scenes}")
        train_and_save(train, path.parent)
    net, meta = load_checkpoint(path)
    if meta.get("train_fingerprint") != data_fingerprint(train):
        raise CheckpointNeeded("social_lstm", path, f"trained on different data than these training scenes ({scenes})")
    return SocialLSTMPredictor(net, mean_rollout)
