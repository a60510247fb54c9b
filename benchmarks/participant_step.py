"""Time one decision step of the participant motion models (ORCA, social force).

Scene: a 10 m x 10 m walled plaza with four box props (20 segments), 16 participants walking
to goals across it (a new goal, drawn in advance, on arrival) and a robot crossing at 1 m/s.
Participants perceive within 8 m and a 200 degree field of view, and always the robot; the
robot row is computed (as the simulator does) but its output is ignored. Every step feeds the
models' own outputs back, so the timings cover crowded and infeasible situations as they arise.

Run: ``cd /work/main && PYTHONPATH=. python benchmarks/participant_step.py [--steps 400]``
"""

from __future__ import annotations

import os

# Pin BLAS / OpenMP pools before numpy loads (neither model calls BLAS; this keeps it honest).
for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import platform  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

from jppd_core.sim.orca import orca_velocities  # noqa: E402
from jppd_core.sim.social_force import SocialForceParams, social_force_velocities  # noqa: E402

DT = 0.1  # [s] decision period
N_PEOPLE = 16
HALF = 5.0  # [m] half-width of the plaza


def _box(x0: float, y0: float, x1: float, y1: float) -> list:
    p = [(x0, y0), (x1, y0), (x1, y1), (x0, y1)]
    return [(p[k], p[(k + 1) % 4]) for k in range(4)]


def _scene(seed: int) -> dict:
    """Start state, radii, speeds and a pre-drawn goal schedule for robot + 16 participants."""
    rng = np.random.default_rng(seed)
    props = [(-2.0, -2.0), (2.0, 2.0), (-2.0, 2.0), (2.0, -2.0)]  # 0.8 m x 0.6 m boxes
    segs = _box(-HALF, -HALF, HALF, HALF)
    for cx, cy in props:
        segs += _box(cx - 0.4, cy - 0.3, cx + 0.4, cy + 0.3)
    radii = np.concatenate([[0.2], rng.uniform(0.2, 0.45, N_PEOPLE)])

    def clear_of_props(p: np.ndarray, margin: float) -> bool:
        return all(abs(p[0] - cx) > 0.4 + margin or abs(p[1] - cy) > 0.3 + margin for cx, cy in props)

    # Spawns on a ring, 0.1 m apart at least; goals anywhere off the props (rejection sampling).
    pos = [np.array([-4.5, 0.0])]
    while len(pos) < N_PEOPLE + 1:
        a = rng.uniform(0, 2 * np.pi)
        p = 4.0 * np.array([np.cos(a), np.sin(a)]) + rng.normal(0, 0.2, 2)
        r = radii[len(pos)]
        if all(np.hypot(*(p - q)) > r + radii[k] + 0.1 for k, q in enumerate(pos)):
            pos.append(p)
    pos = np.array(pos)
    goals = np.zeros((64, N_PEOPLE, 2))
    goals[0] = -pos[1:]
    for g in range(1, 64):
        for i in range(N_PEOPLE):
            p = rng.uniform(-4.0, 4.0, 2)
            while not clear_of_props(p, 0.6):
                p = rng.uniform(-4.0, 4.0, 2)
            goals[g, i] = p
    return {
        "segments": np.array(segs, dtype=np.float64),
        "pos": pos,
        "radii": radii,
        "speed": np.concatenate([[0.0], rng.uniform(0.4, 1.5, N_PEOPLE)]),
        "goals": goals,
        "n": N_PEOPLE + 1,
    }


