"""Few-step distillation of a flow-matching JPPD teacher into a shortcut model (``distill:`` key).

``jppd train configs/distill_jppd.yaml``: the student is the teacher's network with one more input,
the step size d (``ModelConfig.shortcut``; its embedding starts at zero, so the student starts as
the teacher). It learns the teacher's mean field over a jump: at a state Y_rho and d = 1 / S for
each step count S in ``levels`` (rho on that sampler's grid j / S), the target is

    u*(Y_rho, rho, d) = (Phi_teacher(Y_rho; rho -> rho + d) - Y_rho) / d

with Phi_teacher ``ceil(teacher_steps d)`` Euler steps of the teacher (teacher_steps 10: the
reference; a 1- or 2-step jump from noise is then the 10-step reference from the same noise); a
share ``flow_share`` of each batch learns d = 0, the teacher's instantaneous field (so the student
is still a flow model for ``sampler: flow``). States at rho > 0 are the flow-matching interpolation
(1 - rho) Z + rho Y0 of the window's recorded future. Only the denoiser trains: the condition
encoder and the occupancy head stay the teacher's (the guidance and the selector see the same
occupancy), so one encoding per batch serves teacher and student.

The loss is the squared error over the present rows (all K steps: the student must match the
teacher wherever it generates, not only where the data has a future). Validation (every 10 log
records): on up to 64 held-out windows (spread evenly) and fixed noise, the RMS distance [m] of the student's
S-step sample from the teacher's ``teacher_steps`` sample from the same noise (``val_rmse_S``),
beside the teacher's own S-step Euler (``teacher_rmse_S``, once: what distillation has to beat).

Resumable like ``train`` (``work_dir/state.pt``, ``log.jsonl``); the checkpoint's meta holds
``distill`` (teacher file and sha256, levels, teacher_steps) beside the usual keys.
"""

from __future__ import annotations

import json
import math
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch

from jppd_joint import flow
from jppd_joint.checkpoint import JointModel, load_checkpoint, save_checkpoint, sha256_of
from jppd_joint.model import Encoding
from jppd_joint.training.config import TrainConfig
from jppd_joint.training.loop import _batch, _lr, _save_state, _split, check_data_simulator, load_windows

VAL_WINDOWS = 64


def load_teacher(cfg: TrainConfig) -> tuple[JointModel, str, Path]:
    """The teacher (verified like any checkpoint); a flow-matching, joint, non-shortcut model."""
    from jppd_core.errors import UserError
    from jppd_joint.planner import resolve_checkpoint

    d = cfg.distill
    assert d is not None
    path = resolve_checkpoint(d.teacher, "distill.teacher")
    teacher, _ = load_checkpoint(path, expect_sha256=d.teacher_sha256, trust=d.trust_teacher)
    tc = teacher.cfg
    if tc.objective != "flow" or tc.role != "joint" or tc.shortcut:
        raise UserError([f"distill.teacher: {d.teacher} is a {tc.objective} / {tc.role}"
                         f"{' shortcut' if tc.shortcut else ''} model; expected a flow-matching joint model"])
    for p in teacher.parameters():
        p.requires_grad_(False)
    return teacher.eval(), sha256_of(path), path


def student_of(teacher: JointModel) -> JointModel:
    """The teacher's weights in a shortcut network (the step embedding zero: the same outputs)."""
    student = JointModel(teacher.cfg.model_copy(update={"shortcut": True}))
    missing, unexpected = student.load_state_dict(teacher.state_dict(), strict=False)
    assert not unexpected and all(k.startswith("net.step_mlp.") for k in missing), (missing, unexpected)
    return student


def frozen(name: str) -> bool:
    """Parameters that stay the teacher's: the condition encoder and the occupancy head."""
    return name.startswith("net.encoder.") or name.startswith("occ.")


def encode(model: JointModel, batch: dict[str, torch.Tensor]) -> tuple[Encoding, torch.Tensor]:
    """The batch's encoding with the robot present (as the planner encodes) and its attention mask."""
    b = batch["ego"].shape[0]
    with torch.no_grad():
        enc = model.net.encode(batch, torch.ones(b, dtype=torch.bool))
    return enc, model.net.attention_valid(enc.valid)


