"""The resumable training loop (CPU here; CUDA and torch DDP via torchrun where available).

State (model, optimiser, step, generators, log) is saved to ``work_dir/state.pt`` every
``checkpoint_every`` steps and at the end, atomically; a rerun of the same command resumes from
it and produces the same parameters as an uninterrupted run on the same machine and thread count.
Under ``torchrun`` (``WORLD_SIZE`` > 1) each rank draws its own batches (seed + rank), DDP averages
the gradients and rank 0 writes everything (gloo on CPU, nccl on CUDA).
"""

from __future__ import annotations

import json
import math
import os
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch

from jppd_core.errors import UserError
from jppd_joint.checkpoint import JointModel, load_checkpoint, save_checkpoint, sha256_of
from jppd_joint.safety_cost import CostWeights
from jppd_joint.training.config import TrainConfig
from jppd_joint.training.dataset import FIELDS, build_windows, sigma_data, stale_episodes, stall_windows
from jppd_joint.training.losses import LossWeights, joint_loss


def draw_probabilities(train_idx: np.ndarray, sizes: list[int], weights: tuple[float, ...] | None) -> np.ndarray | None:
    """(len(train_idx),) probability of drawing each training window: uniform within a data
    directory, each directory's share proportional to weight x its windows; None (uniform) without weights."""
    if weights is None:
        return None
    directory = np.searchsorted(np.cumsum(sizes), train_idx, side="right")  # windows are concatenated in order
    p = np.asarray(weights, float)[directory]
    return p / p.sum()


def _split(sizes: list[int], cfg: TrainConfig) -> tuple[np.ndarray, np.ndarray]:
    """Train / validation window indices: a fixed contiguous tail (whole episodes, roughly) of each
    data directory's ``sizes[d]`` windows, so every directory (base campaign, DAgger rounds) is held out."""
    train_idx, val_idx, start = [], [], 0
    for n in sizes:
        n_val = int(round(n * cfg.val_fraction))
        idx = np.arange(start, start + n)
        train_idx.append(idx[: n - n_val])
        val_idx.append(idx[n - n_val:])
        start += n
    return np.concatenate(train_idx), np.concatenate(val_idx)


def load_windows(cfg: TrainConfig, quiet: bool = False) -> tuple[dict[str, np.ndarray], list[int]]:
    """The windows of every data directory, concatenated in order; returns (windows, per-directory counts)."""
    parts = [build_windows(d, cfg.model.feature_spec(), cfg.stride, cfg.max_episodes, quiet=quiet,
                           drop_outcomes=cfg.drop_outcomes)
             for d in cfg.data_dirs()]
    sizes = [len(p["ego"]) for p in parts]
    if len(parts) == 1:
        return parts[0], sizes
    # field by field, freeing each directory's copy as it goes (the base campaign is GBs)
    return {f: np.concatenate([p.pop(f) for p in parts]) for f in list(parts[0])}, sizes


def initial_model(cfg: TrainConfig) -> JointModel:
    """The network of ``cfg.init_from`` (verified, loaded); UserError when its model config is not
    ``cfg.model`` (sigma_data aside, which the checkpoint brings)."""
    model, _ = load_checkpoint(cfg.init_from)
    theirs = model.cfg.model_dump(exclude={"sigma_data"})
    ours = cfg.model.model_dump(exclude={"sigma_data"})
    diff = [f"{cfg.init_from}: model.{k}: {theirs.get(k)!r} in the checkpoint; the config says {ours[k]!r}"
            for k in ours if theirs.get(k) != ours[k]]
    if diff:
        more = len(diff) - 5
        raise UserError(diff[:5] + ([f"and {more} more"] if more > 0 else []))
    return model


def _batch(windows: dict[str, np.ndarray], idx: np.ndarray, device: str) -> dict[str, torch.Tensor]:
    return {f: torch.from_numpy(np.ascontiguousarray(windows[f][idx])).to(device) for f in FIELDS}


def _lr(step: int, cfg: TrainConfig) -> float:
    if step < cfg.warmup:
        return cfg.lr * (step + 1) / cfg.warmup
    p = (step - cfg.warmup) / max(cfg.steps - cfg.warmup, 1)
    return cfg.lr * (0.1 + 0.9 * 0.5 * (1 + math.cos(math.pi * min(p, 1.0))))


def _dist() -> tuple[int, int]:
    world = int(os.environ.get("WORLD_SIZE", "1"))
    if world > 1 and not torch.distributed.is_initialized():
        backend = "nccl" if torch.cuda.is_available() else "gloo"
        torch.distributed.init_process_group(backend)
    rank = torch.distributed.get_rank() if world > 1 else 0
    return rank, world


def _save_state(path: Path, model: JointModel, opt: torch.optim.Optimizer, step: int,
                gen: torch.Generator, np_rng: np.random.Generator, log: list[dict[str, Any]], sigma: float) -> None:
    tmp = path.with_suffix(".tmp")
    torch.save({"model": model.state_dict(), "opt": opt.state_dict(), "step": step, "sigma": sigma,
                "gen": gen.get_state(), "np_rng": json.dumps(np_rng.bit_generator.state), "log": json.dumps(log)}, tmp)
    os.replace(tmp, path)


