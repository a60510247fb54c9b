"""SAFETY.md figure 3: the actuator limits (``jppd_core.sim.robot.apply_actuator_limits``) hold per
sample over random commands that include NaN, +/-inf and values near the float64 maximum.

1e5 samples here; ``-m slow`` runs the 1e6 of the figure (about a minute on one core).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from jppd_core.sim.robot import apply_actuator_limits, brake_velocity
from jppd_core.types import RobotLimits

SPECIAL = np.array([np.nan, np.inf, -np.inf, 1e308, -1e308, 1.7e308, -1.7e308, 0.0, -0.0, 5e-324, 1e3, -1e3])


def _draw(rng: np.random.Generator, n: int) -> np.ndarray:
    """(n,) values: 30 % special (NaN, inf, 1e308, ...), the rest ordinary speeds up to 4 m/s."""
    out = rng.uniform(-4.0, 4.0, n)
    special = rng.random(n) < 0.3
    out[special] = rng.choice(SPECIAL, int(special.sum()))
    return out


def _check(n: int, seed: int) -> dict[str, int]:
    rng = np.random.default_rng(seed)
    kinds = rng.integers(0, 2, n)
    radius = rng.uniform(0.15, 0.4, n)
    vmax, amax, wmax = rng.uniform(0.3, 2.0, n), rng.uniform(0.5, 3.0, n), rng.uniform(0.5, 3.0, n)
    dts = rng.choice([0.02, 0.05, 0.1, 0.2], n)
    heading = rng.uniform(-math.pi, math.pi, n)
    cmd = np.stack([_draw(rng, n), _draw(rng, n)], axis=1)
    yaw = _draw(rng, n)
    # the current state is one the base can be in: within the speed limit (along the heading for a
    # unicycle), sometimes exactly on it
    cur_speed = vmax * np.where(rng.random(n) < 0.1, 1.0, rng.uniform(0, 1, n))
    cur_dir = np.where(kinds[:, None] == 1, np.stack([np.cos(heading), np.sin(heading)], 1),
                       np.stack([np.cos(a := rng.uniform(-math.pi, math.pi, n)), np.sin(a)], 1))
    cur_sign = np.where((kinds == 1) & (rng.random(n) < 0.2), -1.0, 1.0)
    cur = cur_dir * (cur_speed * cur_sign)[:, None]
    v = np.empty((n, 2))
    w = np.empty(n)
    rejected = np.empty(n, bool)
    brake = np.empty((n, 2))
    lims = [RobotLimits("unicycle" if kinds[i] else "holonomic", float(radius[i]), float(vmax[i]), float(amax[i]),
                        float(wmax[i])) for i in range(n)]
    with np.errstate(over="ignore", invalid="ignore"):
        for i in range(n):
            out = apply_actuator_limits(cur[i], float(heading[i]), cmd[i], float(yaw[i]), lims[i], float(dts[i]))
            v[i], w[i], rejected[i] = out.velocity, out.yaw_rate, out.rejected_non_finite
            brake[i] = brake_velocity(cur[i], lims[i].max_accel, float(dts[i]))
    finite_cmd = np.all(np.isfinite(cmd), axis=1) & np.isfinite(yaw)
    checks = {
        "finite": np.all(np.isfinite(v), axis=1) & np.isfinite(w),
        "speed": np.hypot(v[:, 0], v[:, 1]) <= vmax * (1 + 1e-12),
        "accel": np.hypot(v[:, 0] - cur[:, 0], v[:, 1] - cur[:, 1]) <= amax * dts * (1 + 1e-9) + 1e-12,
        "yaw_rate": np.abs(w) <= wmax,
        # a unicycle moves only along its heading
        "heading": (kinds == 0) | (np.abs(v[:, 0] * np.sin(heading) - v[:, 1] * np.cos(heading)) <= 1e-9),
        "flag": rejected == ~finite_cmd,
        "brake": finite_cmd | (np.all(np.abs(v - brake) <= 1e-12, axis=1) & (w == 0.0)),
    }
    for name, ok in checks.items():
        bad = np.flatnonzero(~ok)
        assert not len(bad), (f"{name} fails on {len(bad)} of {n}; first: cur {cur[bad[0]]}, cmd {cmd[bad[0]]}, "
                              f"yaw {yaw[bad[0]]}, {lims[bad[0]]}, dt {dts[bad[0]]} -> {v[bad[0]]}, {w[bad[0]]}")
    return {"non_finite_commands": int(np.count_nonzero(~finite_cmd)), "samples": n}


def test_actuator_limits_hold_per_sample_on_1e5_hostile_inputs() -> None:
    counts = _check(100_000, seed=0)
    assert counts["non_finite_commands"] > 20_000  # the hostile share really reached the actuator


@pytest.mark.slow
def test_actuator_limits_hold_per_sample_on_1e6_hostile_inputs() -> None:
    counts = _check(1_000_000, seed=1)
    assert counts["non_finite_commands"] > 200_000


# ------------------------------------------------------------------ reported, not fixed here
LIMITS = RobotLimits("holonomic", 0.2, 1.0, 1.5, 1.5)


@pytest.mark.parametrize("kinematics", ["holonomic", "unicycle"])
def test_pushed_base_decelerates_within_the_acceleration_limit(kinematics: str) -> None:
    lim = RobotLimits(kinematics, 0.2, 1.0, 1.5, 1.5)
    out = apply_actuator_limits(np.array([2.0, 0.0]), 0.0, np.array([2.0, 0.0]), 0.0, lim, 0.1)
    assert abs(float(np.linalg.norm(out.velocity)) - 2.0) <= lim.max_accel * 0.1 + 1e-12


@pytest.mark.parametrize("kinematics", ["holonomic", "unicycle"])
def test_non_finite_current_velocity_never_reaches_the_base(kinematics: str) -> None:
    lim = RobotLimits(kinematics, 0.2, 1.0, 1.5, 1.5)
    out = apply_actuator_limits(np.array([np.nan, 0.0]), 0.0, np.array([0.5, 0.0]), 0.0, lim, 0.1)
    assert np.all(np.isfinite(out.velocity))
