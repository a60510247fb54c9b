"""Open-loop check of the DDPM checkpoint's samplers: DDIM / ancestral, with and without x0 clipping.

Usage:
    python benchmarks/ddpm_sampler_probe.py /tmp/jppd_runs/data_v1 [--windows 60] [--clip 5 3]

Takes every 110th of the held-out windows of a `jppd data generate` directory (training seeds,
the windows `jppd train` builds and caches; the held-out tail of the default `val_fraction`),
samples M = 16 joint futures per window with S = 10 steps and no guidance, and prints the robot
row's and the fully present participant rows' minADE_16 [m] against the recorded futures, and the
share of the training coordinates each clip bound covers (docs in plugins/jppd_joint/ddpm.py).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import torch

from jppd_joint import ddpm
from jppd_joint.checkpoint import load_checkpoint
from jppd_joint.training.config import TrainConfig
from jppd_joint.training.dataset import FIELDS, build_windows

M, S = 16, 10


def min_ade(net, windows: dict[str, np.ndarray], idx: np.ndarray, sigma: float, eta: float,
            clip: float | None) -> tuple[float, float]:
    """(robot, participants) minADE_16 [m] averaged over the windows ``idx``."""
    robot, people = [], []
    for j, i in enumerate(idx):
        cond = {f: torch.from_numpy(np.ascontiguousarray(windows[f][i:i + 1])).expand(M, *windows[f].shape[1:])
                for f in FIELDS}
        with torch.no_grad():
            enc = net.encode(cond, torch.ones(M, dtype=torch.bool))
            z = torch.randn(M, *windows["y0"].shape[1:], generator=torch.Generator().manual_seed(j))
            y = ddpm.sample(lambda yy, t: net.denoise(yy, torch.full((M,), t), enc), z, S, None, eta,
                            torch.Generator().manual_seed(100 + j), clip) * sigma
        truth, mask = torch.from_numpy(windows["y0"][i]), torch.from_numpy(windows["loss_mask"][i])
        err = (y - truth[None]).norm(dim=-1).mean(-1)  # (M, A) [m]
        robot.append(float(err[:, 0].min()))
        present = mask[1:].all(-1)
        if present.any():
            people.append(float(err[:, 1:][:, present].min(0).values.mean()))
    return float(np.mean(robot)), float(np.mean(people))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("data", type=Path)
    ap.add_argument("--checkpoint", default="plugins/jppd_joint/checkpoints/jppd_ddpm.pt")
    ap.add_argument("--windows", type=int, default=60)
    ap.add_argument("--clip", type=float, nargs="*", default=[ddpm.X0_CLIP])
    args = ap.parse_args()
    torch.manual_seed(0)
    model, _ = load_checkpoint(args.checkpoint)
    model.eval()
    try:
        windows = build_windows(args.data, model.cfg.feature_spec(), quiet=True)
    except FileNotFoundError as exc:
        print(exc)
        return 2
    n, sigma = len(windows["ego"]), model.cfg.sigma_data
    n_val = round(n * TrainConfig.model_fields["val_fraction"].default)
    idx = np.arange(n - n_val, n, 110)[: args.windows]
    coords = np.abs(windows["y0"][windows["loss_mask"]]) / sigma
    for clip in args.clip:
        print(f"x0 clip {clip:g} covers {100 * np.mean(coords <= clip):.2f} % of the training coordinates")
    print(f"{len(idx)} held-out windows of {n}, M = {M}, S = {S}, no guidance")
    for eta in (0.0, 1.0):
        for clip in [None, *args.clip]:
            r, p = min_ade(model.net, windows, idx, sigma, eta, clip)
            name = "DDIM" if eta == 0.0 else "ancestral DDPM"
            print(f"{name:15s} x0 clip {clip!s:5s}: robot minADE_16 {r:.3f} m, participants minADE_16 {p:.3f} m")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