def check_data_simulator(cfg: TrainConfig) -> list[dict[str, Any]]:
    """Refuse data made on another simulator unless ``allow_stale_data``; then one log record per
    data directory with stale episodes.

    Raises:
        UserError: stale episodes and ``allow_stale_data`` off (one line per such directory).
    """
    from jppd_core.errors import UserError
    from jppd_core.sim import simulator_fingerprint

    problems, notes = [], []
    several = len(cfg.data_dirs()) > 1
    for data in cfg.data_dirs():
        stale, total, seen = stale_episodes(data)
        if not stale:
            continue
        what = (f"{data}/manifest.jsonl: {stale} of {total} episodes were made on simulator "
                f"{', '.join(seen)}, not this one ({simulator_fingerprint()})")
        problems.append(f"{what}; regenerate them with `jppd data generate`, or pass --allow-stale-data")
        if cfg.allow_stale_data:
            print(f"warning: {what}; training on them (--allow-stale-data)", file=sys.stderr)
        notes.append({"step": 0, **({"data": data} if several else {}),
                      "stale_data": {"episodes": stale, "of": total, "simulators": seen,
                                     "current": simulator_fingerprint()}})
    if problems and not cfg.allow_stale_data:
        raise UserError(problems)
    return notes


def train(cfg: TrainConfig, quiet: bool = False, stop_after: int | None = None) -> Path:
    """Train (or resume) and write ``cfg.output``. ``stop_after``: stop early at that step (tests).

    A config with ``distill`` distils a shortcut student instead (training/distill.py)."""
    if cfg.distill is not None:
        from jppd_joint.training.distill import distill

        return distill(cfg, quiet, stop_after)
    rank, world = _dist()
    device = "cuda" if torch.cuda.is_available() else "cpu"
    if cfg.threads:
        torch.set_num_threads(cfg.threads)
    work = Path(cfg.work_dir)
    work.mkdir(parents=True, exist_ok=True)
    stale_notes = check_data_simulator(cfg)
    windows, sizes = load_windows(cfg, quiet=quiet or rank > 0)
    train_idx, val_idx = _split(sizes, cfg)
    dropped = 0
    if cfg.drop_stalls_after_s is not None:  # from training only: the held-out windows stay comparable
        keep = ~stall_windows(windows, cfg.drop_stalls_after_s)[train_idx]
        dropped, train_idx = int((~keep).sum()), train_idx[keep]
    draw_p = draw_probabilities(train_idx, sizes, cfg.data_weights)
    state_path = work / "state.pt"
    torch.manual_seed(cfg.seed)
    resume = torch.load(state_path, map_location="cpu", weights_only=True) if state_path.is_file() else None
    init = initial_model(cfg) if cfg.init_from and not resume else None
    if resume:
        sigma = float(resume["sigma"])
    elif init is not None:
        sigma = init.cfg.sigma_data  # the fine-tuned network keeps its target scale
    else:
        sigma = sigma_data({f: windows[f][train_idx] for f in ("y0", "loss_mask")})
    model_cfg = cfg.model.model_copy(update={"sigma_data": sigma})
    model = JointModel(model_cfg).to(device)
    if init is not None:
        model.load_state_dict(init.state_dict())
    opt = torch.optim.AdamW(model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    gen = torch.Generator().manual_seed(cfg.seed * 1000 + rank)
    np_rng = np.random.default_rng(cfg.seed * 1000 + rank)
    log: list[dict[str, Any]] = list(stale_notes)
    step = 0
    if resume:
        model.load_state_dict(resume["model"])
        opt.load_state_dict(resume["opt"])
        step = int(resume["step"])
        gen.set_state(resume["gen"])
        np_rng.bit_generator.state = json.loads(resume["np_rng"])
        log = json.loads(resume["log"])
    step_fn = _LossModule(model, sigma, loss_w_of(cfg), CostWeights())
    if world > 1:  # DDP averages gradients across ranks in backward
        step_fn = torch.nn.parallel.DistributedDataParallel(step_fn, find_unused_parameters=True)
    loss_w, cost = loss_w_of(cfg), CostWeights()
    if rank == 0 and not quiet:
        n_par = sum(p.numel() for p in model.parameters())
        print(f"train: {len(train_idx)} windows ({len(val_idx)} held out, {dropped} stall windows left out), sigma_data {sigma:.3f} m, "
              f"{n_par} parameters, steps {step}->{cfg.steps}, world {world}", file=sys.stderr)
    t0, last = time.perf_counter(), step
    end = cfg.steps if stop_after is None else min(cfg.steps, stop_after)
    while step < end:
        model.train()
        if draw_p is None:  # the uniform stream of every run before data_weights
            idx = train_idx[np_rng.integers(0, len(train_idx), cfg.batch)]
        else:
            idx = train_idx[np_rng.choice(len(train_idx), cfg.batch, p=draw_p)]
        batch = _batch(windows, idx, device)
        for group in opt.param_groups:
            group["lr"] = _lr(step, cfg)
        loss, parts = step_fn(batch, gen)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(model.parameters(), 1.0)
        opt.step()
        step += 1
        if rank == 0 and (step % cfg.log_every == 0 or step == end):
            rec = {"step": step, "lr": _lr(step - 1, cfg), **{k: round(v, 5) for k, v in parts.items()}}
            if len(val_idx) and (step % (cfg.log_every * 10) == 0 or step == end):
                rec["val"] = round(validation_loss(model, windows, val_idx, sigma, loss_w, cost, device), 5)
            log.append(rec)
            if not quiet:
                rate = (time.perf_counter() - t0) / max(step - last, 1)
                eta = rate * (cfg.steps - step)
                print(f"\r[{'#' * int(30 * step / cfg.steps):<30}] {step}/{cfg.steps} loss {parts['loss']:.4f} "
                      f"fm {parts['main']:.4f} occ {parts['occ']:.3f} {rate * 1e3:.0f} ms/step eta {eta / 60:.1f} min",
                      end="", file=sys.stderr)
        if rank == 0 and (step % cfg.checkpoint_every == 0 or step == end):
            _save_state(state_path, model, opt, step, gen, np_rng, log, sigma)
            with open(work / "log.jsonl", "w") as f:
                f.writelines(json.dumps(r) + "\n" for r in log)
    if rank == 0:
        if not quiet:
            print(file=sys.stderr)
        _save_state(state_path, model, opt, step, gen, np_rng, log, sigma)
        write_curves(log, work)
        if step >= cfg.steps:
            meta = {"steps": step, "train_windows": int(len(train_idx)), "data": cfg.data,
                    "init_from": cfg.init_from and {"path": cfg.init_from, "sha256": sha256_of(cfg.init_from)},
                    "final": log[-1] if log else {}, "train_config": cfg.model_dump(mode="json")}
            save_checkpoint(cfg.output, model, meta)
    if world > 1:
        torch.distributed.barrier()
    return Path(cfg.output)


def loss_w_of(cfg: TrainConfig) -> LossWeights:
    return LossWeights(**cfg.loss.model_dump())


class _LossModule(torch.nn.Module):
    """The model with its loss as ``forward``, so DDP's gradient hooks see every call."""

    def __init__(self, model: JointModel, sigma: float, loss_w: LossWeights, cost: CostWeights):
        super().__init__()
        self.model, self.sigma, self.loss_w, self.cost = model, sigma, loss_w, cost

    def forward(self, batch: dict[str, torch.Tensor], gen: torch.Generator):
        return joint_loss(self.model, batch, self.sigma, self.loss_w, self.cost, gen)


@torch.no_grad()
def validation_loss(model: JointModel, windows, val_idx: np.ndarray, sigma: float, loss_w: LossWeights,
                    cost: CostWeights, device: str, batches: int = 4) -> float:
    """Mean flow/noise loss on held-out windows with a fixed generator (comparable across steps)."""
    model.eval()
    gen = torch.Generator().manual_seed(12345)
    vals = []
    for j in range(batches):
        idx = val_idx[j * 64:(j + 1) * 64]
        if not len(idx):
            break
        _, parts = joint_loss(model, _batch(windows, idx, device), sigma, loss_w, cost, gen)
        vals.append(parts["main"])
    return float(np.mean(vals)) if vals else float("nan")


def write_curves(log: list[dict[str, Any]], work: Path) -> None:
    """Loss curves as ``curves.png`` and a rerun recording ``curves.rrd`` (offline)."""
    log = [r for r in log if "main" in r]  # loss records only (not the stale-data note)
    if not log:
        return
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    steps = [r["step"] for r in log]
    fig, axes = plt.subplots(1, 3, figsize=(12, 3.2))
    axes[0].plot(steps, [r["main"] for r in log], label="train")
    val = [(r["step"], r["val"]) for r in log if "val" in r]
    if val:
        axes[0].plot(*zip(*val), "o-", label="validation")
    axes[0].set_title("flow / noise loss")
    axes[0].set_yscale("log")
    axes[0].legend()
    axes[1].plot(steps, [r["occ"] for r in log])
    axes[1].set_title("occupancy BCE")
    axes[2].plot(steps, [r["safe"] for r in log], label="U_safe")
    axes[2].plot(steps, [r["clf"] for r in log], label="CLF")
    axes[2].set_title("safety and CLF terms")
    axes[2].legend()
    for ax in axes:
        ax.set_xlabel("step")
    fig.tight_layout()
    fig.savefig(work / "curves.png", dpi=110)
    plt.close(fig)
    try:
        import rerun as rr

        rec = rr.RecordingStream("jppd_train")
        for r in log:
            rec.set_time("step", sequence=r["step"])
            for k in ("loss", "main", "occ", "safe", "clf"):
                rec.log(f"loss/{k}", rr.Scalars(r[k]))
        rec.save(str(work / "curves.rrd"))
    except Exception as exc:  # the PNG is the primary record; rerun is a convenience
        print(f"train: rerun curves not written ({exc})", file=sys.stderr)
