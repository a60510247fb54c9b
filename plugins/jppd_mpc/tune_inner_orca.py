"""Choose ``sicnav``'s inner ORCA parameters on tuning seeds (>= 1000) by response error.

The inner model predicts how a participant's motion answers the robot. This script plays episodes
(episode seeds ``--seed`` .. ``--seed + --episodes - 1``, all >= 1000) of the shared-space families
with ``mpc_cv`` driving and keeps, for every cycle and every participant within ``--radius`` of the
robot that stays active for the next ``--steps`` periods, the robot's executed path over them and
the participant's actual positions. For each grid point the inner ORCA
(``sicnav.inner_orca_numpy``, preferred velocity = the participant's current velocity, i.e. the
constant-velocity forecast) is rolled out along the robot's actual path and its average
displacement error is compared with constant velocity (no response). Ground truth comes from the
recorded histories, never from the simulator's parameters. The data are cached in ``--cache``.

    python -m jppd_mpc.tune_inner_orca --episodes 2      # --seed 1000 --radius 3.0 --steps 10
"""

from __future__ import annotations

import argparse
import itertools
import os

import numpy as np

from jppd_mpc.sicnav import SicnavParams, inner_orca_numpy

FAMILIES = ("plaza_crossing", "corridor_bottleneck", "blind_corner")


def collect(episodes: int, seed: int, radius: float, steps: int) -> dict[str, np.ndarray]:
    """Robot paths (S, steps + 1, 2), velocities (S, steps, 2), participants' p, v (S, 2), futures (S, steps, 2), R (S,)."""
    from jppd_core.config import ComponentSpec
    from jppd_core.loop import ClosedLoop, build_stack
    from jppd_core.registry import Registry
    from jppd_core.scenario_loading import load_scenario

    registry = Registry.load()
    keys = ("robot_pos", "robot_vel", "p", "v", "future", "rsum")
    out: dict[str, list] = {k: [] for k in keys}
    for family in FAMILIES:
        sc = load_scenario(f"scenarios/{family}.yaml")
        stack = build_stack(sc, registry, overrides={"planner": ComponentSpec(type="mpc_cv")})
        loop = ClosedLoop(sc, stack, compute_twin=False, keep_predictions=False)
        for e in range(episodes):
            h = loop.run(seed + e)
            tr = h.participants
            for t in range(len(h.times) - steps - 1):
                rp = h.robot_positions[t: t + steps + 1]
                rv = h.robot_velocities[t + 1: t + steps + 1]
                for j in range(tr.positions.shape[1]):
                    if not tr.active[t: t + steps + 1, j].all():
                        continue
                    if np.linalg.norm(tr.positions[t, j] - rp[0]) - h.participant_radii[j] - h.robot_radius > radius:
                        continue
                    for k, val in zip(keys, (rp, rv, tr.positions[t, j], tr.velocities[t, j],
                                             tr.positions[t + 1: t + steps + 1, j],
                                             h.participant_radii[j] + h.robot_radius)):
                        out[k].append(val)
    return {k: np.array(v) for k, v in out.items()}


def displacement_error(params: SicnavParams | None, data: dict[str, np.ndarray], dt: float) -> float:
    """Mean [m] position error over the rollout; ``params=None``: constant velocity."""
    v, p = data["v"], data["p"]
    steps = data["future"].shape[1]
    if params is None:
        pred = p[:, None] + v[:, None] * dt * np.arange(1, steps + 1)[None, :, None]
    else:
        vmax = np.maximum(params.orca_speed_factor * np.linalg.norm(v, axis=1), params.orca_min_speed)
        v_pref = np.repeat(v[:, None], steps, axis=1)
        vel, *_ = inner_orca_numpy(params, np.swapaxes(data["robot_pos"], 0, 1), np.swapaxes(data["robot_vel"], 0, 1),
                                   p, v, v_pref, data["rsum"] + params.orca_radius_margin, vmax, dt)
        pred = p[:, None] + np.cumsum(vel * dt, axis=1)
    return float(np.mean(np.linalg.norm(pred - data["future"], axis=-1)))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, default=2)
    ap.add_argument("--seed", type=int, default=1000)
    ap.add_argument("--radius", type=float, default=3.0)
    ap.add_argument("--steps", type=int, default=10)
    ap.add_argument("--cache", default="/tmp/jppd_runs/mpc_tune/data.npz")
    args = ap.parse_args()
    if args.seed < 1000:
        raise SystemExit("tuning uses episode seeds >= 1000 (0-999 are evaluation seeds)")
    if os.path.exists(args.cache):
        data = dict(np.load(args.cache))
    else:
        data = collect(args.episodes, args.seed, args.radius, args.steps)
        os.makedirs(os.path.dirname(args.cache), exist_ok=True)
        np.savez(args.cache, **data)
    dt = 0.1
    print(f"{len(data['v'])} participant-cycles within {args.radius} m, {args.steps}-step rollouts; "
          f"constant velocity error {displacement_error(None, data, dt):.5f} m")
    results = []
    for tau, rho, margin in itertools.product((0.5, 1.0, 2.0, 3.0, 5.0), (0.25, 0.5, 0.75, 1.0), (0.0, 0.1, 0.2, 0.4)):
        p = SicnavParams(orca_time_horizon=tau, orca_responsibility=rho, orca_radius_margin=margin)
        results.append((displacement_error(p, data, dt), tau, rho, margin))
    for err, tau, rho, margin in sorted(results)[:10]:
        print(f"tau {tau:4.1f} s  rho {rho:4.2f}  margin {margin:3.1f} m  error {err:.5f} m")


if __name__ == "__main__":
    main()