def sub(enc: Encoding, attn: torch.Tensor, idx: torch.Tensor) -> tuple[Encoding, torch.Tensor]:
    return Encoding(enc.global_[idx], enc.agent[idx], enc.valid[idx]), attn[idx]


@torch.no_grad()
def teacher_jump(teacher: JointModel, y: torch.Tensor, rho: float, d: float, n: int, enc: Encoding,
                 attn: torch.Tensor) -> torch.Tensor:
    """``n`` Euler steps of the teacher from (y, rho) over d; returns the end state."""
    b, h = y.shape[0], d / n
    for i in range(n):
        y = y + h * teacher.net.denoise(y, torch.full((b,), rho + i * h), enc, attn)
    return y


def distill_loss(student: JointModel, teacher: JointModel, batch: dict[str, torch.Tensor], sigma: float,
                 levels: tuple[int, ...], teacher_steps: int, flow_share: float,
                 gen: torch.Generator) -> tuple[torch.Tensor, dict[str, float]]:
    """One batch's distillation loss (module doc) and its parts per level (``l_S``, ``l_flow``)."""
    y0 = batch["y0"] / sigma
    b = y0.shape[0]
    enc, attn = encode(teacher, batch)
    mask = enc.valid[:, :, None].float().expand(b, y0.shape[1], y0.shape[2])  # present rows, every step
    z = torch.randn(y0.shape, generator=gen)
    u = torch.rand(b, generator=gen)
    level = torch.randint(0, len(levels), (b,), generator=gen)
    level[u < flow_share] = -1  # d = 0
    phase = torch.rand(b, generator=gen)
    rho, step = torch.empty(b), torch.zeros(b)
    target = torch.empty_like(y0)
    y = torch.empty_like(y0)
    groups: list[tuple[str, torch.Tensor]] = []
    for li in [-1, *range(len(levels))]:
        idx = torch.nonzero(level == li).flatten()
        if not len(idx):
            continue
        e, a = sub(enc, attn, idx)
        if li < 0:
            r = phase[idx]
            yy = flow.interpolate(y0[idx], z[idx], r)
            with torch.no_grad():
                target[idx] = teacher.net.denoise(yy, r, e, a)
            groups.append(("l_flow", idx))
        else:
            s = levels[li]
            j = torch.floor(phase[idx] * s).clamp(max=s - 1)  # the sampler's grid j / S
            r = j / s
            yy = flow.interpolate(y0[idx], z[idx], r)
            dd, n = 1.0 / s, max(1, math.ceil(teacher_steps / s - 1e-9))
            end = torch.empty_like(yy)
            for jv in torch.unique(j).tolist():  # one teacher batch per start time
                k = torch.nonzero(j == jv).flatten()
                ek, ak = sub(e, a, k)
                end[k] = teacher_jump(teacher, yy[k], jv / s, dd, n, ek, ak)
            target[idx] = (end - yy) / dd
            step[idx] = dd
            groups.append((f"l_{s}", idx))
        rho[idx], y[idx] = r, yy
    out = student.net.denoise(y, rho, enc, attn, step)
    err = ((out - target) ** 2).sum(-1) * mask  # (B, A, K)
    per = err.sum((1, 2)) / mask.sum((1, 2)).clamp(min=1)
    loss = per.mean()
    parts = {"loss": float(loss.detach())}
    for name, idx in groups:
        parts[name] = float(per[idx].mean().detach())
    return loss, parts


@torch.no_grad()
def sample_rmse(model: JointModel, batch: dict[str, torch.Tensor], z: torch.Tensor, ref: torch.Tensor, sigma: float,
                steps: int, shortcut: bool) -> float:
    """RMS distance [m] over present rows and steps of an S-step sample from ``ref`` (same noise)."""
    enc, attn = encode(model, batch)
    b = z.shape[0]
    if shortcut:
        y = flow.sample_shortcut(lambda yy, r, d: model.net.denoise(yy, torch.full((b,), r), enc, attn,
                                                                   torch.full((b,), d)), z, steps)
    else:
        y = flow.sample(lambda yy, r: model.net.denoise(yy, torch.full((b,), r), enc, attn), z, steps)
    mask = enc.valid[:, :, None].float()
    se = ((y - ref) ** 2).sum(-1) * mask
    return float(sigma * torch.sqrt(se.sum() / (mask.sum() * y.shape[2]).clamp(min=1)))


