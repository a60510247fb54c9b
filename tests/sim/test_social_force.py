"""Social force participant model: behaviour, exactness, and the force against its potential."""

from __future__ import annotations

import math

import numpy as np
import pytest

from jppd_core.sim.social_force import SocialForceParams, social_force_velocities

DT = 0.1
CORRIDOR = np.array([[[-10.0, 0.0], [10.0, 0.0]], [[-10.0, 1.8], [10.0, 1.8]]])  # 1.8 m wide


def _toward(pos, goal, speed):
    d = goal - pos
    n = np.sqrt(d[:, 0] ** 2 + d[:, 1] ** 2)
    return d / np.maximum(n, 1e-9)[:, None] * np.minimum(speed, n / 0.5)[:, None]


def _simulate(pos, goal, rad, vmax, perc, steps=100, segs=None, pref_fn=None, params=SocialForceParams()):
    """Integrate positions with the returned velocities; returns (T+1, N, 2) positions."""
    pos = pos.astype(float).copy()
    vel = np.zeros_like(pos)
    traj = [pos.copy()]
    for _ in range(steps):
        pref = _toward(pos, goal, vmax) if pref_fn is None else pref_fn(pos)
        vel = social_force_velocities(pos, vel, rad, pref, vmax, perc, DT, segs, params=params)
        pos = pos + vel * DT
        traj.append(pos.copy())
    return np.array(traj)


def _clearance(traj, rad, i, j):
    d = traj[:, i] - traj[:, j]
    return np.sqrt(d[:, 0] ** 2 + d[:, 1] ** 2) - rad[i] - rad[j]


def _random_scene(rng, n):
    pos = rng.uniform(-2.5, 2.5, (n, 2))
    vel = rng.normal(0.0, 0.6, (n, 2))
    rad = rng.uniform(0.2, 0.45, n)
    pref = rng.normal(0.0, 1.0, (n, 2))
    vmax = rng.uniform(0.3, 1.8, n)
    perc = rng.random((n, n)) < 0.8
    segs = np.concatenate([CORRIDOR - (0.0, 0.9), rng.uniform(-3, 3, (6, 2, 2))])
    vis = rng.random((n, len(segs))) < 0.8
    return pos, vel, rad, pref, vmax, perc, segs, vis


# -------------------------------------------------------------------------------- behaviour
@pytest.mark.parametrize("speed", [0.8, 1.3, 1.8])
def test_head_on_pair_passes_with_positive_clearance(speed):
    pos = np.array([[-4.0, 0.05], [4.0, -0.05]])
    goal = np.array([[4.0, 0.05], [-4.0, -0.05]])
    rad = np.array([0.25, 0.3])
    traj = _simulate(pos, goal, rad, np.array([speed, speed]), np.ones((2, 2), bool), steps=150)
    assert _clearance(traj, rad, 0, 1).min() > 0.0
    assert traj[-1, 0, 0] > 3.5 and traj[-1, 1, 0] < -3.5


def test_exact_head_on_pair_stops_short():
    # Perfect symmetry leaves no lateral force (a known property of the model): they must stop.
    pos = np.array([[-4.0, 0.0], [4.0, 0.0]])
    rad = np.array([0.25, 0.3])
    traj = _simulate(pos, -pos, rad, np.array([1.5, 1.5]), np.ones((2, 2), bool))
    assert _clearance(traj, rad, 0, 1).min() > 0.0


@pytest.mark.parametrize("offset", [0.0, 0.1])
@pytest.mark.parametrize("speed", [1.3, 1.8])
def test_reactive_agent_avoids_stationary_non_reactive_agent(offset, speed):
    rad = np.array([0.25, 0.3])
    perc = np.array([[False, True], [False, False]])
    pos = np.array([[-4.0, offset], [0.0, 0.0]])
    goal = np.array([[4.0, offset], [0.0, 0.0]])
    traj = _simulate(pos, goal, rad, np.array([speed, 0.0]), perc)
    assert _clearance(traj, rad, 0, 1).min() > 0.0
    assert np.array_equal(traj[-1, 1], [0.0, 0.0])
    if offset:
        assert traj[-1, 0, 0] > 3.5


