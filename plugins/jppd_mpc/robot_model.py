"""The robot's motion model as CasADi expressions, with its hard limits and warm-start guesses.

Holonomic base: the decision variables are the commanded planar velocities ``u_k`` (K, 2); the
robot moves ``p_k = p_{k-1} + u_k dt`` (what the loop executes: the command is held for one
period), with ``|u_k| <= max_speed`` and ``|u_k - u_{k-1}| <= max_accel dt`` (``u_0`` the
current velocity) as smooth convex quadratic constraints.

Unicycle base: the decision variables are forward speeds ``v_k`` in [0, max_speed] and yaw
rates ``w_k`` in [-max_yaw_rate, max_yaw_rate] (box bounds) with ``|v_k - v_{k-1}| <= max_accel
dt`` (linear rows); heading ``th_k = th_{k-1} + w_k dt`` and position by the midpoint rule
``p_k = p_{k-1} + v_k dt (cos, sin)(th_{k-1} + w_k dt / 2)``.

Either way the robot's positions are expressions of the K-step control sequence (single
shooting), which keeps the NLP small (2 K robot variables).
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from jppd_core.types import Frame2D, RobotLimits


@dataclass
class RobotExpressions:
    """The robot part of an NLP: variables, parameters, positions and hard constraints."""

    w: ca.SX  # (2K,) decision variables (holonomic: u_x, u_y per step; unicycle: v then w)
    lbw: np.ndarray  # (2K,) lower bounds
    ubw: np.ndarray  # (2K,) upper bounds
    p: ca.SX  # parameters: holonomic (2,) current velocity; unicycle (2,) forward speed, heading
    positions: list  # K expressions (2,) [m], planning frame, at (k + 1) dt
    velocities: list  # K expressions (2,) [m/s] planar velocity of each step
    g: ca.SX  # hard constraints
    lbg: np.ndarray
    ubg: np.ndarray
    effort: ca.SX  # scalar: sum of squared control changes (smoothness cost)


def build_robot(limits: RobotLimits, dt: float, steps: int, yaw_weight: float = 0.1) -> RobotExpressions:
    """CasADi expressions of the robot over ``steps`` periods of ``dt`` [s] (see module doc)."""
    K = steps
    if limits.kinematics == "holonomic":
        w = ca.SX.sym("u", 2 * K)
        v0 = ca.SX.sym("v0", 2)
        u = [w[2 * k: 2 * k + 2] for k in range(K)]
        positions, g, effort = [], [], 0
        pos = ca.SX.zeros(2)
        prev = v0
        for k in range(K):
            pos = pos + u[k] * dt
            positions.append(pos)
            g.append(ca.sumsqr(u[k]))
            g.append(ca.sumsqr(u[k] - prev))
            effort = effort + ca.sumsqr(u[k] - prev)
            prev = u[k]
        big = np.full(2 * K, limits.max_speed)
        lbg = np.full(2 * K, -np.inf)
        ubg = np.tile([limits.max_speed**2, (limits.max_accel * dt) ** 2], K)
        return RobotExpressions(w, -big, big, v0, positions, u, ca.vertcat(*g), lbg, ubg, effort)
    v = ca.SX.sym("v", K)
    om = ca.SX.sym("w", K)
    par = ca.SX.sym("v0", 2)  # forward speed now, heading in the planning frame
    positions, velocities, g, effort = [], [], [], 0
    pos, th, prev = ca.SX.zeros(2), par[1], par[0]
    prev_w = 0
    for k in range(K):
        mid = th + om[k] * dt / 2
        direction = ca.vertcat(ca.cos(mid), ca.sin(mid))
        pos = pos + v[k] * dt * direction
        th = th + om[k] * dt
        positions.append(pos)
        velocities.append(v[k] * ca.vertcat(ca.cos(th), ca.sin(th)))
        g.append(v[k] - prev)
        effort = effort + (v[k] - prev) ** 2 + yaw_weight * (om[k] - prev_w) ** 2 * dt
        prev, prev_w = v[k], om[k]
    lbw = np.concatenate([np.zeros(K), np.full(K, -limits.max_yaw_rate)])
    ubw = np.concatenate([np.full(K, limits.max_speed), np.full(K, limits.max_yaw_rate)])
    a = limits.max_accel * dt
    return RobotExpressions(ca.vertcat(v, om), lbw, ubw, par, positions, velocities, ca.vertcat(*g),
                            np.full(K, -a), np.full(K, a), effort)


def robot_parameters(limits: RobotLimits, velocity: np.ndarray, heading: float) -> np.ndarray:
    """(2,) the values of ``RobotExpressions.p`` for the current planning-frame state."""
    vel = np.asarray(velocity, dtype=np.float64)
    if limits.kinematics == "holonomic":
        return vel.copy()
    forward = float(vel @ np.array([np.cos(heading), np.sin(heading)]))
    return np.array([float(np.clip(forward, 0.0, limits.max_speed)), float(heading)])


def rollout(limits: RobotLimits, w: np.ndarray, dt: float, heading: float = 0.0) -> np.ndarray:
    """(K, 2) [m] planning-frame positions of a control sequence ``w`` (numpy twin of the model)."""
    w = np.asarray(w, dtype=np.float64)
    K = len(w) // 2
    if limits.kinematics == "holonomic":
        return np.cumsum(w.reshape(K, 2) * dt, axis=0)
    v, om = w[:K], w[K:]
    th = heading + np.concatenate([[0.0], np.cumsum(om * dt)])
    mid = th[:-1] + om * dt / 2
    return np.cumsum(np.stack([v * dt * np.cos(mid), v * dt * np.sin(mid)], axis=-1), axis=0)


def braking_guess(limits: RobotLimits, velocity: np.ndarray, heading: float, dt: float, steps: int) -> np.ndarray:
    """(2K,) a cold-start guess: keep the current direction and brake at the acceleration limit.

    Never a straight line through whoever stands ahead (that guess makes ipopt report local
    infeasibility): braking stays close to where the robot already is.
    """
    vel = np.asarray(velocity, dtype=np.float64)
    speed = float(np.linalg.norm(vel))
    scale = np.maximum(speed - limits.max_accel * dt * np.arange(1, steps + 1), 0.0) / max(speed, 1e-9)
    if limits.kinematics == "holonomic":
        return (scale[:, None] * vel[None]).reshape(-1)
    forward = robot_parameters(limits, vel, heading)[0]
    return np.concatenate([scale * forward if speed > 1e-9 else np.zeros(steps), np.zeros(steps)])


def to_world(limits: RobotLimits, w: np.ndarray, frame: Frame2D) -> np.ndarray:
    """A solution ``w`` (2K,) stored frame-free: holonomic velocities rotated into the world frame."""
    w = np.asarray(w, dtype=np.float64).copy()
    if limits.kinematics == "holonomic":
        return frame.vectors_to_world(w.reshape(-1, 2)).reshape(-1)
    return w  # forward speed and yaw rate do not depend on the frame


def shifted_guess(limits: RobotLimits, stored: np.ndarray, frame: Frame2D, shift: int) -> np.ndarray:
    """(2K,) the stored world-frame solution advanced by ``shift`` steps, in ``frame``.

    The first ``shift`` controls have been executed; the last one is held to refill the horizon.
    """
    if limits.kinematics == "holonomic":
        u = frame.vectors_to_frame(np.asarray(stored).reshape(-1, 2))
        K = len(u)
        idx = np.minimum(np.arange(K) + shift, K - 1)
        return u[idx].reshape(-1)
    K = len(stored) // 2
    idx = np.minimum(np.arange(K) + shift, K - 1)
    return np.concatenate([stored[:K][idx], stored[K:][idx]])
