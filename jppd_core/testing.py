"""Conformance kit: the checks every registered component must pass, and synthetic inputs.

``check_component(kind, info, context)`` builds the component from its ``ComponentInfo`` with
default parameters and runs it on a small synthetic episode (``make_episode``): the planning frame
moves and turns with the robot, participants move at constant velocity, one arrives late and one
leaves, and there are a wall, a disc and a polygon prop. It checks, for every kind:

- the factory returns an instance of ``interfaces.BASE_CLASSES[kind]`` whose ``kind`` matches;
- ``reset(seed)`` owns randomness: two runs after ``reset(seed)`` on one instance and one run on a
  fresh instance give identical outputs (``diagnostics`` excluded: they may hold timings);
- the public method went through the timing template (``last_latency_s`` set, >= 0);
- outputs have the documented types and shapes, are finite and are in the planning frame (checked
  against the known ground truth of the synthetic scene);

and per kind: trackers reject a non-increasing stamp with ``ClockError`` (SAFETY.md rule 6);
predictors return (M, N, K, 2) futures with weights summing to 1; planners return a K-step
trajectory starting near the robot and a finite command (``vy == 0`` on a unicycle base);
guidance returns (M,) costs and a gradient of the shape of ``Y`` that matches finite differences;
safety filters return finite commands and never pass a non-finite nominal command through
(SAFETY.md rule 4). Failures raise ``ConformanceError`` (an ``AssertionError``) naming the
component and what was expected. No pytest import: plugins may use this kit in their own tests.

The ``make_*`` helpers build inputs that later tests can reuse.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from jppd_core.errors import ClockError
from jppd_core.hookspecs import ComponentInfo
from jppd_core.interfaces import (
    BASE_CLASSES,
    Component,
    ComponentContext,
    FilterInput,
    Guidance,
    GuidanceContext,
    Planner,
)
from jppd_core.types import (
    FILTER_STATUSES,
    Command,
    Detections,
    FilterResult,
    Forecast,
    Frame2D,
    Goal,
    Kinematics,
    LidarScan,
    Observation,
    Odometry,
    Plan,
    RobotLimits,
    RobotState,
    StaticMap,
    Tracks,
)


class ConformanceError(AssertionError):
    """A component broke the contract of its kind."""


def _expect(ok: bool, who: str, what: str) -> None:
    if not ok:
        raise ConformanceError(f"{who}: {what}")


# ------------------------------------------------------------------------ synthetic inputs
class ZeroGuidance(Guidance):
    """A guidance that is identically zero, put in ``make_context``'s ``context.guidance`` (and
    ``extras["guidance"]``)."""

    is_zero = True

    def _value_and_grad(self, joint: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        y = np.asarray(joint, dtype=np.float64)
        return np.zeros(y.shape[0]), np.zeros_like(y)


def make_limits(kinematics: Kinematics = "holonomic", radius: float = 0.3, max_speed: float = 1.0,
                max_accel: float = 1.5, max_yaw_rate: float = 1.5) -> RobotLimits:
    """Robot limits of a typical small base."""
    return RobotLimits(kinematics, radius, max_speed, max_accel, max_yaw_rate)


def make_context(
    kinematics: Kinematics = "holonomic",
    *,
    control_period: float = 0.1,
    horizon_steps: int = 8,
    history_steps: int = 4,
    seed: int = 0,
    limits: RobotLimits | None = None,
    device: str = "cpu",
    extras: dict[str, Any] | None = None,
    with_guidance: bool = True,
) -> ComponentContext:
    """A ``ComponentContext`` the way the closed loop builds one.

    With ``with_guidance`` (default) ``context.guidance`` (and ``extras["guidance"]``) holds a
    ``ZeroGuidance`` unless ``extras`` already names one, as ``build_stack`` puts the scenario's
    guidance there; ``extras["faults"]`` / ``extras["trust_checkpoint"]`` also fill the typed
    fields of those names.
    """
    base = ComponentContext(
        control_period=control_period,
        horizon_steps=horizon_steps,
        history_steps=history_steps,
        robot=limits or make_limits(kinematics),
        rng=np.random.default_rng(seed),
        device=device,
        extras={},
    )
    merged = dict(extras or {})
    if with_guidance and "guidance" not in merged:
        merged["guidance"] = ZeroGuidance(base)
    return dataclasses.replace(base, extras=merged, guidance=merged.get("guidance"), faults=merged.get("faults"),
                               trust_checkpoint=bool(merged.get("trust_checkpoint", False)))


@dataclass(frozen=True)
class SyntheticEpisode:
    """A small synthetic episode with its ground truth (world frame, constant velocities)."""

    observations: tuple[Observation, ...]
    ids: np.ndarray  # (P,) ids of every participant of the scene
    start_positions: np.ndarray  # (P, 2) [m] world positions at stamp ``start_stamp``
    velocities: np.ndarray  # (P, 2) [m/s] world velocities
    radii: np.ndarray  # (P,) [m]
    present: np.ndarray  # (T, P) bool, detected at step t
    start_stamp: float  # [s]
    world_map: StaticMap = field(repr=False)

    def truth(self, step: int, time: float | None = None) -> np.ndarray:
        """(P, 2) [m] every participant at ``time`` (default: step's stamp) in step's planning frame."""
        obs = self.observations[step]
        t = obs.stamp if time is None else time
        world = self.start_positions + self.velocities * (t - self.start_stamp)
        return obs.frame.points_to_frame(world)


def empty_tracks_supported() -> bool:
    """Whether ``types.Tracks`` can hold zero participants (the kit checks empty scenes only then)."""
    try:
        Tracks.empty(0.0, 2, 0.1)
    except ValueError:
        return False
    return True


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]


def raycast(angles: np.ndarray, circles: np.ndarray, segments: np.ndarray, range_max: float) -> np.ndarray:
    """(B,) [m] first hit of rays from the origin against circles (C, 3) and segments (S, 2, 2); inf if none."""
    d = np.stack([np.cos(angles), np.sin(angles)], axis=-1)  # (B, 2)
    hits = np.full(len(angles), np.inf)
    if len(circles):
        c, r = circles[:, :2], circles[:, 2]
        b = d @ c.T  # (B, C)
        disc = b**2 - (np.sum(c**2, axis=1) - r**2)[None]
        t = b - np.sqrt(np.maximum(disc, 0.0))
        t = np.where((disc >= 0) & (t > 0), t, np.inf)
        hits = np.minimum(hits, t.min(axis=1))
    if len(segments):
        a, e = segments[:, 0], segments[:, 1] - segments[:, 0]  # (S, 2)
        denom = _cross(d[:, None, :], e[None])  # (B, S)
        safe = np.where(np.abs(denom) > 1e-12, denom, np.nan)
        t = _cross(a[None], e[None]) / safe
        u = _cross(a[None], d[:, None, :]) / safe
        ok = np.isfinite(t) & (t > 0) & (u >= 0) & (u <= 1)
        hits = np.minimum(hits, np.where(ok, t, np.inf).min(axis=1))
    return np.where(hits <= range_max, hits, np.inf)


def observe_world(
    stamp: float,
    *,
    robot_position: np.ndarray,
    robot_yaw: float,
    robot_velocity: np.ndarray,
    goal: np.ndarray,
    ids: np.ndarray,
    positions: np.ndarray,
    velocities: np.ndarray,
    radii: np.ndarray,
    world_map: StaticMap,
    kinematics: Kinematics = "holonomic",
    robot_yaw_rate: float = 0.0,
    goal_tolerance: float = 0.3,
    beams: int = 90,
    range_max: float = 8.0,
) -> Observation:
    """What a perfect sensor suite reports of a world-frame state, in the planning frame.

    The planning frame sits at the robot, its x-axis along ``robot_yaw`` (unicycle) or toward the
    goal (holonomic). Positions, velocities and the goal are world-frame (2,) or (N, 2) arrays
    [m, m/s]; ``world_map`` is in world coordinates. ``beams = 0`` gives no scan.
    """
    robot_position = np.asarray(robot_position, dtype=np.float64)
    goal = np.asarray(goal, dtype=np.float64)
    to_goal = goal - robot_position
    frame_yaw = float(robot_yaw) if kinematics == "unicycle" else float(np.arctan2(to_goal[1], to_goal[0]))
    frame = Frame2D(origin=robot_position, yaw=frame_yaw)
    positions = np.asarray(positions, dtype=np.float64).reshape(-1, 2)
    radii = np.asarray(radii, dtype=np.float64).reshape(-1)
    local_map = world_map.transformed(frame)
    scan = None
    if beams:
        angles = np.linspace(-np.pi, np.pi, beams, endpoint=False)
        circles = np.concatenate([np.column_stack([frame.points_to_frame(positions), radii]).reshape(-1, 3),
                                  local_map.discs])
        scan = LidarScan(stamp, angles, raycast(angles, circles, local_map.all_segments(), range_max), 0.05,
                         range_max)
    robot_velocity = np.asarray(robot_velocity, dtype=np.float64)
    return Observation(
        stamp=stamp,
        frame=frame,
        robot=RobotState(stamp, np.zeros(2), frame.vectors_to_frame(robot_velocity), robot_yaw - frame_yaw,
                         robot_yaw_rate),
        goal=Goal(frame.points_to_frame(goal), goal_tolerance),
        scan=scan,
        odometry=Odometry(stamp, robot_velocity, robot_yaw_rate, np.array([*robot_position, robot_yaw])),
        detections=Detections(
            stamp=stamp,
            ids=np.asarray(ids, np.int64).reshape(-1),
            positions=frame.points_to_frame(positions).reshape(-1, 2),
            velocities=frame.vectors_to_frame(np.asarray(velocities, dtype=np.float64)).reshape(-1, 2),
            radii=radii,
            classes=tuple("pedestrian" for _ in range(len(radii))),
        ),
        static_map=local_map,
    )


def make_episode(
    steps: int = 6,
    *,
    n_participants: int = 3,
    dt: float = 0.1,
    seed: int = 0,
    kinematics: Kinematics = "holonomic",
    start_stamp: float = 0.0,
    robot_speed: float = 0.8,
    robot_yaw_rate: float = 0.6,
    churn: bool = True,
    with_scan: bool = True,
    beams: int = 90,
) -> SyntheticEpisode:
    """A synthetic episode of ``steps`` observations at spacing ``dt``.

    The robot starts at world (1.0, 2.0) heading 0.4 rad and drives an arc at ``robot_speed``
    [m/s] and ``robot_yaw_rate`` [rad/s]; the planning frame follows it (heading for a unicycle
    base, goal direction for a holonomic one), so it moves and turns between cycles. Participants
    (ids 11, 12, ...) start 1.5-4 m away with seeded random velocities. With ``churn`` the last participant is detected only from step
    ``steps // 3`` on and the first one is no longer detected after step ``steps - 1 - steps // 3``.
    """
    rng = np.random.default_rng(seed)
    yaw = 0.4
    heading = np.array([np.cos(yaw), np.sin(yaw)])
    left = np.array([-heading[1], heading[0]])
    start = np.array([1.0, 2.0])
    goal_world = start + 6.0 * heading + 0.5 * left
    angles = rng.uniform(-np.pi, np.pi, n_participants)
    dist = rng.uniform(1.5, 4.0, n_participants)
    p0 = start + np.stack([np.cos(angles), np.sin(angles)], axis=-1) * dist[:, None]
    speed = rng.uniform(0.3, 1.2, n_participants)
    course = rng.uniform(-np.pi, np.pi, n_participants)
    v = np.stack([np.cos(course), np.sin(course)], axis=-1) * speed[:, None]
    radii = rng.uniform(0.2, 0.3, n_participants)
    ids = np.arange(11, 11 + n_participants, dtype=np.int64)
    box = start + 4.0 * heading + 2.0 * left + np.array([[0, 0], [0.6, 0], [0.6, 0.4], [0, 0.4]])
    world_map = StaticMap(
        segments=np.array([[start - 2.0 * heading - 2.5 * left, start + 9.0 * heading - 2.5 * left]]),
        discs=np.array([[*(start + 3.0 * heading + 1.6 * left), 0.3]]),
        polygons=(box,),
    )
    present = np.ones((steps, n_participants), bool)
    if churn and n_participants >= 2:
        present[: steps // 3, -1] = False
        present[steps - steps // 3:, 0] = False
    observations = []
    for t in range(steps):
        stamp = start_stamp + t * dt
        keep = present[t]
        yaw_t = yaw + robot_yaw_rate * (stamp - start_stamp)
        if abs(robot_yaw_rate) > 1e-12:
            arc = np.array([np.sin(yaw_t) - np.sin(yaw), np.cos(yaw) - np.cos(yaw_t)]) / robot_yaw_rate
        else:
            arc = heading * (stamp - start_stamp)
        observations.append(
            observe_world(
                stamp,
                robot_position=start + robot_speed * arc,
                robot_yaw=yaw_t,
                robot_velocity=robot_speed * np.array([np.cos(yaw_t), np.sin(yaw_t)]),
                robot_yaw_rate=robot_yaw_rate,
                goal=goal_world,
                ids=ids[keep],
                positions=(p0 + v * (stamp - start_stamp))[keep],
                velocities=v[keep],
                radii=radii[keep],
                world_map=world_map,
                kinematics=kinematics,
                beams=beams if with_scan else 0,
            )
        )
    return SyntheticEpisode(tuple(observations), ids, p0, v, radii, present, start_stamp, world_map)


def make_observations(steps: int = 6, **kwargs: Any) -> list[Observation]:
    """The observations of ``make_episode(steps, **kwargs)``."""
    return list(make_episode(steps, **kwargs).observations)


def make_observation(**kwargs: Any) -> Observation:
    """One synthetic observation (``make_episode(1, **kwargs)``): robot at the origin of a planning
    frame that is not the world frame, participants, a goal ahead, a wall, a disc and a polygon."""
    return make_episode(1, **kwargs).observations[0]


def make_tracks(observation: Observation, history_steps: int = 4, dt: float = 0.1) -> Tracks:
    """Perfect tracks of an observation's detections, histories extrapolated backwards (all valid)."""
    det = observation.detections
    n = len(det.ids)
    back = dt * np.arange(history_steps - 1, -1, -1)  # (H,) [s] age of each sample
    history = det.positions[:, None, :] - det.velocities[:, None, :] * back[None, :, None]
    return Tracks(
        stamp=det.stamp,
        ids=det.ids,
        positions=det.positions,
        velocities=det.velocities,
        radii=det.radii,
        covariances=np.tile(np.diag([1e-4, 1e-4, 2.5e-3, 2.5e-3]), (n, 1, 1)),
        history=history.reshape(n, history_steps, 2),
        history_valid=np.ones((n, history_steps), bool),
        history_dt=dt,
        classes=det.classes,
    )


def make_forecast(tracks: Tracks, horizon_steps: int = 8, dt: float = 0.1) -> Forecast:
    """Constant-velocity forecast of ``tracks`` (one sample)."""
    t = dt * np.arange(1, horizon_steps + 1)
    traj = tracks.positions[:, None, :] + tracks.velocities[:, None, :] * t[None, :, None]
    return Forecast(tracks.stamp, tracks.ids, traj[None], np.ones(1), dt)


def make_guidance_context(observation: Observation, tracks: Tracks, robot_radius: float = 0.3,
                          dt: float = 0.1) -> GuidanceContext:
    """What a sampling planner prepares a guidance with, for one cycle."""
    return GuidanceContext(stamp=observation.stamp, tracks=tracks, static_map=observation.static_map,
                           robot_radius=robot_radius, dt=dt, scan=observation.scan)


def make_joint(observation: Observation, tracks: Tracks, samples: int = 3, horizon_steps: int = 8,
               dt: float = 0.1, seed: int = 0, noise: float = 0.3) -> np.ndarray:
    """(M, N + 1, K, 2) [m] joint futures: robot toward the goal, participants at constant velocity,
    plus seeded Gaussian noise of ``noise`` metres so samples differ and pass near each other."""
    rng = np.random.default_rng(seed)
    t = dt * np.arange(1, horizon_steps + 1)
    goal = observation.goal.position
    direction = goal / max(float(np.linalg.norm(goal)), 1e-9)
    robot = 0.8 * direction[None] * t[:, None]  # (K, 2) at 0.8 m/s
    people = tracks.positions[:, None] + tracks.velocities[:, None] * t[None, :, None]  # (N, K, 2)
    base = np.concatenate([robot[None], people], axis=0)  # (N + 1, K, 2)
    return base[None] + noise * rng.standard_normal((samples, *base.shape))


# ------------------------------------------------------------------------------ comparison
def _same(a: Any, b: Any, path: str = "output") -> str | None:
    """None when ``a`` and ``b`` are identical (NaN equal to NaN), else where they differ."""
    if dataclasses.is_dataclass(a) and not isinstance(a, type):
        if type(a) is not type(b):
            return f"{path}: {type(a).__name__} vs {type(b).__name__}"
        for f in dataclasses.fields(a):
            if f.name == "diagnostics":
                continue
            diff = _same(getattr(a, f.name), getattr(b, f.name), f"{path}.{f.name}")
            if diff:
                return diff
        return None
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        a, b = np.asarray(a), np.asarray(b)
        if a.shape != b.shape:
            return f"{path}: shape {a.shape} vs {b.shape}"
        nan_ok = a.dtype.kind in "fc" and b.dtype.kind in "fc"
        return None if np.array_equal(a, b, equal_nan=nan_ok) else f"{path}: values differ"
    if isinstance(a, (list, tuple)) and isinstance(b, (list, tuple)):
        if len(a) != len(b):
            return f"{path}: length {len(a)} vs {len(b)}"
        for i, (x, y) in enumerate(zip(a, b)):
            diff = _same(x, y, f"{path}[{i}]")
            if diff:
                return diff
        return None
    if isinstance(a, dict) and isinstance(b, dict):
        if a.keys() != b.keys():
            return f"{path}: keys {sorted(a)} vs {sorted(b)}"
        for k in a:
            diff = _same(a[k], b[k], f"{path}[{k!r}]")
            if diff:
                return diff
        return None
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return None
    return None if a == b else f"{path}: {a!r} vs {b!r}"


def _check_deterministic(who: str, build: Callable[[], Component], run: Callable[[Component], list[Any]],
                         seed: int) -> list[Any]:
    obj = build()
    obj.reset(seed)
    first = run(obj)
    obj.reset(seed)
    second = run(obj)
    fresh = build()
    fresh.reset(seed)
    third = run(fresh)
    for label, other in (("after a second reset(seed)", second), ("on a fresh instance", third)):
        diff = _same(first, other)
        _expect(diff is None, who, f"not deterministic {label} with seed {seed}: {diff}")
    return first


def _timed_call(who: str, obj: Component, method: str, *args: Any) -> Any:
    obj.last_latency_s = -1.0
    out = getattr(obj, method)(*args)
    lat = obj.last_latency_s
    _expect(isinstance(lat, float) and math.isfinite(lat) and lat >= 0.0, who,
            f"{method}() did not set last_latency_s through the timing template (got {lat!r}); "
            f"implement _{method}() and leave {method}() to the base class")
    return out


def _finite(x: Any) -> bool:
    return bool(np.all(np.isfinite(np.asarray(x, dtype=np.float64))))


# ------------------------------------------------------------------------------ per kind
def check_tracks(who: str, tracks: Any, observation: Observation, context: ComponentContext,
                 truth: np.ndarray | None = None, tolerance: float = 0.25) -> None:
    """Types, shapes, finiteness and frame of a tracker's output."""
    _expect(isinstance(tracks, Tracks), who, f"update() returned {type(tracks).__name__}, expected Tracks")
    n, H = tracks.count, context.history_steps
    for name, shape in (("positions", (n, 2)), ("velocities", (n, 2)), ("radii", (n,)),
                        ("covariances", (n, 4, 4)), ("history", (n, H, 2)), ("history_valid", (n, H))):
        got = getattr(tracks, name).shape
        _expect(got == shape, who, f"Tracks.{name} has shape {got}, expected {shape} (H = context.history_steps)")
    _expect(len(set(tracks.ids.tolist())) == n, who, f"duplicate track ids {tracks.ids.tolist()}")
    _expect(tracks.history_valid.dtype == bool, who, "Tracks.history_valid must be bool")
    for name in ("positions", "velocities", "radii", "covariances", "history"):
        _expect(_finite(getattr(tracks, name)), who, f"Tracks.{name} is not finite (invalid history slots too)")
    _expect(bool(np.all(tracks.radii > 0)), who, "Tracks.radii must be > 0")
    cov = tracks.covariances
    _expect(np.allclose(cov, np.swapaxes(cov, 1, 2), atol=1e-9), who, "covariances are not symmetric")
    if n:
        _expect(float(np.linalg.eigvalsh(cov).min()) >= -1e-9, who, "covariances are not positive semi-definite")
    _expect(math.isfinite(tracks.history_dt) and tracks.history_dt > 0, who, f"history_dt {tracks.history_dt} must be > 0")
    _expect(math.isfinite(tracks.stamp) and tracks.stamp <= observation.stamp + 1e-9, who,
            f"Tracks.stamp {tracks.stamp} must be finite and not after the observation's {observation.stamp}")
    _expect(len(tracks.classes) in (0, n), who, f"Tracks.classes has {len(tracks.classes)} entries for {n} tracks")
    if truth is not None and n:
        gap = np.linalg.norm(tracks.positions[:, None] - truth[None], axis=-1).min(axis=1)
        _expect(bool(np.all(gap <= tolerance)), who,
                f"track positions are up to {gap.max():.2f} m from every participant: not in the planning frame?")
    current = tracks.history_valid[:, -1]
    if current.any():
        lag = np.linalg.norm(tracks.history[current, -1] - tracks.positions[current], axis=-1)
        _expect(bool(np.all(lag <= tolerance)), who, "the last history sample is not the current position")


def check_tracker(build: Callable[[], Component], context: ComponentContext, seed: int = 0, who: str = "tracker") -> None:
    """Run a tracker over a synthetic episode (moving frame, late arrival, departure)."""
    episode = make_episode(6, dt=context.control_period, kinematics=context.robot.kinematics, seed=seed)

    def run(obj: Component) -> list[Any]:
        out = []
        for step, obs in enumerate(episode.observations):
            tracks = _timed_call(who, obj, "update", obs)
            check_tracks(who, tracks, obs, context, truth=episode.truth(step))
            _check_histories(who, tracks, episode, step)
            out.append(tracks)
        return out

    _check_deterministic(who, build, run, seed)
    obj = build()
    obj.reset(seed)
    for obs in episode.observations[:3]:
        obj.update(obs)
    for bad, label in ((episode.observations[2], "a repeated stamp"), (episode.observations[1], "an earlier stamp")):
        try:
            obj.update(bad)
        except ClockError:
            continue
        except Exception as e:  # noqa: BLE001 - reported as a contract breach
            raise ConformanceError(f"{who}: {label} raised {type(e).__name__}, expected errors.ClockError") from e
        raise ConformanceError(f"{who}: {label} was accepted; non-increasing stamps must raise errors.ClockError "
                               "(SAFETY.md rule 6)")


def _check_histories(who: str, tracks: Tracks, episode: SyntheticEpisode, step: int, tolerance: float = 0.25) -> None:
    """Each valid history sample lies near its participant's true past position, in this frame."""
    if tracks.count == 0:
        return
    truth_now = episode.truth(step)
    match = np.argmin(np.linalg.norm(tracks.positions[:, None] - truth_now[None], axis=-1), axis=1)
    H = tracks.history.shape[1]
    for h in range(H):
        t = tracks.stamp - (H - 1 - h) * tracks.history_dt
        truth_then = episode.truth(step, t)[match]  # (N, 2)
        err = np.linalg.norm(tracks.history[:, h] - truth_then, axis=-1)
        bad = tracks.history_valid[:, h] & (err > tolerance)
        if bad.any():
            raise ConformanceError(
                f"{who}: history sample {h} (t = {t:.2f} s) is {err[bad].max():.2f} m from the participant's "
                "true position: histories must be re-expressed in the current planning frame"
            )


def check_forecast(who: str, forecast: Any, tracks: Tracks, context: ComponentContext) -> None:
    """Types, shapes, weights, finiteness and frame of a predictor's output."""
    _expect(isinstance(forecast, Forecast), who, f"predict() returned {type(forecast).__name__}, expected Forecast")
    traj = forecast.trajectories
    K = context.horizon_steps
    _expect(traj.ndim == 4 and traj.shape[1:] == (tracks.count, K, 2) and traj.shape[0] >= 1, who,
            f"trajectories have shape {traj.shape}, expected (M, {tracks.count}, {K}, 2)")
    _expect(np.array_equal(forecast.ids, tracks.ids), who, "Forecast.ids must follow the tracks' order")
    _expect(_finite(traj), who, "trajectories are not finite")
    w = forecast.weights
    _expect(_finite(w) and bool(np.all(w >= 0)) and abs(float(w.sum()) - 1.0) <= 1e-6, who,
            f"weights {w} must be finite, >= 0 and sum to 1")
    _expect(abs(forecast.dt - context.control_period) <= 1e-9, who,
            f"Forecast.dt {forecast.dt} is not the control period {context.control_period}")
    _expect(math.isfinite(forecast.stamp), who, "Forecast.stamp is not finite")
    if tracks.count:
        jump = np.linalg.norm(traj[:, :, 0] - tracks.positions[None], axis=-1).max()
        _expect(jump <= 2.0, who, f"the first predicted step is {jump:.2f} m from the track: not in the planning frame?")


def check_predictor(build: Callable[[], Component], context: ComponentContext, seed: int = 0,
                    who: str = "predictor") -> None:
    """Run a predictor on synthetic tracks (with and without participants)."""
    dt, H = context.control_period, context.history_steps
    observations = make_observations(3, dt=dt, kinematics=context.robot.kinematics, seed=seed)
    if empty_tracks_supported():
        observations.append(make_observation(n_participants=0, dt=dt, kinematics=context.robot.kinematics,
                                             start_stamp=1.0))
    cases = [(obs, make_tracks(obs, H, dt)) for obs in observations]

    def run(obj: Component) -> list[Any]:
        out = []
        for obs, tracks in cases:
            forecast = _timed_call(who, obj, "predict", tracks, obs)
            check_forecast(who, forecast, tracks, context)
            out.append(forecast)
        return out

    _check_deterministic(who, build, run, seed)


def check_plan(who: str, plan: Any, observation: Observation, tracks: Tracks, context: ComponentContext) -> None:
    """Types, shapes, finiteness and frame of a planner's output."""
    _expect(isinstance(plan, Plan), who, f"plan() returned {type(plan).__name__}, expected Plan")
    traj = plan.trajectory
    _expect(traj.ndim == 2 and traj.shape[1] == 2 and traj.shape[0] >= 1, who,
            f"trajectory has shape {traj.shape}, expected (K, 2)")
    _expect(_finite(traj), who, "trajectory is not finite")
    _expect(math.isfinite(plan.dt) and plan.dt > 0, who, f"Plan.dt {plan.dt} must be > 0")
    _expect(plan.stamp == observation.stamp, who, f"Plan.stamp {plan.stamp} is not the observation's {observation.stamp}")
    _expect(isinstance(plan.command, Command) and plan.command.is_finite(), who, f"command {plan.command} is not finite")
    limits = context.robot
    if limits.kinematics == "unicycle":
        _expect(abs(plan.command.vy) <= 1e-12, who, f"unicycle command has vy = {plan.command.vy}, expected 0")
    reach = limits.max_speed * plan.dt * 2.0 + 0.05
    first = float(np.linalg.norm(traj[0] - observation.robot.position))
    _expect(first <= reach, who, f"the trajectory starts {first:.2f} m from the robot (more than {reach:.2f} m in "
                                 "one step): not in the planning frame?")
    _expect(isinstance(plan.diagnostics, dict), who, "Plan.diagnostics must be a dict")
    futures = plan.participant_futures
    if futures is not None:
        _expect(isinstance(futures, Forecast), who, "participant_futures must be a Forecast")
        _expect(futures.trajectories.shape[1] == tracks.count and np.array_equal(futures.ids, tracks.ids), who,
                f"participant_futures cover ids {futures.ids.tolist()}, expected {tracks.ids.tolist()}")
        _expect(_finite(futures.trajectories), who, "participant_futures are not finite")


def check_planner(build: Callable[[], Component], context: ComponentContext, seed: int = 0, who: str = "planner") -> None:
    """Run a planner over a few cycles, with and without participants, and on its goal."""
    dt, H, K = context.control_period, context.history_steps, context.horizon_steps
    kin = context.robot.kinematics
    observations = make_observations(3, dt=dt, kinematics=kin, seed=seed)
    if empty_tracks_supported():
        observations.append(make_observation(n_participants=0, dt=dt, kinematics=kin, start_stamp=1.0))
    at_goal = make_observation(dt=dt, kinematics=kin, start_stamp=2.0)
    observations.append(dataclasses.replace(at_goal, goal=Goal(np.zeros(2), 0.3)))

    def run(obj: Component) -> list[Any]:
        assert isinstance(obj, Planner)
        out = []
        for obs in observations:
            tracks = make_tracks(obs, H, dt)
            forecast = None if obj.predicts_jointly else make_forecast(tracks, K, dt)
            plan = _timed_call(who, obj, "plan", obs, tracks, forecast)
            check_plan(who, plan, obs, tracks, context)
            out.append(plan)
        return out

    _check_deterministic(who, build, run, seed)


def check_guidance(build: Callable[[], Component], context: ComponentContext, seed: int = 0, who: str = "guidance",
                   eps: float = 1e-4, rtol: float = 1e-2) -> None:
    """Shapes and finiteness of ``value_and_grad`` and a finite-difference check of the gradient."""
    dt, H, K = context.control_period, context.history_steps, context.horizon_steps
    obs = make_observation(dt=dt, kinematics=context.robot.kinematics, seed=seed)
    scenes = [obs]
    if empty_tracks_supported():
        scenes.append(make_observation(n_participants=0, dt=dt, kinematics=context.robot.kinematics))
    cases = []
    for o in scenes:
        tracks = make_tracks(o, H, dt)
        cases.append((make_guidance_context(o, tracks, context.robot.radius, dt),
                      make_joint(o, tracks, samples=3, horizon_steps=K, dt=dt, seed=seed)))

    def run(obj: Component) -> list[Any]:
        out = []
        for gctx, y in cases:
            _timed_call(who, obj, "prepare", gctx)
            cost, grad = _timed_call(who, obj, "value_and_grad", y.copy())
            cost, grad = np.asarray(cost), np.asarray(grad)
            _expect(cost.shape == (y.shape[0],), who, f"cost has shape {cost.shape}, expected ({y.shape[0]},)")
            _expect(grad.shape == y.shape, who, f"gradient has shape {grad.shape}, expected {y.shape} like Y")
            _expect(_finite(cost) and _finite(grad), who, "cost or gradient is not finite")
            out.append((cost, grad))
        return out

    _check_deterministic(who, build, run, seed)
    obj = build()
    obj.reset(seed)
    rng = np.random.default_rng(seed + 1)
    for gctx, y in cases:
        obj.prepare(gctx)
        cost, grad = (np.asarray(a, dtype=np.float64) for a in obj.value_and_grad(y.copy()))
        scale = 1e-4 * (1.0 + float(np.abs(cost).max(initial=0.0)))
        for _ in range(3):
            u = rng.standard_normal(y.shape)
            u /= np.linalg.norm(u.reshape(len(u), -1), axis=1)[:, None, None, None]
            plus = np.asarray(obj.value_and_grad(y + eps * u)[0], dtype=np.float64)
            minus = np.asarray(obj.value_and_grad(y - eps * u)[0], dtype=np.float64)
            fd = (plus - minus) / (2 * eps)  # (M,) directional derivative per sample
            analytic = np.sum(grad * u, axis=(1, 2, 3))
            err = np.abs(fd - analytic)
            ok = err <= scale + rtol * np.maximum(np.abs(fd), np.abs(analytic))
            _expect(bool(np.all(ok)), who,
                    f"gradient does not match finite differences: directional derivative {analytic} vs {fd}")


def check_filter_result(who: str, result: Any, nominal: Command, context: ComponentContext) -> None:
    """Types and finiteness of a safety filter's output."""
    _expect(isinstance(result, FilterResult), who, f"filter() returned {type(result).__name__}, expected FilterResult")
    _expect(isinstance(result.command, Command) and result.command.is_finite(), who,
            f"command {result.command} is not finite (SAFETY.md rule 4)")
    _expect(result.status in FILTER_STATUSES, who, f"status {result.status!r} is not one of {FILTER_STATUSES}")
    _expect(_same(result.nominal, nominal) is None, who, "FilterResult.nominal is not the nominal command given")
    _expect(math.isfinite(result.slack) and result.slack >= 0, who, f"slack {result.slack} must be finite and >= 0")
    if context.robot.kinematics == "unicycle":
        _expect(abs(result.command.vy) <= 1e-9, who, f"unicycle command has vy = {result.command.vy}, expected 0")


def check_safety_filter(build: Callable[[], Component], context: ComponentContext, seed: int = 0,
                        who: str = "safety_filter") -> None:
    """Finite nominal commands, then non-finite ones that must never come back non-finite."""
    dt, H, K = context.control_period, context.history_steps, context.horizon_steps
    kin = context.robot.kinematics
    observations = make_observations(4, dt=dt, kinematics=kin, seed=seed)
    vy = 0.0 if kin == "unicycle" else 0.1
    finite = [Command(0.4, vy, 0.1), Command(0.0, 0.0, 0.0), Command(0.8, -vy, -0.2), Command(0.2, 0.0, 0.0)]
    nan, inf = float("nan"), float("inf")
    broken = [Command(nan, 0.0, 0.0), Command(0.3, inf, 0.0), Command(0.3, 0.0, -inf), Command(inf, nan, nan)]

    def request(obs: Observation, nominal: Command) -> FilterInput:
        tracks = make_tracks(obs, H, dt)
        traj = np.cumsum(np.tile(nominal.as_array()[:2] * dt, (K, 1)), axis=0)
        plan = Plan(obs.stamp, traj, dt, nominal)
        return FilterInput(observation=obs, tracks=tracks, nominal=nominal, plan=plan)

    def run(obj: Component) -> list[Any]:
        out = []
        for obs, nominal in zip(observations, finite):
            result = _timed_call(who, obj, "filter", request(obs, nominal))
            check_filter_result(who, result, nominal, context)
            out.append(result)
        return out

    _check_deterministic(who, build, run, seed)
    later = make_observations(len(broken), dt=dt, kinematics=kin, seed=seed, start_stamp=1.0)
    obj = build()
    obj.reset(seed)
    for obs, nominal in zip(later, broken):
        try:
            result = _timed_call(who, obj, "filter", request(obs, nominal))
        except Exception as e:  # noqa: BLE001 - reported as a contract breach
            raise ConformanceError(f"{who}: filter() raised {type(e).__name__} on the non-finite nominal "
                                   f"{nominal}; it must brake and report instead") from e
        check_filter_result(who, result, nominal, context)
        _expect(result.status != "pass", who, f"non-finite nominal {nominal} reported as 'pass'")


CHECKS: dict[str, Callable[..., None]] = {
    "tracker": check_tracker,
    "predictor": check_predictor,
    "planner": check_planner,
    "guidance": check_guidance,
    "safety_filter": check_safety_filter,
}


def default_params(info: ComponentInfo, params: dict[str, Any] | None = None) -> dict[str, Any]:
    """``params`` (default ``{}``) validated against ``info.params`` and completed with its defaults."""
    raw = dict(params or {})
    model = info.params
    if model is None:
        return raw
    if hasattr(model, "model_validate"):
        return model.model_validate(raw).model_dump()  # type: ignore[attr-defined]
    if dataclasses.is_dataclass(model):
        obj = model(**raw)
        return {f.name: getattr(obj, f.name) for f in dataclasses.fields(model)}
    raise ConformanceError(f"{info.kind} {info.name!r}: params {model!r} is neither a pydantic model nor a dataclass")


def check_component(kind: str, info: ComponentInfo, context: ComponentContext,
                    params: dict[str, Any] | None = None, seed: int = 0) -> None:
    """Build ``info``'s component with ``params`` (default: all defaults) and run the checks of ``kind``.

    Raises:
        ConformanceError: the first contract breach found, naming the component.
    """
    who = f"{kind} {info.name!r}"
    _expect(kind in CHECKS, who, f"unknown kind; expected one of {', '.join(CHECKS)}")
    _expect(info.kind == kind, who, f"ComponentInfo.kind is {info.kind!r}")
    problems = info.problems()
    _expect(not problems, who, "; ".join(problems))
    try:
        values = default_params(info, params)
    except ConformanceError:
        raise
    except Exception as e:  # noqa: BLE001
        raise ConformanceError(f"{who}: cannot be built with params {params or {}}: {e}") from e
    base = BASE_CLASSES[kind]

    def build() -> Component:
        obj = info.factory(dict(values), context)
        _expect(isinstance(obj, base), who, f"factory returned {type(obj).__name__}, not a {base.__name__}")
        _expect(obj.kind == kind, who, f"component kind is {obj.kind!r}")
        return obj

    CHECKS[kind](build, context, seed=seed, who=who)


__all__ = [
    "CHECKS",
    "ConformanceError",
    "SyntheticEpisode",
    "ZeroGuidance",
    "check_component",
    "check_filter_result",
    "check_forecast",
    "check_guidance",
    "check_plan",
    "check_planner",
    "check_predictor",
    "check_safety_filter",
    "check_tracker",
    "check_tracks",
    "default_params",
    "empty_tracks_supported",
    "make_context",
    "make_episode",
    "make_forecast",
    "make_guidance_context",
    "make_joint",
    "make_limits",
    "make_observation",
    "make_observations",
    "make_tracks",
    "observe_world",
    "raycast",
]