def validation_set(windows, val_idx: np.ndarray, teacher: JointModel, teacher_steps: int, sigma: float,
                   levels: tuple[int, ...]) -> dict[str, Any] | None:
    """The fixed held-out batch, its noise, the teacher's reference samples and S-step baselines."""
    if not len(val_idx):
        return None
    pick = val_idx[np.unique(np.linspace(0, len(val_idx) - 1, min(VAL_WINDOWS, len(val_idx))).round().astype(int))]
    batch = _batch(windows, pick, "cpu")  # spread over the held-out episodes
    z = torch.randn(batch["y0"].shape, generator=torch.Generator().manual_seed(12345))
    enc, attn = encode(teacher, batch)
    b = z.shape[0]
    with torch.no_grad():
        ref = flow.sample(lambda yy, r: teacher.net.denoise(yy, torch.full((b,), r), enc, attn), z, teacher_steps)
    base = {f"teacher_rmse_{s}": round(sample_rmse(teacher, batch, z, ref, sigma, s, False), 5) for s in levels}
    return {"batch": batch, "z": z, "ref": ref, "baseline": base}


def validate(student: JointModel, val: dict[str, Any], sigma: float, levels: tuple[int, ...]) -> dict[str, float]:
    student.eval()
    return {f"val_rmse_{s}": round(sample_rmse(student, val["batch"], val["z"], val["ref"], sigma, s, True), 5)
            for s in levels}


