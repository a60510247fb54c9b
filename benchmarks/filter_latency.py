"""Latency of the ``cbf_qp`` filter per control cycle, 12 participants (median and p99).

Scene: a 10 m x 10 m walled arena (4 wall segments) with a disc prop, 12 participants (radii
0.2-0.35 m) walking straight at 0.5-1.4 m/s and bouncing off the walls, and the robot (holonomic
or unicycle, radius 0.2 m, 1.0 m/s, 1.5 m/s^2) driving back and forth between two goals with
the nominal command straight at the goal at full speed; the filter's command is executed
exactly (so the next cycle warm-starts from a related problem). Each cycle also carries a
450-beam LiDAR scan of the walls, the prop and every participant (``jppd_core.sim.lidar``), and
``--untracked`` of the participants (default 2) are left out of the tracks, so the filter's
barriers for unexplained scan points (``scan_obstacles``) are exercised. Each cycle is one
``filter.filter(...)`` call through the timing template (``last_latency_s``, wall clock) and the
thread's CPU time around the same call (``time.thread_time``: leaves out waiting for a core, so
it separates the filter's own work from CPU contention on a shared machine); the first
``--warmup`` cycles are not timed. ``--params`` passes filter parameters (JSON).

    python benchmarks/filter_latency.py            # --cycles 5000 --warmup 100 --seed 0 --kinematics holonomic,unicycle

``--closed-loop N`` measures a campaign instead: N closed-loop episodes of each shared-space
family (blind_corner, corridor_bottleneck, plaza_crossing; their own maps, 450-beam LiDAR and
participants), ``orca`` with the ``kalman`` tracker and ``cbf_qp``, on tuning seeds (suite seed
``--suite-seed``, default 10: episode seeds 2000 and up), every cycle's ``filter`` latency:

    python benchmarks/filter_latency.py --closed-loop 20
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from jppd_cbf import scenes  # noqa: E402
from jppd_cbf.cbf_qp import CbfQpFilter  # noqa: E402
from jppd_core.config import Lidar  # noqa: E402
from jppd_core.sim.lidar import simulate_scan  # noqa: E402
from jppd_core.testing import make_context  # noqa: E402
from jppd_core.types import Command, LidarScan, RobotLimits  # noqa: E402

LIDAR = Lidar(beams=450, range_min=0.03, range_max=12.0, noise_std=0.01)

SIZE = 10.0
WALLS = np.array([[[0, 0], [SIZE, 0]], [[SIZE, 0], [SIZE, SIZE]], [[SIZE, SIZE], [0, SIZE]], [[0, SIZE], [0, 0]]],
                 dtype=float)
DISC = np.array([[5.0, 7.5, 0.4]])


def campaign(kinematics: str, cycles: int, warmup: int, seed: int, participants: int = 12,
             params: dict | None = None, untracked: int = 2) -> dict:
    rng = np.random.default_rng(seed)
    dt = 0.1
    limits = RobotLimits(kinematics, 0.2, 1.0, 1.5, 1.5)
    filt = CbfQpFilter(make_context(kinematics, limits=limits, control_period=dt), params or {})
    filt.reset(seed)
    pos = rng.uniform(1.0, SIZE - 1.0, (participants, 2))
    ang = rng.uniform(0, 2 * np.pi, participants)
    vel = rng.uniform(0.5, 1.4, participants)[:, None] * np.stack([np.cos(ang), np.sin(ang)], 1)
    radii = rng.uniform(0.2, 0.35, participants)
    goals = [np.array([1.0, 5.0]), np.array([9.0, 5.0])]
    robot, heading, v_robot, goal = goals[0].copy(), 0.0, np.zeros(2), 1
    lat, cpu, statuses, iters = [], [], {}, []
    for k in range(cycles + warmup):
        to_goal = goals[goal] - robot
        if np.linalg.norm(to_goal) < 0.3:
            goal = 1 - goal
            to_goal = goals[goal] - robot
        # planning frame: at the robot, x along the heading (unicycle) or toward the goal (holonomic)
        yaw = heading if kinematics == "unicycle" else float(np.arctan2(to_goal[1], to_goal[0]))
        c, s = np.cos(yaw), np.sin(yaw)
        R = np.array([[c, -s], [s, c]])
        to_frame = lambda p: (p - robot) @ R  # noqa: E731
        goal_f = to_frame(goals[goal])
        if kinematics == "unicycle":
            bearing = float(np.arctan2(goal_f[1], goal_f[0]))
            nominal = Command(limits.max_speed * max(np.cos(bearing), 0.0), 0.0,
                              float(np.clip(2.0 * bearing, -limits.max_yaw_rate, limits.max_yaw_rate)))
        else:
            nominal = Command(limits.max_speed, 0.0, 0.0)
        segs = to_frame(WALLS.reshape(-1, 2)).reshape(-1, 2, 2)
        disc = np.column_stack([to_frame(DISC[:, :2]), DISC[:, 2]])
        seen = slice(untracked, None)  # the first `untracked` participants are in the scan only
        scene = scenes.Scene(limits, dt, v_robot @ R, to_frame(pos[seen]), vel[seen] @ R, radii[seen], segs, disc,
                             nominal, 1.5, 0.05, 0.15, stamp=k * dt)
        request = scene.request()
        everyone = np.concatenate([np.column_stack([pos, radii]), DISC])
        angles, ranges = simulate_scan(robot, heading, LIDAR, everyone, WALLS, rng)
        scan = LidarScan(k * dt, angles + heading - yaw, ranges, LIDAR.range_min, LIDAR.range_max)
        request = dataclasses.replace(request, observation=dataclasses.replace(request.observation, scan=scan))
        c0 = time.thread_time()
        res = filt.filter(request)
        c1 = time.thread_time()
        if k >= warmup:
            lat.append(filt.last_latency_s)
            cpu.append(c1 - c0)
            key = res.status if res.status != "brake" else f"brake ({res.diagnostics.get('reason')})"
            statuses[key] = statuses.get(key, 0) + 1
            iters.append(res.diagnostics.get("iterations", 0) if res.status in ("corrected", "released") else -1)
        v_cmd = np.array([res.command.vx, res.command.vy]) @ R.T
        v_robot = v_cmd
        robot = robot + v_robot * dt
        heading += res.command.yaw_rate * dt
        pos += vel * dt
        for d in range(2):  # bounce off the walls
            low, high = pos[:, d] < radii, pos[:, d] > SIZE - radii
            vel[low | high, d] *= -1
        if k % 50 == 0:  # new random headings keep the traffic varied
            j = rng.integers(participants)
            a = rng.uniform(0, 2 * np.pi)
            vel[j] = np.linalg.norm(vel[j]) * np.array([np.cos(a), np.sin(a)])
    lat_ms, cpu_ms = np.array(lat) * 1e3, np.array(cpu) * 1e3
    return {"kinematics": kinematics, "cycles": cycles, "median_ms": float(np.median(lat_ms)),
            "p95_ms": float(np.percentile(lat_ms, 95)),
            "p99_ms": float(np.percentile(lat_ms, 99)), "max_ms": float(lat_ms.max()), "statuses": statuses,
            "cpu_median_ms": float(np.median(cpu_ms)), "cpu_p95_ms": float(np.percentile(cpu_ms, 95)),
            "cpu_p99_ms": float(np.percentile(cpu_ms, 99)), "cpu_max_ms": float(cpu_ms.max()),
            "solved_median_ms": float(np.median([x for x, it in zip(lat_ms, iters) if it >= 0] or [np.nan])),
            "iterations_p99": float(np.percentile([it for it in iters if it >= 0] or [0], 99)),
            "exact_fallbacks": int(filt.counters.get("exact_fallbacks", 0))}


FAMILIES = ("blind_corner", "corridor_bottleneck", "plaza_crossing")


def closed_loop(episodes: int, suite_seed: int, params: dict) -> None:
    """Filter latency [ms] of every cycle of ``episodes`` closed-loop episodes per family."""
    from pathlib import Path

    from jppd_core.config import ComponentSpec
    from jppd_core.loop import build_stack
    from jppd_core.registry import Registry
    from jppd_core.runner import run_episodes
    from jppd_core.scenario_loading import load_scenario

    assert suite_seed >= 5, "evaluation episode seeds are 0-999: tune and measure on suite seeds >= 5"
    registry, pooled = Registry.load(), []
    for family in FAMILIES:
        scenario = load_scenario(Path(__file__).resolve().parents[1] / "scenarios" / f"{family}.yaml")
        overrides = {"planner": ComponentSpec(type="orca"), "tracker": ComponentSpec(type="kalman"),
                     "safety_filter": ComponentSpec(type="cbf_qp", params=params)}
        t0 = time.perf_counter()
        result = run_episodes(scenario, build_stack(scenario, registry, overrides=overrides), episodes,
                              seed=suite_seed, keep_histories=True)
        ms = np.concatenate([np.asarray(h.latencies["filter"], dtype=float) for h in result.histories]) * 1e3
        ms = ms[np.isfinite(ms)]
        pooled.append(ms)
        print(f"{family}: {episodes} episodes, {len(ms)} cycles, filter median {np.median(ms):.3f} ms, "
              f"p95 {np.percentile(ms, 95):.3f} ms, p99 {np.percentile(ms, 99):.3f} ms, max {ms.max():.3f} ms "
              f"({time.perf_counter() - t0:.0f} s)", flush=True)
    ms = np.concatenate(pooled)
    print(f"all families: {len(ms)} cycles, filter median {np.median(ms):.3f} ms, p95 {np.percentile(ms, 95):.3f} ms, "
          f"p99 {np.percentile(ms, 99):.3f} ms, max {ms.max():.3f} ms")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cycles", type=int, default=5000)
    ap.add_argument("--warmup", type=int, default=100)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--kinematics", default="holonomic,unicycle")
    ap.add_argument("--untracked", type=int, default=2, help="participants seen by the LiDAR but not tracked")
    ap.add_argument("--params", default="{}", help='filter parameters as JSON, e.g. \'{"solver": "osqp"}\'')
    ap.add_argument("--closed-loop", type=int, default=0, metavar="N",
                    help="instead: N closed-loop episodes per shared-space family (orca, kalman, cbf_qp)")
    ap.add_argument("--suite-seed", type=int, default=10, help="--closed-loop: suite seed (10: episode seeds 2000+)")
    args = ap.parse_args()
    params = json.loads(args.params)
    print(f"load average {os.getloadavg()[0]:.2f}")
    if args.closed_loop:
        closed_loop(args.closed_loop, args.suite_seed, params)
        return
    for kin in args.kinematics.split(","):
        t0 = time.perf_counter()
        r = campaign(kin, args.cycles, args.warmup, args.seed, params=params, untracked=args.untracked)
        print(f"{kin}: {r['cycles']} cycles, wall clock median {r['median_ms']:.3f} ms, p95 {r['p95_ms']:.3f} ms, "
              f"p99 {r['p99_ms']:.3f} ms, max {r['max_ms']:.3f} ms; thread CPU time median {r['cpu_median_ms']:.3f} ms, "
              f"p95 {r['cpu_p95_ms']:.3f} ms, p99 {r['cpu_p99_ms']:.3f} ms, max {r['cpu_max_ms']:.3f} ms; cycles that solved a QP: median {r['solved_median_ms']:.3f} ms; "
              f"OSQP iterations p99 {r['iterations_p99']:.0f}; exact solver fell back to OSQP {r['exact_fallbacks']}x; "
              f"statuses {r['statuses']} "
              f"({time.perf_counter() - t0:.0f} s)", flush=True)


if __name__ == "__main__":
    main()
