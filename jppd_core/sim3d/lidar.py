"""The planar LiDAR by MuJoCo ray casting, with the 2D simulator's noise and dropout.

Beams leave the sensor at ``world.mujoco.lidar_height`` on the chassis, horizontally at the
base's yaw (a 2D scanner stays planar in the arena's frame here: a tilt of the body by contact
would otherwise send beams into the floor). ``mj_multiRay`` finds the first geom along each
beam among walls, props and participants (geom groups ``RAY_GROUPS``; the robot and the floor
are not in them).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from jppd_core import config
from jppd_core.sim.lidar import beam_angles

# Geom groups: 0 walls and props, 1 floor, 2 participants, 3 the robot. Rays see 0 and 2.
STATIC_GROUP, FLOOR_GROUP, PARTICIPANT_GROUP, ROBOT_GROUP = 0, 1, 2, 3
RAY_GROUPS = np.array([1, 0, 1, 0, 0, 0], dtype=np.uint8)


def add_noise(true_ranges: np.ndarray, lidar: config.Lidar, rng: np.random.Generator) -> np.ndarray:
    """The 2D simulator's range noise and dropout (``jppd_core.sim.lidar.simulate_scan``) on (B,) ranges.

    The same draws in the same order (B standard normals, then B uniforms, whatever the beams
    hit), so the sensor stream's state after a scan does not depend on the world; a test checks
    this against ``simulate_scan`` bit for bit.
    """
    b = true_ranges.shape[0]
    noise = rng.standard_normal(b)
    drop = rng.random(b) < lidar.dropout
    ranges = true_ranges + lidar.noise_std * noise
    ranges[drop] = np.inf
    with np.errstate(invalid="ignore"):
        ranges[(ranges < lidar.range_min) | (ranges > lidar.range_max)] = np.inf
    return ranges


def cast_scan(mujoco: Any, model: Any, data: Any, origin: np.ndarray, heading: float,
              lidar: config.Lidar) -> tuple[np.ndarray, np.ndarray]:
    """Noise-free ranges of one scan.

    Args:
        mujoco: the module; model, data: the episode's MjModel / MjData (geom poses current).
        origin: (3,) [m] sensor position, world frame; heading: [rad] the sensor's x-axis.
        lidar: beams, field of view, range_max.
    Returns:
        angles (B,) [rad] sensor frame, ranges (B,) [m] (``inf``: nothing within range_max).
    """
    angles = beam_angles(lidar)
    a = angles + heading
    vec = np.zeros((a.shape[0], 3))
    vec[:, 0], vec[:, 1] = np.cos(a), np.sin(a)
    geomid = np.full(a.shape[0], -1, dtype=np.int32)
    dist = np.full(a.shape[0], -1.0)
    mujoco.mj_multiRay(model, data, np.asarray(origin, np.float64), vec.reshape(-1), RAY_GROUPS, 1, -1,
                       geomid, dist, None, a.shape[0], float(lidar.range_max))
    hit = (geomid >= 0) & (dist >= 0.0) & (dist <= lidar.range_max)
    return angles, np.where(hit, dist, np.inf)
