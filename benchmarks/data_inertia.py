"""How often do the training windows keep a robot at rest still? (the inertia behaviour cloning learns)

Usage:
    python benchmarks/data_inertia.py /tmp/jppd_runs/data_v1 [--still 0.1] [--rest 0.05]

Reads the cached training windows of a `jppd data generate` directory (built by `jppd train`, file
`windows-*.npz`; the largest one is used) and prints, for windows whose robot starts at rest
(speed < --rest m/s), the share whose robot future stays within --still m of the start, by the
distance of the nearest participant (centre to centre, m). A JPPD model reproduces these shares:
where the data holds a robot at rest near people, so does the model (docs/results/jppd.md).
With a cache that has the rest durations (built by this code), it also counts the windows the
training option ``drop_stalls_after_s`` (--stall-after) would leave out.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

BANDS = ((0.0, 1.0), (1.0, 2.0), (2.0, 3.0), (3.0, 5.0), (5.0, np.inf))


def inertia_table(ego: np.ndarray, y0: np.ndarray, valid: np.ndarray, hist: np.ndarray, still: float,
                  rest: float) -> list[tuple[str, int, float]]:
    """Rows (band label, windows at rest in it, share still); arrays as in the windows file (metres)."""
    disp = np.linalg.norm(y0[:, 0, -1], axis=-1)
    at_rest = np.linalg.norm(ego[:, :2], axis=-1) < rest
    nearest = np.where(valid, np.linalg.norm(hist[:, :, -1], axis=-1), np.inf).min(1)
    rows = []
    for lo, hi in BANDS:
        m = at_rest & (nearest >= lo) & (nearest < hi)
        rows.append((f"[{lo:g}, {hi:g})", int(m.sum()), float((disp[m] < still).mean()) if m.any() else float("nan")))
    moving = ~at_rest
    rows.append(("moving start", int(moving.sum()), float((disp[moving] < still).mean()) if moving.any() else float("nan")))
    return rows


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("data", type=Path)
    ap.add_argument("--still", type=float, default=0.1, help="[m] future displacement counted as staying")
    ap.add_argument("--rest", type=float, default=0.05, help="[m/s] start speed counted as at rest")
    ap.add_argument("--stall-after", type=float, default=1.0, help="[s] drop_stalls_after_s to count")
    args = ap.parse_args()
    files = sorted(args.data.glob("windows-*.npz"), key=lambda p: p.stat().st_size)
    if not files:
        print(f"{args.data}: no windows-*.npz (run `jppd train` once to build the cache)")
        return 2
    w = np.load(files[-1])
    print(f"{files[-1].name}: {len(w['y0'])} windows")
    print("nearest participant [m] | windows at rest | share that stays still")
    for label, n, share in inertia_table(w["ego"], w["y0"], w["valid"], w["agent_hist"], args.still, args.rest):
        print(f"{label:>22s} | {n:15d} | {share:.2f}")
    if "robot_rest_s" in w.files:
        from jppd_joint.training.dataset import stall_windows

        n = int(stall_windows({k: w[k] for k in ("robot_rest_s", "robot_still")}, args.stall_after).sum())
        print(f"windows at rest for >= {args.stall_after:g} s that stay still (drop_stalls_after_s): {n}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