def distill(cfg: TrainConfig, quiet: bool = False, stop_after: int | None = None) -> Path:
    """Distil (or resume) and write ``cfg.output`` (+ ``.sha256``); ``stop_after``: stop early (tests)."""
    d = cfg.distill
    assert d is not None
    if cfg.threads:
        torch.set_num_threads(cfg.threads)
    work = Path(cfg.work_dir)
    work.mkdir(parents=True, exist_ok=True)
    teacher, teacher_sha, teacher_path = load_teacher(cfg)
    sigma = teacher.cfg.sigma_data
    levels = tuple(sorted(set(d.levels)))
    # the windows in the teacher's feature layout (its ego extras), whatever the config's model key says
    wcfg = cfg.model_copy(update={"model": teacher.cfg})
    notes = check_data_simulator(cfg)
    windows, sizes = load_windows(wcfg, quiet=quiet)
    train_idx, val_idx = _split(sizes, cfg)
    state_path = work / "state.pt"
    torch.manual_seed(cfg.seed)
    student = student_of(teacher)
    names = [n for n, p in student.named_parameters() if not frozen(n)]
    params = [p for n, p in student.named_parameters() if not frozen(n)]
    for n, p in student.named_parameters():
        p.requires_grad_(not frozen(n))
    opt = torch.optim.AdamW(params, lr=cfg.lr, weight_decay=cfg.weight_decay)
    gen = torch.Generator().manual_seed(cfg.seed * 1000)
    np_rng = np.random.default_rng(cfg.seed * 1000)
    val = validation_set(windows, val_idx, teacher, d.teacher_steps, sigma, levels)
    log: list[dict[str, Any]] = [*notes, {"step": 0, **(val["baseline"] if val else {})}]
    step = 0
    if state_path.is_file():
        resume = torch.load(state_path, map_location="cpu", weights_only=True)
        student.load_state_dict(resume["model"])
        opt.load_state_dict(resume["opt"])
        step = int(resume["step"])
        gen.set_state(resume["gen"])
        np_rng.bit_generator.state = json.loads(resume["np_rng"])
        log = json.loads(resume["log"])
    if not quiet:
        print(f"distill: {len(train_idx)} windows ({len(val_idx)} held out), teacher {teacher_path} "
              f"({teacher_sha[:12]}), levels {levels}, teacher steps {d.teacher_steps}, {sum(p.numel() for p in params)} "
              f"of {sum(p.numel() for p in student.parameters())} parameters train, steps {step}->{cfg.steps}",
              file=sys.stderr)
        if val:
            print("distill: the teacher's own S-step sample vs its reference, RMS [m]: "
                  + ", ".join(f"S={s} {val['baseline'][f'teacher_rmse_{s}']:.4f}" for s in levels), file=sys.stderr)
    t0, last = time.perf_counter(), step
    end = cfg.steps if stop_after is None else min(cfg.steps, stop_after)
    while step < end:
        student.train()
        idx = train_idx[np_rng.integers(0, len(train_idx), cfg.batch)]
        batch = _batch(windows, idx, "cpu")
        for group in opt.param_groups:
            group["lr"] = _lr(step, cfg)
        loss, parts = distill_loss(student, teacher, batch, sigma, levels, d.teacher_steps, d.flow_share, gen)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(params, 1.0)
        opt.step()
        step += 1
        if step % cfg.log_every == 0 or step == end:
            rec = {"step": step, "lr": _lr(step - 1, cfg), **{k: round(v, 5) for k, v in parts.items()}}
            if val and (step % (cfg.log_every * 10) == 0 or step == end):
                rec.update(validate(student, val, sigma, levels))
            log.append(rec)
            if not quiet:
                rate = (time.perf_counter() - t0) / max(step - last, 1)
                shown = " ".join(f"{k} {v:.4f}" for k, v in rec.items() if k.startswith("val_"))
                print(f"\r[{'#' * int(30 * step / cfg.steps):<30}] {step}/{cfg.steps} loss {parts['loss']:.4f} "
                      f"{shown} {rate * 1e3:.0f} ms/step eta {rate * (cfg.steps - step) / 60:.1f} min",
                      end="", file=sys.stderr)
        if step % cfg.checkpoint_every == 0 or step == end:
            _save_state(state_path, student, opt, step, gen, np_rng, log, sigma)
            with open(work / "log.jsonl", "w") as f:
                f.writelines(json.dumps(r) + "\n" for r in log)
    if not quiet:
        print(file=sys.stderr)
    _save_state(state_path, student, opt, step, gen, np_rng, log, sigma)
    with open(work / "log.jsonl", "w") as f:
        f.writelines(json.dumps(r) + "\n" for r in log)
    write_distill_curves(log, work)
    if step >= cfg.steps:
        last_val = next((r for r in reversed(log) if any(k.startswith("val_") for k in r)), {})
        meta = {"steps": step, "train_windows": int(len(train_idx)), "data": cfg.data,
                "final": log[-1] if log else {}, "validation": last_val,
                "train_config": cfg.model_dump(mode="json"), "trained_parameters": names,
                "distill": {"teacher": str(teacher_path), "teacher_sha256": teacher_sha, "levels": list(levels),
                            "teacher_steps": d.teacher_steps, "flow_share": d.flow_share,
                            "baseline": val["baseline"] if val else {}}}
        save_checkpoint(cfg.output, student, meta)
    return Path(cfg.output)


def write_distill_curves(log: list[dict[str, Any]], work: Path) -> None:
    """``curves.png``: the loss per level and the validation RMS against the teacher's baseline."""
    recs = [r for r in log if "loss" in r]
    if not recs:
        return
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(9, 3.2))
    for key in sorted({k for r in recs for k in r if k.startswith("l_")}):
        pts = [(r["step"], r[key]) for r in recs if key in r]
        axes[0].plot(*zip(*pts), label=key)
    axes[0].set_yscale("log")
    axes[0].set_title("distillation loss")
    axes[0].legend()
    base = next((r for r in log if any(k.startswith("teacher_rmse_") for k in r)), {})
    for key in sorted({k for r in recs for k in r if k.startswith("val_rmse_")}):
        pts = [(r["step"], r[key]) for r in recs if key in r]
        line = axes[1].plot(*zip(*pts), "o-", label=key)[0]
        b = base.get(key.replace("val_", "teacher_"))
        if b is not None:
            axes[1].axhline(b, ls="--", color=line.get_color())
    axes[1].set_title("S-step vs reference RMS [m] (dashed: teacher)")
    axes[1].legend()
    for ax in axes:
        ax.set_xlabel("step")
    fig.tight_layout()
    fig.savefig(work / "curves.png", dpi=110)
    plt.close(fig)
