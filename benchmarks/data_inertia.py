"""How often do the training windows keep a robot at rest still? (the inertia behaviour cloning learns)

Usage:
    python benchmarks/data_inertia.py /tmp/jppd_runs/data_v1 [--still 0.1] [--rest 0.05]

Reads the cached training windows of a `jppd data generate` directory (built by `jppd train`, file
`windows-*.npz`; the largest one is used) and prints, for windows whose robot starts at rest
(speed < --rest m/s), the share whose robot future stays within --still m of the start, by the
distance of the nearest participant (centre to centre, m). A JPPD model reproduces these shares:
where the data holds a robot at rest near people, so does the model (docs/results/jppd.md).
With a cache that has the rest durations (built by this code), it also counts the windows the
training option ``drop_stalls_after_s`` (--stall-after) would leave out, the still share of the
windows at rest before and after, and how many of the windows near the goal it takes.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from jppd_joint.features import GOAL_CLIP
from jppd_joint.training.dataset import REST_SPEED, STILL_M, stall_windows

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


def stall_lines(w: dict[str, np.ndarray], after_s: float, near_goal_m: float = 0.5) -> list[str]:
    """What ``drop_stalls_after_s = after_s`` leaves out: counts, the still share of the windows at
    rest before and after, and how many of the windows near the goal it takes."""
    drop = stall_windows(w, after_s)
    rest = w["robot_rest_s"] > 0  # at rest at t (speed < REST_SPEED)
    still = w["robot_still"]
    left = rest & ~drop
    near = w["ego"][:, 4] * GOAL_CLIP < near_goal_m  # ego[4]: clipped goal distance / GOAL_CLIP
    return [f"windows at rest for >= {after_s:g} s that stay still (drop_stalls_after_s): {int(drop.sum())}",
            f"share of the windows at rest that stay still: {(rest & still).sum() / max(rest.sum(), 1):.2f} before, "
            f"{(left & still).sum() / max(left.sum(), 1):.2f} after",
            f"windows within {near_goal_m:g} m of the goal: {int(near.sum())}, of them left out: {int((near & drop).sum())}"]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("data", type=Path)
    ap.add_argument("--still", type=float, default=STILL_M, help="[m] future displacement counted as staying")
    ap.add_argument("--rest", type=float, default=REST_SPEED, help="[m/s] start speed counted as at rest")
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
        print("\n".join(stall_lines({k: w[k] for k in ("robot_rest_s", "robot_still", "ego")}, args.stall_after)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