def test_inattentive_agent_collides():
    rad = np.array([0.25, 0.3])
    pos = np.array([[-4.0, 0.1], [0.0, 0.0]])
    goal = np.array([[4.0, 0.1], [0.0, 0.0]])
    traj = _simulate(pos, goal, rad, np.array([1.4, 0.0]), np.zeros((2, 2), bool))
    assert _clearance(traj, rad, 0, 1).min() < -0.3


def test_agent_along_corridor_wall_does_not_penetrate():
    rad = np.array([0.3])
    for ang_deg, speed, y0 in [(-10.0, 1.5, 0.35), (-90.0, 1.8, 0.9)]:  # grazing and straight at it
        ang = math.radians(ang_deg)
        pref = np.array([[speed * math.cos(ang), speed * math.sin(ang)]])
        traj = _simulate(
            np.array([[-8.0, y0]]), None, rad, np.array([speed]), np.zeros((1, 1), bool),
            segs=CORRIDOR, pref_fn=lambda p: pref,
        )
        assert (traj[:, 0, 1] - rad[0]).min() > 0.0
        if ang_deg > -45.0:
            assert traj[-1, 0, 0] > 4.0


@pytest.mark.parametrize("radii", [(0.25, 0.3), (0.25, 0.45)])
def test_two_walkers_pass_in_a_corridor(radii):
    # The wall defaults are tuned for this: HM1995's point-walker walls squeeze the pair together.
    rad = np.array(radii)
    pos = np.array([[-6.0, 0.95], [6.0, 0.85]])
    goal = np.array([[8.0, 0.95], [-8.0, 0.85]])
    traj = _simulate(pos, goal, rad, np.array([1.3, 1.3]), np.ones((2, 2), bool), steps=150, segs=CORRIDOR)
    assert _clearance(traj, rad, 0, 1).min() > 0.0
    assert (traj[:, :, 1] - rad).min() > 0.0 and (1.8 - traj[:, :, 1] - rad).min() > 0.0
    assert traj[-1, 0, 0] > 5.0 and traj[-1, 1, 0] < -5.0


def test_output_never_exceeds_max_speed_and_inactive_rows_unchanged():
    rng = np.random.default_rng(5)
    for _ in range(60):
        n = int(rng.integers(2, 14))
        pos, vel, rad, pref, vmax, perc, segs, vis = _random_scene(rng, n)
        pos *= 0.3  # crowded: overlaps and huge forces
        pos[0] = pos[1]  # exactly coincident agents too
        act = rng.random(n) < 0.75
        vel[~act] = np.nan
        out = social_force_velocities(pos, vel, rad, pref, vmax, perc, DT, segs, vis, active=act)
        sp = np.sqrt(out[act, 0] ** 2 + out[act, 1] ** 2)
        assert np.all(np.isfinite(out[act]))
        assert np.all(sp <= vmax[act])
        assert np.array_equal(out[~act], vel[~act], equal_nan=True)


def test_inactive_agent_exerts_no_force():
    rng = np.random.default_rng(3)
    pos, vel, rad, pref, vmax, perc, segs, vis = _random_scene(rng, 8)
    perc[:] = True
    act = np.ones(8, bool)
    act[2] = False
    far = pos.copy()
    far[2] = (500.0, 500.0)
    a = social_force_velocities(pos, vel, rad, pref, vmax, perc, DT, segs, vis, active=act)
    b = social_force_velocities(far, vel, rad, pref, vmax, perc, DT, segs, vis, active=act)
    assert np.array_equal(a, b)


