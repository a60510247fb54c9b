"""Constant-velocity Kalman filter of one track (filterpy), state (x, y, vx, vy) in the world frame.

The time step comes from the stamps, so it varies; the process noise is the continuous white
acceleration model (spectral density ``q`` [m^2/s^3] per axis) integrated over that step.
filterpy's ``update`` uses the Joseph form; both steps symmetrise P afterwards, so P stays
symmetric positive definite over long runs with random time steps (SAFETY.md figure 9,
``benchmarks/kalman_covariance.py``).
"""

from __future__ import annotations

import numpy as np

# filterpy is the [kalman] extra: without it, building the tracker is refused in one line naming
# the extra (jppd_core.registry.missing_extra); registering it needs no filterpy (plugin.py)
from filterpy.kalman import KalmanFilter

H_POSITION = np.array([[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0]])  # z = (x, y)


def transition(dt: float) -> np.ndarray:
    """(4, 4) constant-velocity transition over ``dt`` [s]."""
    f = np.eye(4)
    f[0, 2] = f[1, 3] = dt
    return f


def process_noise(dt: float, q: float) -> np.ndarray:
    """(4, 4) discretised white-acceleration noise over ``dt`` [s], density ``q`` [m^2/s^3] per axis."""
    a, b, c = q * dt**3 / 3.0, q * dt**2 / 2.0, q * dt
    return np.array([[a, 0.0, b, 0.0], [0.0, a, 0.0, b], [b, 0.0, c, 0.0], [0.0, b, 0.0, c]])


def new_filter(position: np.ndarray, position_std: float, velocity_std: float, measurement_std: float) -> KalmanFilter:
    """A filter at ``position`` (2,) [m] with unknown velocity (zero mean, ``velocity_std`` [m/s])."""
    kf = KalmanFilter(dim_x=4, dim_z=2)
    kf.x = np.array([[position[0]], [position[1]], [0.0], [0.0]])
    kf.P = np.diag([position_std**2, position_std**2, velocity_std**2, velocity_std**2])
    kf.H = H_POSITION.copy()
    kf.R = np.eye(2) * measurement_std**2
    return kf


def _symmetrise(kf: KalmanFilter) -> None:
    kf.P = 0.5 * (kf.P + kf.P.T)


def predict(kf: KalmanFilter, dt: float, q: float) -> None:
    """Advance ``kf`` by ``dt`` [s] > 0 with process noise density ``q`` [m^2/s^3]."""
    kf.predict(F=transition(dt), Q=process_noise(dt, q))
    _symmetrise(kf)


def update(kf: KalmanFilter, z: np.ndarray) -> None:
    """Fuse a position measurement ``z`` (2,) [m] (Joseph form, then symmetrised)."""
    kf.update(np.asarray(z, dtype=np.float64).reshape(2, 1))
    _symmetrise(kf)


def extrapolate(x: np.ndarray, p: np.ndarray, dt: float, q: float) -> tuple[np.ndarray, np.ndarray]:
    """State (4,) and covariance (4, 4) predicted ``dt`` >= 0 [s] ahead without touching a filter."""
    if dt <= 0.0:
        return x.copy(), p.copy()
    f = transition(dt)
    pp = f @ p @ f.T + process_noise(dt, q)
    return f @ x, 0.5 * (pp + pp.T)
