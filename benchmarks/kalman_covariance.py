"""SAFETY.md figure 9 and the ``kalman`` tracker's cost per cycle.

Covariance (default): one constant-velocity filter of the ``kalman`` tracker (``jppd_kalman.cv_filter``,
the code the tracker runs) over N steps with random time steps, log-uniform in [1e-4, 2] s,
a position measurement on 70 % of the steps (the rest predict only, as in a dropped scan) of a
target that accelerates at random. After every step the covariance must be finite, symmetric and
positive definite (smallest eigenvalue > 0); the script prints the smallest eigenvalue and the
largest condition number seen, and exits 1 on the first failure.

    python benchmarks/kalman_covariance.py --steps 1000000 --seed 0

Cost (``--cost``): the tracker on a synthetic scene with 15 participants in view (450-beam LiDAR,
0.01 m range noise, a 16 m x 12 m walled arena, the robot driving through it), median and p95 of
``last_latency_s`` (wall clock) and of the thread's CPU time per update (``time.thread_time``,
which leaves out time the thread waited for a core on a loaded machine) over ``--cycles`` cycles
after 20 warm-up cycles. The script pins the BLAS
threads to 1 (``OMP_NUM_THREADS`` etc., unless already set) before numpy loads.

    python benchmarks/kalman_covariance.py --cost
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")  # before numpy loads: timings with one BLAS thread

import numpy as np  # noqa: E402


def covariance_stress(steps: int, seed: int = 0, dt_range: tuple[float, float] = (1e-4, 2.0),
                      update_share: float = 0.7) -> dict[str, float]:
    """Run the filter ``steps`` times with random dt; raise AssertionError when P stops being SPD.

    Returns:
        ``{"steps", "min_eigenvalue", "max_condition", "updates"}`` over the run.
    """
    from jppd_kalman import cv_filter

    rng = np.random.default_rng(seed)
    q, meas_std = 0.5, 0.08
    kf = cv_filter.new_filter(np.zeros(2), meas_std, 1.5, meas_std)
    truth = np.zeros(4)
    lo, hi = math.log(dt_range[0]), math.log(dt_range[1])
    dts = np.exp(rng.uniform(lo, hi, steps))
    measure = rng.random(steps) < update_share
    accel = rng.normal(0.0, 1.0, (steps, 2))
    noise = rng.normal(0.0, meas_std, (steps, 2))
    min_eig, max_cond, updates = math.inf, 0.0, 0
    for k in range(steps):
        dt = float(dts[k])
        truth[:2] += truth[2:] * dt + 0.5 * accel[k] * dt * dt
        truth[2:] = np.clip(truth[2:] + accel[k] * dt, -2.0, 2.0)
        if abs(truth[0]) > 1e3 or abs(truth[1]) > 1e3:
            truth[:2] = 0.0  # keep the numbers in a realistic range; the filter follows the jump
        cv_filter.predict(kf, dt, q)
        if measure[k]:
            cv_filter.update(kf, truth[:2] + noise[k])
            updates += 1
        p = kf.P
        if not np.all(np.isfinite(p)) or not np.all(np.isfinite(kf.x)):
            raise AssertionError(f"step {k}: non-finite state or covariance (dt {dt})")
        if not np.array_equal(p, p.T):
            raise AssertionError(f"step {k}: covariance not symmetric")
        eig = np.linalg.eigvalsh(p)
        if eig[0] <= 0.0:
            raise AssertionError(f"step {k}: covariance not positive definite, eigenvalues {eig}")
        min_eig = min(min_eig, float(eig[0]))
        max_cond = max(max_cond, float(eig[-1] / eig[0]))
    return {"steps": steps, "min_eigenvalue": min_eig, "max_condition": max_cond, "updates": updates}


def tracker_cost(cycles: int = 300, participants: int = 15, seed: int = 0) -> dict[str, float]:
    """Median and p95 [ms] of the kalman tracker's update with ``participants`` discs in view."""
    from jppd_core.testing import make_context, observe_world
    from jppd_core.types import LidarScan, StaticMap
    from jppd_kalman.kalman_tracker import KalmanTracker

    rng = np.random.default_rng(seed)
    w, h = 16.0, 12.0
    corners = np.array([[0, 0], [w, 0], [w, h], [0, h]], float)
    world_map = StaticMap(np.stack([corners, np.roll(corners, -1, axis=0)], axis=1), np.zeros((0, 3)), ())
    # participants on a grid of lanes so they stay apart, bouncing inside the arena
    p = np.column_stack([rng.uniform(2.0, 14.0, participants), rng.uniform(1.5, 10.5, participants)])
    course = rng.uniform(-math.pi, math.pi, participants)
    v = np.column_stack([np.cos(course), np.sin(course)]) * rng.uniform(0.4, 1.2, participants)[:, None]
    radii = rng.uniform(0.2, 0.3, participants)
    ctx = make_context("holonomic", history_steps=8)
    tracker = KalmanTracker(ctx, {})
    tracker.reset(seed)
    dt = 0.1
    lat, cpu, in_view = [], [], []
    noise_rng = np.random.default_rng(seed + 1)
    for k in range(cycles + 20):
        robot = np.array([1.0 + 0.5 * k * dt % 14.0, 6.0])
        obs = observe_world(k * dt, robot_position=robot, robot_yaw=0.0, robot_velocity=np.array([0.5, 0.0]),
                            goal=np.array([15.0, 6.0]), ids=np.arange(participants), positions=p, velocities=v,
                            radii=radii, world_map=world_map, beams=450, range_max=12.0)
        scan = obs.scan
        assert scan is not None
        ranges = scan.ranges + 0.01 * noise_rng.standard_normal(scan.ranges.shape)
        obs = type(obs)(obs.stamp, obs.frame, obs.robot, obs.goal,
                        LidarScan(scan.stamp, scan.angles, ranges, scan.range_min, scan.range_max),
                        obs.odometry, obs.detections, obs.static_map)
        c0 = time.thread_time()
        tracks = tracker.update(obs)
        c1 = time.thread_time()
        if k >= 20:
            lat.append(tracker.last_latency_s)
            cpu.append(c1 - c0)
            in_view.append(tracks.count)
        p = p + v * dt
        for axis, top in ((0, w), (1, h)):
            out = (p[:, axis] < 1.0) | (p[:, axis] > top - 1.0)
            v[out, axis] *= -1.0
    ms, cpu_ms = np.array(lat) * 1e3, np.array(cpu) * 1e3
    return {"cycles": cycles, "median_ms": float(np.median(ms)), "p95_ms": float(np.percentile(ms, 95)),
            "cpu_median_ms": float(np.median(cpu_ms)), "cpu_p95_ms": float(np.percentile(cpu_ms, 95)),
            "mean_confirmed_tracks": float(np.mean(in_view))}