@pytest.mark.parametrize("seed", range(4))
def test_unperceived_agent_equals_far_away_agent_bit_for_bit(seed):
    rng = np.random.default_rng(seed)
    n, j = 9, 4
    pos, vel, rad, pref, vmax, perc, segs, vis = _random_scene(rng, n)
    perc[:, j] = False
    perc[j, :] = False
    vis[j, :] = False
    far = pos.copy()
    far[j] = (1.0e3, -1.0e3)
    near = pos.copy()
    near[j] = pos[(j + 1) % n] + (0.1, 0.0)
    state_far, state_near = (far, vel.copy()), (near, vel.copy())
    for _ in range(30):
        outs = [
            social_force_velocities(p, v, rad, pref, vmax, perc, DT, segs, vis)
            for p, v in (state_far, state_near)
        ]
        assert np.array_equal(outs[0], outs[1])
        state_far = (state_far[0] + outs[0] * DT, outs[0])
        state_near = (state_near[0] + outs[1] * DT, outs[1])
    # Perceived by everyone but beyond the cutoff: also exactly nothing.
    perc_all = perc.copy()
    perc_all[:, j] = True
    beyond = pos.copy()
    beyond[j] = pos.mean(axis=0) + (60.0, 0.0)
    params = SocialForceParams(cutoff=4.0)
    a = social_force_velocities(far, vel, rad, pref, vmax, perc, DT, segs, vis, params=params)
    b = social_force_velocities(beyond, vel, rad, pref, vmax, perc_all, DT, segs, vis, params=params)
    assert np.array_equal(a, b)
    # And a perceived neighbour inside the cutoff does change the result (not vacuous).
    k = (j + 1) % n
    perc_k = perc.copy()
    perc_k[k, j] = True
    c = social_force_velocities(near, vel, rad, pref, vmax, perc_k, DT, segs, vis)
    others = np.array([i for i in range(n) if i not in (j, k)])
    assert np.array_equal(a[others], c[others])
    assert not np.array_equal(a[k], c[k])


# ------------------------------------------------------------------- force vs its potential
def test_agent_force_is_minus_gradient_of_the_elliptical_potential():
    # Point agents (radius 0, so the gap vector is the centre offset), isotropic weight: the
    # acceleration change must be -grad V with V = V0 exp(-b / sigma), b of specification II.
    p = SocialForceParams(anisotropy=1.0, max_gradient=1e9, relaxation_time=1e12)
    rng = np.random.default_rng(1)

    def potential(r, y):
        s = math.hypot(*r) + math.hypot(r[0] - y[0], r[1] - y[1])
        b = 0.5 * math.sqrt(max(s * s - (y[0] ** 2 + y[1] ** 2), 0.0))
        return p.agent_strength * math.exp(-b / p.agent_range)

    checked = 0
    for _ in range(200):
        r = rng.uniform(-2.0, 2.0, 2)
        vi, vj = rng.normal(0, 1.0, 2), rng.normal(0, 1.0, 2)
        y = (vj - vi) * p.step_time
        if not 0.3 < math.hypot(*r) < 3.5:
            continue
        pos = np.array([r, [0.0, 0.0]])
        vel = np.array([vi, vj])
        out = social_force_velocities(
            pos, vel, np.zeros(2), vel, np.full(2, 1e9), np.array([[False, True], [False, False]]), 1.0,
            params=p,
        )
        force = out[0] - vi  # dt = 1 and no driving term: the velocity change is the force
        h = 1e-6
        grad = [
            (potential(r + e, y) - potential(r - e, y)) / (2 * h)
            for e in (np.array([h, 0.0]), np.array([0.0, h]))
        ]
        assert np.allclose(force, -np.array(grad), rtol=1e-4, atol=1e-6)
        checked += 1
    assert checked > 100


def test_non_positive_period_is_rejected():
    args = (np.zeros((1, 2)), np.zeros((1, 2)), np.ones(1), np.zeros((1, 2)), np.ones(1), np.zeros((1, 1), bool))
    with pytest.raises(ValueError, match="dt"):
        social_force_velocities(*args, 0.0)
    with pytest.raises(ValueError, match="relaxation_time"):
        social_force_velocities(*args, DT, params=SocialForceParams(relaxation_time=0.0))
