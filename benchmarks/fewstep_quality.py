"""Few-step samples against the 10-step reference on held-out windows (issue 22 item 1).

Usage:
    python benchmarks/fewstep_quality.py --data DIR [--data DIR ...] --shortcut CKPT [--teacher jppd.pt]
        [--steps 1,2,4] [--windows 128] [--samples 16] [--val-fraction 0.1] [--json out.json]

The windows are the held-out tail of each data directory, split as ``jppd train`` splits it with
``--val-fraction`` (pass the distillation's own), ``--windows`` of them spread evenly. Per window M
unguided joint samples (the guidance is measured on the constructed conflicts,
benchmarks/guidance_conflicts.py) from: the reference (the teacher's 10-step Euler flow), the
teacher's S-step Euler flow (no training) and the shortcut student's S-step jumps, each S. Metrics
(metres; the robot row unless "all rows"):

- ``same-noise RMS``: RMS distance of a sample from the reference sample drawn from the same noise;
- ``energy``: the energy distance 2 E|X - Y| - E|X - X'| - E|Y - Y'| between the M samples (from
  other noise) and the M reference samples (each sample its K x 2 robot path, the within-set terms
  without self-pairs, so unbiased: 0 in expectation for the same distribution), mean over windows;
  the reference's own second draw gives the row that sampling noise alone sets;
- ``spread``: mean pairwise RMS distance of the M robot paths [m] (the selector's diversity);
- ``minADE`` / ``ADE``: best / mean average displacement of the M robot paths from the recorded future.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def energy(x, y):
    """Energy distance between sample sets x (M, D) and y (N, D) (torch)."""
    import torch

    m, n = len(x), len(y)
    within = lambda a, k: torch.cdist(a, a).sum() / (k * (k - 1))  # noqa: E731  (U-statistic: no self-pairs)
    return float(2 * torch.cdist(x, y).mean() - within(x, m) - within(y, n))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", action="append", required=True)
    ap.add_argument("--teacher", default="jppd.pt")
    ap.add_argument("--shortcut", required=True)
    ap.add_argument("--steps", default="1,2,4")
    ap.add_argument("--windows", type=int, default=128)
    ap.add_argument("--samples", type=int, default=16)
    ap.add_argument("--val-fraction", type=float, default=0.1)
    ap.add_argument("--chunk", type=int, default=8, help="windows per batch")
    ap.add_argument("--json")
    args = ap.parse_args()

    import torch

    torch.set_num_threads(1)
    from jppd_joint import flow
    from jppd_joint.checkpoint import load_checkpoint
    from jppd_joint.planner import resolve_checkpoint
    from jppd_joint.training.config import TrainConfig
    from jppd_joint.training.distill import encode
    from jppd_joint.training.loop import _batch, _split, load_windows

    teacher, _ = load_checkpoint(resolve_checkpoint(args.teacher))
    student, smeta = load_checkpoint(resolve_checkpoint(args.shortcut))
    assert student.cfg.shortcut and not teacher.cfg.shortcut
    steps = [int(s) for s in args.steps.split(",")]
    cfg = TrainConfig.model_validate({"data": args.data, "work_dir": "/nonexistent", "output": "x.pt",
                                      "model": teacher.cfg, "val_fraction": args.val_fraction})
    windows, sizes = load_windows(cfg, quiet=True)
    _, val_idx = _split(sizes, cfg)
    pick = val_idx[np.unique(np.linspace(0, len(val_idx) - 1, min(args.windows, len(val_idx))).round().astype(int))]
    sigma, m = teacher.cfg.sigma_data, args.samples
    gen = torch.Generator().manual_seed(2024)
    names = ["reference (10-step flow, other noise)"] + [f"flow S={s}" for s in steps] + [f"shortcut S={s}" for s in steps]
    acc: dict[str, dict[str, list[float]]] = {n: {k: [] for k in ("rms", "rms_all", "energy", "spread", "minade", "ade")}
                                             for n in names}
    t0 = time.perf_counter()
    with torch.no_grad():
        for c in range(0, len(pick), args.chunk):
            idx = pick[c:c + args.chunk]
            batch = _batch(windows, np.repeat(idx, m), "cpu")  # window-major: b * m + j
            b, nw = len(idx) * m, len(idx)
            enc, attn = encode(teacher, batch)
            shape = batch["y0"].shape
            z1, z2 = (torch.randn(shape, generator=gen) for _ in range(2))

            def run(model, s, z, shortcut=False):
                if shortcut:
                    return flow.sample_shortcut(lambda y, r, d: model.net.denoise(
                        y, torch.full((b,), r), enc, attn, torch.full((b,), d)), z, s)
                return flow.sample(lambda y, r: model.net.denoise(y, torch.full((b,), r), enc, attn), z, s)

            ref = run(teacher, 10, z1)
            # each row: (its sample from the reference's noise z1 or None, its draw from other noise z2)
            out = {names[0]: (None, run(teacher, 10, z2))}
            for s in steps:
                out[f"flow S={s}"] = (run(teacher, s, z1), run(teacher, s, z2))
                out[f"shortcut S={s}"] = (run(student, s, z1, True), run(student, s, z2, True))
            valid = enc.valid[:, :, None].float()
            truth = (batch["y0"] / sigma).view(nw, m, *shape[1:])[:, 0, 0]  # (W, K, 2)
            rob_r = sigma * ref[:, 0].reshape(nw, m, -1)
            for name, (same, other) in out.items():
                a = acc[name]
                if same is not None:
                    a["rms"].append(float(sigma * ((same[:, 0] - ref[:, 0]) ** 2).sum(-1).mean().sqrt()))
                    se = ((same - ref) ** 2).sum(-1) * valid
                    a["rms_all"].append(float(sigma * (se.sum() / (valid.sum() * shape[2])).sqrt()))
                rob_o = sigma * other[:, 0].reshape(nw, m, -1)
                for w in range(nw):
                    a["energy"].append(energy(rob_o[w], rob_r[w]))
                    a["spread"].append(float(torch.pdist(rob_o[w] / np.sqrt(shape[2])).mean()) if m > 1 else 0.0)
                    d = (sigma * (other[w * m:(w + 1) * m, 0] - truth[w])).norm(dim=-1).mean(-1)  # (M,)
                    a["minade"].append(float(d.min()))
                    a["ade"].append(float(d.mean()))
    wall = time.perf_counter() - t0
    print(f"{len(pick)} held-out windows of {', '.join(args.data)} (val_fraction {args.val_fraction}), M = {m}, "
          f"unguided; teacher {args.teacher}, shortcut {args.shortcut} "
          f"(distilled {smeta.get('steps')} steps); {wall:.0f} s, load average {os.getloadavg()[0]:.1f}")
    print(f"{'sampler':40s} {'same-noise RMS':>14s} {'(all rows)':>10s} {'energy (s.e.)':>17s} {'spread':>7s} "
          f"{'minADE':>7s} {'ADE':>6s}")
    table = {}
    for name in names:
        a = acc[name]
        row = {k: (float(np.mean(v)) if v else None) for k, v in a.items()}
        row["energy_se"] = float(np.std(a["energy"], ddof=1) / np.sqrt(len(a["energy"])))
        table[name] = row
        f = lambda x, w=8, p=4: f"{x:{w}.{p}f}" if x is not None else f"{'-':>{w}s}"  # noqa: E731
        print(f"{name:40s} {f(row['rms'], 14)} {f(row['rms_all'], 10)} {f(row['energy'])} ({row['energy_se']:.4f}) {f(row['spread'], 7, 3)} "
              f"{f(row['minade'], 7, 3)} {f(row['ade'], 6, 3)}")
    print("(reference row: a second independent 10-step draw against the first: the floor of the energy distance)")
    if args.json:
        Path(args.json).write_text(json.dumps({"table": table, "windows": len(pick), "samples": m,
                                               "load": os.getloadavg(), "argv": sys.argv}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