def main(argv: list[str] | None = None) -> int:
    here = os.path.dirname(os.path.abspath(__file__))
    sys.path.insert(0, os.path.join(here, "..", "plugins"))
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=1_000_000)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--cost", action="store_true", help="measure the tracker's cost per cycle instead")
    ap.add_argument("--cycles", type=int, default=300)
    args = ap.parse_args(argv)
    start = time.perf_counter()
    if args.cost:
        res = tracker_cost(args.cycles, seed=args.seed)
        print(f"kalman tracker, 15 participants, {res['cycles']} cycles (mean {res['mean_confirmed_tracks']:.1f} "
              f"confirmed tracks): wall clock median {res['median_ms']:.2f} ms, p95 {res['p95_ms']:.2f} ms; "
              f"thread CPU time median {res['cpu_median_ms']:.2f} ms, p95 {res['cpu_p95_ms']:.2f} ms; "
              f"load average {os.getloadavg()[0]:.2f}")
        return 0
    try:
        res = covariance_stress(args.steps, args.seed)
    except AssertionError as exc:
        print(f"FAIL: {exc}")
        return 1
    print(f"{res['steps']} steps ({res['updates']} updates), random dt in [1e-4, 2] s: covariance finite, "
          f"symmetric, positive definite at every step; smallest eigenvalue {res['min_eigenvalue']:.3e}, "
          f"largest condition number {res['max_condition']:.3e}; {time.perf_counter() - start:.0f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