def _perception(pos: np.ndarray, vel: np.ndarray) -> np.ndarray:
    """(N, N) bool: within 8 m and a 200 degree field of view around the heading; robot always."""
    rel = pos[None, :, :] - pos[:, None, :]
    dist = np.sqrt(rel[..., 0] ** 2 + rel[..., 1] ** 2)
    sp = np.sqrt(vel[:, 0] ** 2 + vel[:, 1] ** 2)
    head = vel / np.maximum(sp, 1e-9)[:, None]
    cosang = (rel[..., 0] * head[:, None, 0] + rel[..., 1] * head[:, None, 1]) / np.maximum(dist, 1e-9)
    perc = (dist < 8.0) & ((cosang >= np.cos(np.radians(100.0))) | (sp < 0.05)[:, None])
    perc[:, 0] = True
    perc[0, :] = False  # the robot row is ignored anyway
    np.fill_diagonal(perc, False)
    return perc


def run(model: str, steps: int, warmup: int, seed: int) -> np.ndarray:
    """Per-call wall times [s] of ``steps`` decision steps after ``warmup`` untimed ones."""
    sc = _scene(seed)
    n, segs, rad, speed, goals = sc["n"], sc["segments"], sc["radii"], sc["speed"], sc["goals"]
    pos = sc["pos"].copy()
    vel = np.zeros((n, 2))
    goal_idx = np.zeros(N_PEOPLE, dtype=int)
    visible = np.ones((n, len(segs)), dtype=bool)
    params = SocialForceParams()
    times = []
    for k in range(warmup + steps):
        g = goals[goal_idx % len(goals), np.arange(N_PEOPLE)]
        to_goal = g - pos[1:]
        dist = np.sqrt(to_goal[:, 0] ** 2 + to_goal[:, 1] ** 2)
        goal_idx += dist < 0.3
        pref = np.zeros((n, 2))
        pref[1:] = to_goal / np.maximum(dist, 1e-9)[:, None] * np.minimum(speed[1:], dist / 0.5)[:, None]
        perc = _perception(pos, vel)
        # Half the avoidance where the other one looks back, all of it otherwise (and the robot).
        resp = np.where(perc.T, 0.5, 1.0)
        resp[:, 0] = 1.0
        max_speeds = np.concatenate([[0.0], speed[1:] * 1.3])
        t0 = time.perf_counter()
        if model == "orca":
            new = orca_velocities(pos, vel, rad, pref, max_speeds, perc, resp, 2.0, DT,
                                  segments=segs, segment_visible=visible, max_neighbours=10)
        else:
            new = social_force_velocities(pos, vel, rad, pref, max_speeds, perc, DT,
                                          segments=segs, segment_visible=visible, params=params)
        t1 = time.perf_counter()
        if k >= warmup:
            times.append(t1 - t0)
        vel = new
        vel[0] = (1.0, 0.0) if pos[0, 0] < 4.5 else (-1.0, 0.0)  # scripted robot, back and forth
        pos = pos + vel * DT
    return np.array(times)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=400, help="timed calls per model (>= 200)")
    ap.add_argument("--warmup", type=int, default=50)
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args()
    load = os.getloadavg()
    print(f"python {platform.python_version()}, numpy {np.__version__}, {os.cpu_count()} CPUs, "
          f"{platform.processor() or platform.machine()}")
    print("threads: OMP_NUM_THREADS=OPENBLAS_NUM_THREADS=MKL_NUM_THREADS=1 (set in this script)")
    print(f"scene: {N_PEOPLE} participants + robot, 20 segments, dt = {DT} s, "
          f"{a.warmup} warm-up + {a.steps} timed calls per model, seed {a.seed}")
    print(f"load average before: {load[0]:.2f} {load[1]:.2f} {load[2]:.2f}")
    print(f"{'model':<14}{'median [ms]':>12}{'p95 [ms]':>10}{'max [ms]':>10}")
    for model in ("orca", "social_force"):
        t = run(model, a.steps, a.warmup, a.seed) * 1e3
        print(f"{model:<14}{np.median(t):>12.3f}{np.percentile(t, 95):>10.3f}{t.max():>10.3f}")
    load = os.getloadavg()
    print(f"load average after:  {load[0]:.2f} {load[1]:.2f} {load[2]:.2f}")


if __name__ == "__main__":
    main()
