"""The closed-loop shared-space world: pymunk physics, reactive participants, sensors.

The world owns ground truth; components only ever see an ``Observation`` (planning frame).
Participants decide once per control cycle (ORCA or social force), physics runs ``substeps``
per cycle, and robot-participant clearance is the exact closest approach within every substep,
so a fast pass between two samples still counts as a collision.

Modes: ``"robot"`` is a normal episode; ``"twin"`` is its counterfactual twin: the robot body
stays in the physics space (so the body order is unchanged) parked outside the arena, collides
with nothing and is sensed by no one.
"""

from __future__ import annotations

import copy
import math
import pickle
from dataclasses import dataclass
from typing import Any

import numpy as np
import pymunk
import pymunk.batch

from jppd_core import config
from jppd_core.shortest_path import shortest_path_length
from jppd_core.sim import lidar as lidar_model
from jppd_core.sim import space_calls
from jppd_core.sim.geometry import (
    _point_segment_distance_xy,
    closest_approach,
    swept_static_clearance,
    swept_static_clearances,
)
from jppd_core.sim.layout import build_static_map, obstacle_segments
from jppd_core.sim.orca import orca_velocities
from jppd_core.sim.population import ParticipantSpecs, draw_participants
from jppd_core.sim.robot import apply_actuator_limits
from jppd_core.sim.social_force import social_force_velocities
from jppd_core.streams import stream
from jppd_core.types import (
    Detections,
    Frame2D,
    Goal,
    LidarScan,
    Observation,
    Odometry,
    RobotLimits,
    RobotState,
    StaticMap,
)

ROBOT_TYPE, PARTICIPANT_TYPE, STATIC_TYPE, SCRIPTED_TYPE = 1, 2, 3, 4
NOTHING = pymunk.ShapeFilter(categories=0, mask=0)  # collides with nothing
MASS = {"pedestrian": 70.0, "cart": 120.0, "wheelchair": 110.0, "obstacle": 80.0}
ROBOT_MASS = 60.0
PROXIMITY_AWARENESS_M = 0.5  # people notice someone this close (edge to edge) outside their view
GOAL_REACHED_M = 0.3
PERSONAL_SPACE_M = 0.05  # [m] added to every radius in the participants' avoidance
LANE_OFFSET_M = 0.5  # [m] corridor followers aim this far right of their target
JITTER_MPS = {"pedestrian": 0.05, "cart": 0.01, "wheelchair": 0.01}  # preferred-velocity jitter std
# [m/s^2] bound on each class's velocity change per control period. Pedestrians start, stop and
# side-step at about 1-1.5 m/s^2 in normal walking; without a bound ORCA changes a velocity by up
# to 1 m/s in one 0.1 s step (10 m/s^2), which no barrier on tracked velocities can anticipate.
ACCEL_LIMIT_MPS2 = {"pedestrian": 1.5, "obstacle": 1.5, "cart": 1.0, "wheelchair": 1.2}
ROBOT_RESPONSIBILITY = 0.5  # participants expect the robot to do its half, as with each other
STANDING_SPEED = 0.1  # [m/s] below this the robot is seen as standing
SPAWN_CLEARANCE_M = 0.2  # [m] a participant enters only when its spawn point is this clear of everyone


# Every body of the space is read and written in one ``pymunk.batch`` call per substep instead of
# one attribute access per body. Rows: 0 the robot, 1 + i participant i (``World._index_bodies``).
_BF = pymunk.batch.BodyFields
_READ_FIELDS = _BF.ANGLE | _BF.POSITION | _BF.VELOCITY | _BF.ANGULAR_VELOCITY
_VEL_FIELDS = _BF.VELOCITY | _BF.ANGULAR_VELOCITY
_POS_VEL_FIELDS = _BF.POSITION | _BF.VELOCITY | _BF.ANGULAR_VELOCITY


def _columns(fields: pymunk.batch.BodyFields) -> tuple[int, dict[str, slice]]:
    layout = pymunk.batch.get_body_layout(fields)
    cols = {f.name: slice(layout[f][0], layout[f][0] + layout[f][1]) for f in _BF if f in fields and f is not _BF.BODY_ID}
    return layout.float_stride, cols


_READ_STRIDE, _READ_COLS = _columns(_READ_FIELDS)
_VEL_STRIDE, _VEL_COLS = _columns(_VEL_FIELDS)
_PV_STRIDE, _PV_COLS = _columns(_POS_VEL_FIELDS)


def _count_contact(arbiter: pymunk.Arbiter, space: pymunk.Space, data: dict) -> None:
    data["contacts"] = data.get("contacts", 0) + 1


@dataclass(frozen=True)
class Route:
    """The robot's start and goal [m], drawn at reset from ``robot/route``."""

    start: np.ndarray
    goal: np.ndarray


def draw_route(scenario: config.Scenario, episode_seed: int, static_map: StaticMap) -> Route:
    """Robot start and goal: fixed or uniform in their rectangles, clear of props, separated."""
    rng = stream(episode_seed, "robot/route")
    r = scenario.robot

    def draw(region: config.Region) -> np.ndarray:
        if region.fixed is not None:
            return np.array(region.fixed, dtype=float)
        lo, hi = np.array(region.rect.min), np.array(region.rect.max)
        for _ in range(200):
            p = lo + rng.random(2) * (hi - lo)
            if swept_static_clearance(p, p, r.radius, static_map) > 0.1:
                return p
        return p

    start, goal = draw(r.start), draw(r.goal)
    for _ in range(200):
        if np.linalg.norm(goal - start) >= r.min_start_goal_distance:
            break
        start, goal = draw(r.start), draw(r.goal)
    return Route(start, goal)


class World:
    """One episode's physical world. Call ``reset()`` before anything else."""

    def __init__(self, scenario: config.Scenario, episode_seed: int, mode: str = "robot"):
        if mode not in ("robot", "twin"):
            raise ValueError(f"mode must be 'robot' or 'twin', got {mode!r}")
        self.scenario = scenario
        self.episode_seed = int(episode_seed)
        self.mode = mode
        self.limits = RobotLimits(
            kinematics=scenario.robot.kinematics,
            radius=scenario.robot.radius,
            max_speed=scenario.robot.max_speed,
            max_accel=scenario.robot.max_accel,
            max_yaw_rate=scenario.robot.max_yaw_rate,
        )
        self.static_map = build_static_map(scenario.world)
        self._segments = obstacle_segments(self.static_map)
        self.dt = scenario.episode.control_period
        self.substeps = scenario.episode.substeps
        w, h = scenario.world.size
        # Parked outside the arena beyond anyone's sensing range (and behind the boundary walls).
        far = 10.0 * (w + h) + 100.0
        self.parking = np.array([-far, -far])
        self._edges = self.static_map.all_segments()  # (S', 2, 2) walls and polygon edges
        # Scratch buffers of the batched body reads and writes (not part of a snapshot).
        self._batch_buffers = (pymunk.batch.Buffer(), pymunk.batch.Buffer())
        # ... and their calls, prepared once (space_calls: the same C calls without pymunk's wrappers).
        self._batch_read = space_calls.BatchCall(self._batch_buffers[0], _READ_FIELDS, write=False)
        self._batch_write = {f: space_calls.BatchCall(self._batch_buffers[1], f, write=True)
                             for f in (_VEL_FIELDS, _POS_VEL_FIELDS)}
        self._state_cache: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
        self._ready = False

    # ------------------------------------------------------------------------------ lifecycle
    def reset(self, robot_parked: bool = False) -> None:
        """Build the episode: route, participants, physics, at the start of the warm-up.

        The first ``history_steps`` calls of ``step`` are the robot-free warm-up (cycle < 0);
        the robot appears at its start when the cycle count reaches 0.

        ``robot_parked`` leaves the robot at the parking spot for the whole episode as a normal,
        sensable body (used to check the twin against a run with the robot far away).
        """
        sc = self.scenario
        self.route = draw_route(sc, self.episode_seed, self.static_map)
        self.shortest_path_m = shortest_path_length(
            self.static_map, self.route.start, self.route.goal, sc.robot.radius,
            (0.0, 0.0, sc.world.size[0], sc.world.size[1]),
        )
        if sc.episode.time_limit is not None:
            self.time_limit = float(sc.episode.time_limit)
        else:
            self.time_limit = 2.5 * self.shortest_path_m / sc.robot.max_speed + 10.0
            if not math.isfinite(self.time_limit):
                self.time_limit = 2.5 * float(np.linalg.norm(self.route.goal - self.route.start)) + 10.0
        warmup = sc.episode.history_steps * self.dt
        self.warmup = warmup  # [s] spawn times count from the warm-up start
        keep = [(self.route.start, sc.robot.keep_clear_radius), (self.route.goal, sc.robot.keep_clear_radius)]
        self.specs: ParticipantSpecs = draw_participants(
            sc, self.episode_seed, keep, self.static_map, self.time_limit + warmup
        )
        self._build_space()
        self._index_bodies()
        self._prepare_arrays()
        self.scripted = self.specs.scripted
        self.scripted_rows = np.arange(self.specs.count - self.specs.scripted_count, self.specs.count)
        self.recorded = self.specs.recorded  # replayed pedestrians: rows just before the scripted ones
        first_recorded = self.specs.count - self.specs.scripted_count - self.specs.recorded_count
        self.recorded_rows = np.arange(first_recorded, first_recorded + self.specs.recorded_count)
        self._scripted_cache: tuple[np.ndarray, np.ndarray] | None = None
        if self.scripted is not None:
            # Scripted motion is a function of time only: evaluate it once on the substep grid.
            h = self.dt / self.substeps
            n_sub = (sc.episode.history_steps + int(math.ceil(self.time_limit / self.dt)) + 2) * self.substeps
            self._scripted_cache = self.scripted.trajectory(-warmup + h * np.arange(n_sub))
        n = self.specs.count
        self.cycle = -sc.episode.history_steps  # warm-up cycles run before t = 0
        self.active = np.zeros(n, bool)
        self.left = np.zeros(n, bool)
        self.goal_index = np.zeros(n, int)
        self.headings = np.zeros(n)
        self.target_headings = np.zeros(n)
        cycles = sc.episode.history_steps + int(math.ceil(self.time_limit / self.dt)) + 2
        self.jitter = np.zeros((cycles, n, 2))
        for i in range(n):
            std = JITTER_MPS.get(self.specs.classes[i], 0.0)
            self.jitter[:, i] = std * stream(self.episode_seed, f"participant/{i}/jitter").standard_normal((cycles, 2))
        self.accel_limits = np.array([ACCEL_LIMIT_MPS2.get(c, np.inf) for c in self.specs.classes])
        self._prepare_constants()
        self.decided_velocities = np.zeros((n, 2))
        self.robot_present = False
        self.robot_parked = robot_parked
        self.odometry_pose = np.array([*self.route.start, 0.0])
        self.robot_yaw_rate = 0.0
        self.robot_command = np.zeros(2)
        self._lidar_rng = stream(self.episode_seed, "sensor/lidar")
        self._odom_rng = stream(self.episode_seed, "sensor/odometry")
        self._ready = True
        self._update_activity()

    def _prepare_arrays(self) -> None:
        """Per-participant schedules as padded arrays, so each cycle works on all rows at once."""
        sp = self.specs
        n = sp.count
        models = np.array(sp.motion_models, dtype=object).reshape(n)
        self._timed = np.isin(models, ("scripted", "recorded")).astype(bool)  # driven by time
        self._is_scripted_model = (models == "scripted").astype(bool)
        self._is_recorded_model = (models == "recorded").astype(bool)
        self._orca_rows = np.concatenate([[False], models == "orca"]).astype(bool)
        self._sf_rows = np.concatenate([[False], models == "social_force"]).astype(bool)
        counts = np.array([len(g) for g in sp.goals], dtype=np.int64).reshape(n)
        goals = np.zeros((n, max(1, int(counts.max(initial=0))), 2))
        for i, g in enumerate(sp.goals):
            goals[i, : len(g)] = g
        self._goal_counts = counts
        self._goals = goals  # (N, G, 2) [m], rows padded with zeros beyond their count
        self._final = np.array([self._final_index(i) if counts[i] else 0 for i in range(n)], dtype=np.int64)
        p_max = max(1, max((len(p) for p in sp.pauses), default=0))
        pauses = np.full((n, p_max, 2), np.inf)  # padding: a window that never opens
        for i, p in enumerate(sp.pauses):
            if len(p):
                pauses[i, : len(p)] = p
        self._pauses = pauses  # (N, P, 2) [s]
        at_goal = np.array(sp.at_goal, dtype=object).reshape(n)
        self._leaves = (at_goal == "leave").astype(bool)
        self._new_goal = (at_goal == "new_goal").astype(bool)
        self._corridor = (np.array(sp.behaviours, dtype=object).reshape(n) == "corridor_following").astype(bool)
        groups = np.asarray(sp.groups)
        self._mates = (groups[:, None] == groups[None, :]) & (groups >= 0)[:, None]  # (N, N)
        np.fill_diagonal(self._mates, False)

    def _prepare_constants(self) -> None:
        """What every decision step uses and nothing changes within an episode (row 0: the robot)."""
        sp = self.specs
        n = sp.count
        self._observer_cache = None  # _observer_terms
        self._radii1 = np.concatenate([[self.scenario.robot.radius], sp.radii])
        self._padded1 = self._radii1 + PERSONAL_SPACE_M
        self._reactive1 = np.concatenate([[False], sp.reactive])
        self._max_speeds1 = np.concatenate([[0.0], sp.max_speeds])
        self._yields = sp.yield_distance > 0
        self._has_goal = self._goal_counts > 0
        self._goals_flat = self._goals.reshape(-1, 2)  # row i's goal g at i * G + g
        self._goal_row0 = np.arange(n) * self._goals.shape[1]
        self._reach = GOAL_REACHED_M + sp.radii
        self._pause_lo = np.ascontiguousarray(self._pauses[:, :, 0])
        self._pause_hi = np.ascontiguousarray(self._pauses[:, :, 1])
        self._any_pause = any(len(p) for p in self.specs.pauses)  # else only padding (never open)
        self._any_corridor = bool(self._corridor.any())
        self._any_mates = bool(self._mates.any())
        self._limited = np.isfinite(self.accel_limits)
        self._accel_cap = (self.accel_limits[self._limited] * self.dt)[:, None]

    def _build_space(self) -> None:
        space = pymunk.Space()
        space.gravity = (0.0, 0.0)
        space.collision_slop = 1e-3  # metres: pymunk's 0.1 default is a tenth of a person
        space.iterations = 20
        self.contact_data: dict[str, Any] = {"contacts": 0}
        space.on_collision(ROBOT_TYPE, PARTICIPANT_TYPE, begin=_count_contact, data=self.contact_data)
        space.on_collision(ROBOT_TYPE, SCRIPTED_TYPE, begin=_count_contact, data=self.contact_data)
        space.on_collision(ROBOT_TYPE, STATIC_TYPE, begin=_count_contact, data=self.contact_data)
        static = space.static_body
        shapes: list[pymunk.Shape] = []
        for a, b in self.static_map.segments:
            shapes.append(pymunk.Segment(static, tuple(a), tuple(b), 0.0))
        for cx, cy, r in self.static_map.discs:
            shapes.append(pymunk.Circle(static, float(r), (float(cx), float(cy))))
        for poly in self.static_map.polygons:
            shapes.append(pymunk.Poly(static, [tuple(v) for v in poly]))  # convex hull
        for s in shapes:
            s.collision_type = STATIC_TYPE
            s.friction = 0.0
        space.add(*shapes)
        # The robot body comes first and stays for the whole episode in every mode.
        self.robot_body = pymunk.Body(ROBOT_MASS, float("inf"))
        self.robot_body.position = tuple(self.parking)
        self.robot_shape = pymunk.Circle(self.robot_body, self.scenario.robot.radius)
        self.robot_shape.collision_type = ROBOT_TYPE
        self.robot_shape.filter = NOTHING
        self.robot_shape.friction = 0.0
        space.add(self.robot_body, self.robot_shape)
        self.bodies: list[pymunk.Body] = []
        self.shapes: list[pymunk.Shape] = []
        sp = self.specs
        for i in range(sp.count):
            scripted = sp.motion_models[i] in ("scripted", "recorded")  # driven by time, not forces
            kind = pymunk.Body.KINEMATIC if scripted else pymunk.Body.DYNAMIC
            body = pymunk.Body(MASS[sp.classes[i]], float("inf"), body_type=kind)
            body.position = tuple(sp.starts[i])
            shape = pymunk.Circle(body, max(float(sp.radii[i]), 0.01))
            shape.collision_type = SCRIPTED_TYPE if scripted else PARTICIPANT_TYPE
            shape.filter = NOTHING
            shape.friction = 0.0
            space.add(body, shape)
            self.bodies.append(body)
            self.shapes.append(shape)
        self.space = space

    def _place_robot(self) -> None:
        """At t = 0 the robot appears at its start (or stays parked), facing its goal."""
        to_goal = self.route.goal - self.route.start
        self.robot_body.angle = float(math.atan2(to_goal[1], to_goal[0]))
        self.robot_body.velocity = (0.0, 0.0)
        if self.mode == "twin":
            return
        self.robot_present = True
        if not self.robot_parked:
            self.robot_body.position = tuple(self.route.start)
        self.robot_shape.filter = pymunk.ShapeFilter()
        self.space.reindex_shapes_for_body(self.robot_body)
        self._state_cache = None
        self.odometry_pose = np.array([*self.robot_position, self.robot_body.angle])

    # ------------------------------------------------------------------------------- accessors
    @property
    def time(self) -> float:
        """Simulation time [s] at the start of the current cycle (t = 0 when the robot appears)."""
        return self.cycle * self.dt

    @property
    def robot_position(self) -> np.ndarray:
        return np.array(self.robot_body.position, dtype=float)

    @property
    def robot_velocity(self) -> np.ndarray:
        return np.array(self.robot_body.velocity, dtype=float)

    @property
    def robot_heading(self) -> float:
        return float(self.robot_body.angle)

    def participant_positions(self) -> np.ndarray:
        """(N, 2) [m] world-frame positions of every participant (active or not)."""
        return self._body_state()[0][1:].copy()

    def participant_velocities(self) -> np.ndarray:
        """(N, 2) [m/s]; zero for inactive participants."""
        v = self._body_state()[1][1:].copy()
        v[~self.active] = 0.0
        return v

    # ------------------------------------------------------------------- bodies in one batch
    def _index_bodies(self) -> None:
        """Map pymunk's body iteration order to rows (0: robot, 1 + i: participant i).

        ``pymunk.batch`` reads and writes every body of the space in one call, in the space's own
        order; the space's static body sits somewhere in it and is written back unchanged.
        """
        ids = pymunk.batch.Buffer()
        pymunk.batch.get_space_bodies(self.space, _BF.BODY_ID, ids)
        order = np.frombuffer(ids.int_buf(), dtype=np.uintp)
        row_of = {b.id: r for r, b in enumerate([self.robot_body, *self.bodies])}
        rows = np.array([row_of.get(int(k), -1) for k in order], dtype=np.int64)
        self._batch_slots = np.flatnonzero(rows >= 0)  # positions in pymunk's order ...
        self._batch_rows = rows[self._batch_slots]  # ... and the rows they hold
        self._batch_count = len(rows)
        self._batch_perm = np.empty(len(self._batch_rows), dtype=np.int64)  # row r sits at slot perm[r]
        self._batch_perm[self._batch_rows] = self._batch_slots
        self._state_cache = None

    def _read_bodies(self) -> np.ndarray:
        """(1 + N, _READ_STRIDE) [rad, m, m/s, rad/s] every body's angle, position, velocity and
        angular velocity (columns ``_READ_COLS``), rows as in ``_index_bodies``; one batch call."""
        buf = self._batch_buffers[0]
        buf.clear()
        self._batch_read(self.space)  # pymunk.batch.get_space_bodies(self.space, _READ_FIELDS, buf)
        raw = np.frombuffer(buf.float_buf(), dtype=np.float64).reshape(self._batch_count, _READ_STRIDE)
        return raw[self._batch_perm]

    def _write_bodies(self, records: np.ndarray, fields: pymunk.batch.BodyFields, stride: int) -> None:
        """Set every body from ``records`` (1 + N, stride) in the layout of ``fields``; one call.

        The space's static body, never moved, gets zeros (its position, velocity and spin).
        Writing a body's own position or velocity back is exact (pymunk stores the doubles).
        """
        raw = np.zeros((self._batch_count, stride))
        raw[self._batch_slots] = records[self._batch_rows]
        buf = self._batch_buffers[1]
        buf.set_float_buf(raw.tobytes())
        self._batch_write[fields](self.space)  # pymunk.batch.set_space_bodies(self.space, fields, buf)
        self._state_cache = None

    def _body_state(self) -> tuple[np.ndarray, np.ndarray]:
        """Positions (1 + N, 2) [m] and velocities (1 + N, 2) [m/s], row 0 the robot; read once
        and cached until a body is written or the space steps."""
        if self._state_cache is None:
            st = self._read_bodies()
            self._state_cache = (st[:, _READ_COLS["POSITION"]], st[:, _READ_COLS["VELOCITY"]], st)
        return self._state_cache[:2]

    def _body_read(self) -> np.ndarray:
        """``_read_bodies()``, the cached read when no body was written or stepped since (read-only)."""
        if self._state_cache is None:
            self._body_state()
        return self._state_cache[2]

    # ----------------------------------------------------------------------------- activity
    def _update_activity(self) -> None:
        t = self.time + self.warmup
        should = ~self.left & (self._is_scripted_model | (t >= self.specs.spawn_times))
        if self.recorded is not None:  # present only while recorded
            should[self.recorded_rows] = self._recorded_state(self.time)[2]
        # Only the rows that change are visited, in index order as before: an entry made earlier
        # in this pass counts for the spawn check of a later row.
        change = np.flatnonzero(should != self.active)
        if not len(change):
            return
        entering = change[should[change] & ~self._timed[change]]
        check = self._spawn_checks(entering)
        entered: list[int] = []
        for i in change:
            timed = bool(self._timed[i])
            if should[i] and not timed and (check(i) or self._blocked_by(i, entered)):
                continue  # someone stands on the spawn point: enter once it is clear
            if should[i]:
                self.active[i] = True
                self.shapes[i].filter = pymunk.ShapeFilter(group=1) if timed else pymunk.ShapeFilter()
                entered.append(i)
            else:
                self.active[i] = False
                self.shapes[i].filter = NOTHING
                self.bodies[i].velocity = (0.0, 0.0)
                self._state_cache = None

    def _spawn_checks(self, rows: np.ndarray):
        """``_spawn_blocked`` for the rows of ``rows``, against the robot and the participants
        active before this pass, with every (row, participant) gap computed at once (the same
        arithmetic per pair). The returned check counts only those still active when asked."""
        pos = self._body_state()[0].copy()
        r = self.specs.radii + SPAWN_CLEARANCE_M
        others = np.flatnonzero(self.active)
        row_of = {int(i): k for k, i in enumerate(rows)}
        hit = np.zeros((len(rows), len(others)), bool)
        if len(rows) and len(others):
            off = pos[others + 1][None, :, :] - pos[rows + 1][:, None, :]  # (C, A, 2)
            gaps = np.linalg.norm(off, axis=-1) - self.specs.radii[others][None, :]
            hit = gaps < r[rows][:, None]

        def check(i: int) -> bool:
            if self.robot_present and np.linalg.norm(pos[i + 1] - self.robot_position) < r[i] + self.scenario.robot.radius:
                return True
            return bool(np.any(hit[row_of[int(i)]] & self.active[others]))

        return check

    def _blocked_by(self, i: int, entered: list[int]) -> bool:
        """Whether participant i's spawn disc is within SPAWN_CLEARANCE_M of one who entered
        earlier in this pass (``_spawn_blocked``'s test against those rows)."""
        if not entered:
            return False
        pos = self._body_state()[0]
        rows = np.asarray(entered)
        gaps = np.linalg.norm(pos[rows + 1] - pos[i + 1], axis=1) - self.specs.radii[rows]
        return bool(np.any(gaps < self.specs.radii[i] + SPAWN_CLEARANCE_M))

    def _spawn_blocked(self, i: int) -> bool:
        """True when participant i's spawn disc is within SPAWN_CLEARANCE_M of the robot or anyone present.

        Without this a participant could appear on top of the robot (or another person) from
        behind a door or a corner: a collision no planner could avoid or cause.
        """
        p = self._body_state()[0][i + 1].copy()
        r = self.specs.radii[i] + SPAWN_CLEARANCE_M
        if self.robot_present and np.linalg.norm(p - self.robot_position) < r + self.scenario.robot.radius:
            return True
        others = np.flatnonzero(self.active)
        if not len(others):
            return False
        gaps = np.linalg.norm(self.participant_positions()[others] - p, axis=1) - self.specs.radii[others]
        return bool(np.any(gaps < r))

    # ------------------------------------------------------------------------------ perception
    def _participant_perception(self, pos: np.ndarray, vel: np.ndarray, radii: np.ndarray) -> np.ndarray:
        """(N + 1, N + 1) bool: row i perceives column j; row/column 0 is the robot.

        All observer-target pairs at once: range, field of view (around the walking direction
        and around the next target) or proximity, then line of sight for the candidate pairs.
        """
        sp = self.specs
        n = sp.count
        perceives = np.zeros((n + 1, n + 1), bool)
        obs = (self.active & sp.reactive).nonzero()[0]  # observers (participant indices)
        if not len(obs):
            return perceives
        present = np.empty(n + 1, bool)
        present[0] = self.robot_present
        present[1:] = self.active
        obs1, own_r, reach, own_at, attentive, half_fov = self._observer_terms(obs, radii)
        me = pos[obs1]  # (R, 2)
        x, y = pos[:, 0], pos[:, 1]
        ox = x - me[:, 0, None]  # (R, N + 1) offsets to everyone
        oy = y - me[:, 1, None]
        dist = np.sqrt(ox * ox + oy * oy)
        outer = dist - radii
        edge = outer - own_r
        in_range = present & (outer <= reach)
        in_range.ravel()[own_at] = False
        in_range[:, 0] &= attentive
        # In view of where one walks or where one is about to turn (the next target), so a
        # turn toward a new goal does not walk blindly into someone behind (both headings in
        # one (2, R, N + 1) pass).
        bearing = np.arctan2(oy, ox)
        heads = np.stack([self.headings[obs], self.target_headings[obs]])[:, :, None]
        ang = np.abs((bearing - heads + np.pi) % (2 * np.pi) - np.pi)
        in_view = (edge <= PROXIMITY_AWARENESS_M) | (ang[0] <= half_fov) | (ang[1] <= half_fov)
        r_idx, cols = (in_range & in_view).nonzero()
        if len(r_idx):
            seen = lidar_model.visible_pairs(me[r_idx], pos[cols], radii[cols], self._edges, self.static_map.discs)
            perceives[obs[r_idx[seen]] + 1, cols[seen]] = True
        return perceives

    def _observer_terms(self, obs: np.ndarray, radii: np.ndarray) -> tuple:
        """What perception takes of the observers ``obs`` alone: their rows (obs + 1), own radii
        (R, 1), sensing ranges (R, 1), flat (R, N + 1) index of their own column, attention to the
        robot (R,) and half fields of view (R, 1). The observer set changes only when someone
        enters or leaves, so the last one's terms are kept (with the specs and radii they were
        taken from: the same values as computed afresh)."""
        sp = self.specs
        cache = getattr(self, "_observer_cache", None)
        if cache is not None and cache[0] is sp and cache[1] is radii and np.array_equal(cache[2], obs):
            return cache[3]
        n = sp.count
        obs1 = obs + 1
        terms = (obs1, radii[obs1][:, None], sp.sensing_range[obs][:, None],
                 np.arange(len(obs)) * (n + 1) + obs1, ~sp.inattentive[obs], (sp.fov[obs] / 2)[:, None])
        self._observer_cache = (sp, radii, obs.copy(), terms)
        return terms

    def _preferred_velocities(self, pos: np.ndarray, perceives: np.ndarray, g: np.ndarray | None = None) -> np.ndarray:
        """(N, 2) [m/s] what each reactive participant would like to do, from its schedule.

        ``g`` (N, 2): the offsets to the current targets when already computed from ``pos``.
        """
        sp = self.specs
        t = self.time
        p = pos[1:]
        todo = self.active & sp.reactive & self._has_goal
        reach = self._reach
        last = self._final
        while True:  # pass every target already reached (normally none, rarely more than one)
            if g is None:
                g = self._goals_flat[self._goal_row0 + self.goal_index] - p
            d = np.sqrt(g[:, 0] * g[:, 0] + g[:, 1] * g[:, 1])
            advance = todo & (self.goal_index < last) & (d < reach)
            if not advance.any():
                break
            self.goal_index = self.goal_index + advance
            g = None
        to_target = g
        final = self.goal_index == last
        arrived = todo & final & (d < reach)
        self.left |= arrived & self._leaves  # the others stop at their final goal
        walking = todo & ~arrived
        if self._any_pause:  # (padding windows never open)
            walking &= ~np.logical_or.reduce((self._pause_lo <= t) & (t < self._pause_hi), axis=1)
        speed = np.where(final & ~self._new_goal, np.minimum(sp.pref_speeds, d / 1.0), sp.pref_speeds)  # arrive gently
        direction = to_target / np.maximum(d, 1e-9)[:, None]
        corridor = self._corridor & (d > 1.0) if self._any_corridor else None
        if corridor is not None and corridor.any():
            # Keep to the right: aim at a point beside the target (two-way corridor flow).
            right = np.stack([direction[:, 1], -direction[:, 0]], axis=1)
            aim = to_target + LANE_OFFSET_M * right
            aim_len = np.sqrt(aim[:, 0] * aim[:, 0] + aim[:, 1] * aim[:, 1])
            direction = np.where(corridor[:, None], aim / np.where(corridor, aim_len, 1.0)[:, None], direction)
        if self._any_mates:
            mates = self._mates & perceives[1:, 1:]  # (N, N) perceived members of one's own group
            k = mates.sum(axis=1)
            grouped = k > 0
        if self._any_mates and grouped.any():
            centre = np.where(mates[:, :, None], p[None, :, :], 0.0).sum(axis=1) / np.maximum(k, 1)[:, None]
            pull = centre - p
            pull_len = np.sqrt(pull[:, 0] * pull[:, 0] + pull[:, 1] * pull[:, 1])
            pulled = direction + 0.3 * pull / np.maximum(1.0, pull_len)[:, None]
            pulled_len = np.sqrt(pulled[:, 0] * pulled[:, 0] + pulled[:, 1] * pulled[:, 1])
            pulled = pulled / np.maximum(pulled_len, 1e-9)[:, None]
            direction = np.where(grouped[:, None], pulled, direction)
        yielding = self._yields & perceives[1:, 0]
        if yielding.any():
            off = pos[0][None, :] - p
            gap = np.sqrt(off[:, 0] * off[:, 0] + off[:, 1] * off[:, 1]) - self.scenario.robot.radius - sp.radii
            factor = np.clip(gap / np.where(yielding, sp.yield_distance, 1.0) - 0.5, 0.0, 1.0)
            speed = np.where(yielding, speed * factor, speed)
        return np.where(walking[:, None], speed[:, None] * direction, 0.0)

    def _final_index(self, i: int) -> int:
        """Index in ``goals[i]`` of the last target: all of them for new_goal, else the first goal."""
        sp = self.specs
        if sp.at_goal[i] == "new_goal":
            return len(sp.goals[i]) - 1
        return min(int(sp.waypoint_counts[i]), len(sp.goals[i]) - 1)

    def _decide_participants(self) -> None:
        """Once per control cycle: each reactive participant picks its velocity."""
        sp = self.specs
        n = sp.count
        if not n:
            return
        body_pos, body_vel = self._body_state()
        active = self.active
        inactive = ~active
        pos = body_pos.copy()
        vel = body_vel.copy()
        vel[1:][inactive] = 0.0
        radii = self._radii1
        # People keep a little personal space: avoidance uses padded radii, physics the true ones
        # (ORCA puts velocities on the velocity-obstacle boundary, i.e. exactly grazing).
        padded = self._padded1
        g = None  # offsets to the current targets, reused by the schedules
        if self._goal_counts.any():
            g = self._goals_flat[self._goal_row0 + self.goal_index] - pos[1:]
            self.target_headings = np.where(self._has_goal, np.arctan2(g[:, 1], g[:, 0]), self.target_headings)
        v = vel[1:]
        speed = np.sqrt(v[:, 0] * v[:, 0] + v[:, 1] * v[:, 1])
        self.headings = np.where(speed > 0.05, np.arctan2(v[:, 1], v[:, 0]), self.target_headings)
        perceives = self._participant_perception(pos, vel, radii)
        pref = self._preferred_velocities(pos, perceives, g)
        # (the norm of np.linalg.norm(pref, axis=1), written out: the same operations)
        moving = np.sqrt(pref[:, 0] * pref[:, 0] + pref[:, 1] * pref[:, 1]) > 0
        # A small jitter from each participant's own schedule breaks symmetric deadlocks.
        if moving.any():
            pref[moving] += self.jitter[self.cycle + self.scenario.episode.history_steps][moving]
        pref1 = np.empty((n + 1, 2))
        pref1[0] = 0.0
        pref1[1:] = pref
        responsibility = np.where(self._reactive1[None, :] & perceives.T, 0.5, 1.0)
        # People expect a moving robot to do its half, as they do of each other; a robot that
        # stands still will not, so they go round it on their own.
        robot_moving = math.sqrt(vel[0].dot(vel[0])) >= STANDING_SPEED  # np.linalg.norm(vel[0])
        responsibility[:, 0] = ROBOT_RESPONSIBILITY if robot_moving else 1.0
        responsibility[1:, 0][self._yields] = 1.0  # yielding participants take the whole avoidance
        max_speeds = self._max_speeds1
        staying = active & ~self.left
        act = np.empty(n + 1, bool)
        act[0] = False
        act[1:] = staying & sp.reactive
        orca_rows = act & self._orca_rows
        sf_rows = act & self._sf_rows
        # Everyone present is a potential neighbour; the robot row is always in the set (the
        # twin hides it through ``perceives`` alone) so the twin takes the same arithmetic path.
        present = np.empty(n + 1, bool)
        present[0] = True
        present[1:] = staying
        new = vel.copy()
        pc = self.scenario.participants
        if orca_rows.any():
            v = orca_velocities(pos, vel, padded, pref1, max_speeds, perceives, responsibility,
                                pc.time_horizon_s, self.dt, segments=self._segments,
                                max_neighbours=pc.max_neighbours, active=present, rows=orca_rows)
            new[orca_rows] = v[orca_rows]
        if sf_rows.any():
            v = social_force_velocities(pos, vel, padded, pref1, max_speeds, perceives, self.dt,
                                        segments=self._segments, active=present, rows=sf_rows)
            new[sf_rows] = v[sf_rows]
        decided = new[1:]
        # Everyone's velocity changes are bounded by their class (carts and wheelchairs smoother);
        # the norm is np.linalg.norm(dv, axis=1) written out (the same operations).
        limited = self._limited
        if limited.all():
            v1 = vel[1:]
            dv = decided - v1
            norm = np.sqrt(dv[:, 0] * dv[:, 0] + dv[:, 1] * dv[:, 1])[:, None]
            decided = v1 + dv * np.minimum(1.0, self._accel_cap / np.maximum(norm, 1e-12))
        elif limited.any():
            v1 = vel[1:][limited]
            dv = decided[limited] - v1
            norm = np.sqrt(dv[:, 0] * dv[:, 0] + dv[:, 1] * dv[:, 1])[:, None]
            decided[limited] = v1 + dv * np.minimum(1.0, self._accel_cap / np.maximum(norm, 1e-12))
        decided[inactive] = 0.0
        self.decided_velocities = decided

    # ----------------------------------------------------------------------------------- step
    def step(self, command_velocity: np.ndarray, command_yaw_rate: float) -> dict[str, Any]:
        """Advance one control period with the robot commanded in the world frame.

        The command goes through the actuator limits first. Returns per-cycle physics facts:
        ``min_clearance`` (N,) [m] closest approach to each participant within every substep
        (+inf when inactive or the robot is absent), ``min_static_clearance`` [m],
        ``executed`` (3,) the executed (vx, vy, yaw rate) and ``rejected_non_finite``.

        Each substep sets every body's velocity (and the timed bodies' positions) in one batched
        write, reads the bodies back in one batched read when the robot is present, and steps the
        space; the clearances of all substeps are computed together at the end of the cycle.
        """
        if not self._ready:
            raise RuntimeError("World.step() called before reset()")
        out = apply_actuator_limits(self.robot_velocity if self.robot_present else np.zeros(2),
                                    self.robot_heading, command_velocity, command_yaw_rate,
                                    self.limits, self.dt)
        if not self.robot_present:
            out = type(out)(np.zeros(2), 0.0, out.rejected_non_finite)
        self._decide_participants()
        n = self.specs.count
        h = self.dt / self.substeps
        min_clear = np.full(n, np.inf)
        min_static = np.inf
        executed = np.asarray(out.velocity, dtype=np.float64).reshape(2)
        forward = math.sqrt(executed.dot(executed))  # np.linalg.norm(out.velocity), the same operations
        sign = 1.0 if forward == 0 or float(out.velocity @ [math.cos(self.robot_heading), math.sin(self.robot_heading)]) >= 0 else -1.0
        present = self.robot_present
        unicycle = self.limits.kinematics == "unicycle"
        timed = self.recorded is not None or self.scripted is not None
        # What every substep writes: velocities of all bodies (the bodies nobody drives keep the
        # values read here: zero for the absent, whom nothing touches), spin of the robot.
        start = self._body_read()
        vcol, wcol, pcol = _PV_COLS["VELOCITY"], _PV_COLS["ANGULAR_VELOCITY"], _PV_COLS["POSITION"]
        template = np.empty((n + 1, _PV_STRIDE))
        template[:, pcol] = start[:, _READ_COLS["POSITION"]]
        template[:, vcol] = start[:, _READ_COLS["VELOCITY"]]
        template[:, wcol] = start[:, _READ_COLS["ANGULAR_VELOCITY"]]
        driven = (self.active & ~self._timed).nonzero()[0]
        template[driven + 1, vcol] = self.decided_velocities[driven]
        if present:
            template[0, wcol] = out.yaw_rate
            if not unicycle:
                template[0, vcol] = out.velocity
        else:
            template[0, vcol] = 0.0
            template[0, wcol] = 0.0
        act = self.active.nonzero()[0]
        if timed:
            p_r, v_r, p_p, v_p = self._substeps_timed(template, start, present, unicycle, sign, forward, act, h)
        else:
            p_r, v_r, p_p, v_p = self._substeps(template, start, present, unicycle, sign, forward, act, h)
        self._state_cache = None
        if present:
            if len(act):
                d = closest_approach(p_r[:, None, :] - p_p, v_r[:, None, :] - v_p, h) \
                    - self.scenario.robot.radius - self.specs.radii[act]
                min_clear[act] = d.min(axis=0)
            min_static = float(np.min(swept_static_clearances(p_r, p_r + v_r * h, self.scenario.robot.radius,
                                                               self.static_map)))
        self.cycle += 1
        if self.recorded is not None:  # exactly the recording at the new time, not p + v h rounded
            self._place_recorded(self.time)
        self._update_activity()
        if self.robot_present:
            self._integrate_odometry()
        if self.cycle == 0:
            self._place_robot()
        return {
            "min_clearance": min_clear,
            "min_static_clearance": min_static,
            "executed": np.array([out.velocity[0], out.velocity[1], out.yaw_rate]),
            "rejected_non_finite": out.rejected_non_finite,
        }

    def _substeps(self, template, start, present, unicycle, sign, forward, act, h):
        """The physics substeps when no body is driven by time: only velocities are written.

        The velocities written are the same at every substep (they undo what contacts did),
        except a unicycle robot's, which turns with the body; one buffer is filled once and
        written before each ``space.step``. Returns the robot's and the active participants'
        positions and velocities at the start of every substep (robot present), else Nones.
        """
        vcol, wcol = _PV_COLS["VELOCITY"], _PV_COLS["ANGULAR_VELOCITY"]
        raw = np.zeros((self._batch_count, _VEL_STRIDE))
        rec = np.empty((len(template), _VEL_STRIDE))
        rec[:, _VEL_COLS["VELOCITY"]] = template[:, vcol]
        rec[:, _VEL_COLS["ANGULAR_VELOCITY"]] = template[:, wcol]
        raw[self._batch_slots] = rec[self._batch_rows]
        robot_slot = self._batch_slots[self._batch_rows == 0][0]
        vel0 = _VEL_COLS["VELOCITY"]
        buf = self._batch_buffers[1]
        buf.set_float_buf(raw)  # stays attached: rows changed in place are written again
        write = self._batch_write[_VEL_FIELDS]
        pos = np.empty((self.substeps, len(template), 2)) if present else None
        v_r = np.empty((self.substeps, 2)) if present else None
        pcol = _READ_COLS["POSITION"]
        for s in range(self.substeps):
            if present:
                st = self._read_bodies() if s else start
                pos[s] = st[:, pcol]
                if unicycle:
                    a = float(st[0, _READ_COLS["ANGLE"]][0])
                    raw[robot_slot, vel0] = sign * forward * np.array([math.cos(a), math.sin(a)])
                    v_r[s] = raw[robot_slot, vel0]
            write(self.space)  # pymunk.batch.set_space_bodies(self.space, _VEL_FIELDS, buf)
            space_calls.step(self.space, h)
        if not present:
            return None, None, None, None
        if not unicycle:
            v_r[:] = raw[robot_slot, vel0]  # written unchanged at every substep
        v_p = np.broadcast_to(rec[act + 1][:, _VEL_COLS["VELOCITY"]], (self.substeps, len(act), 2))
        return pos[:, 0], v_r, pos[:, act + 1], v_p

    def _substeps_timed(self, template, start, present, unicycle, sign, forward, act, h):
        """The physics substeps with scripted or recorded bodies: positions are written too."""
        vcol, wcol, pcol = _PV_COLS["VELOCITY"], _PV_COLS["ANGULAR_VELOCITY"], _PV_COLS["POSITION"]
        if present:
            p_r = np.empty((self.substeps, 2))
            v_r = np.empty((self.substeps, 2))
            p_p = np.empty((self.substeps, len(act), 2))
            v_p = np.empty((self.substeps, len(act), 2))
        for s in range(self.substeps):
            t_sub = self.time + s * h
            rec = template.copy()
            st = self._read_bodies() if s else start
            rec[:, pcol] = st[:, _READ_COLS["POSITION"]]
            if present and unicycle:
                a = float(st[0, _READ_COLS["ANGLE"]][0])
                rec[0, vcol] = sign * forward * np.array([math.cos(a), math.sin(a)])
            if self.recorded is not None:
                pos_r, vel_r, act_r = self._recorded_state(t_sub)
                rec[self.recorded_rows + 1, pcol] = pos_r
                rec[self.recorded_rows + 1, vcol] = np.where(act_r[:, None], vel_r, 0.0)
            if self.scripted is not None:
                pos_s, vel_s = self._scripted_state(s)
                rec[self.scripted_rows + 1, pcol] = pos_s
                rec[self.scripted_rows + 1, vcol] = vel_s
            self._write_bodies(rec, _POS_VEL_FIELDS, _PV_STRIDE)
            if present:
                p_r[s] = rec[0, pcol]
                v_r[s] = rec[0, vcol]
                p_p[s] = rec[act + 1, pcol]
                v_p[s] = rec[act + 1, vcol]
            space_calls.step(self.space, h)
        if not present:
            return None, None, None, None
        return p_r, v_r, p_p, v_p

    def _recorded_state(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Recorded rows' (P, 2) positions, velocities and (P,) activity at episode time ``t`` [s]."""
        return self.recorded.state(t)

    def _place_recorded(self, t: float) -> None:
        """Put the recorded bodies where the recording says at ``t`` (zero velocity when absent)."""
        pos, vel, act = self._recorded_state(t)
        st = self._read_bodies()
        rec = np.empty((len(st), _PV_STRIDE))
        rec[:, _PV_COLS["POSITION"]] = st[:, _READ_COLS["POSITION"]]
        rec[:, _PV_COLS["VELOCITY"]] = st[:, _READ_COLS["VELOCITY"]]
        rec[:, _PV_COLS["ANGULAR_VELOCITY"]] = st[:, _READ_COLS["ANGULAR_VELOCITY"]]
        rec[self.recorded_rows + 1, _PV_COLS["POSITION"]] = pos
        rec[self.recorded_rows + 1, _PV_COLS["VELOCITY"]] = np.where(act[:, None], vel, 0.0)
        self._write_bodies(rec, _POS_VEL_FIELDS, _PV_STRIDE)

    def _scripted_state(self, substep: int) -> tuple[np.ndarray, np.ndarray]:
        """Scripted obstacles' (C, 2) positions and velocities at ``substep`` of this cycle."""
        k = (self.cycle + self.scenario.episode.history_steps) * self.substeps + substep
        cache = self._scripted_cache
        if cache is not None and k < cache[0].shape[0]:
            return cache[0][k], cache[1][k]
        return self.scripted.state(self.time + substep * self.dt / self.substeps)

    # ------------------------------------------------------------------------------ sensors
    def _integrate_odometry(self) -> None:
        cfg = self.scenario.sensors.odometry
        noise = self._odom_rng.normal(size=3)
        v = self.robot_velocity + cfg.velocity_noise_std * noise[:2]
        w = float(self.robot_body.angular_velocity) + cfg.yaw_rate_noise_std * noise[2]
        self.odometry_velocity, self.odometry_yaw_rate = v, w
        self.odometry_pose = self.odometry_pose + np.array([v[0] * self.dt, v[1] * self.dt, w * self.dt])

    def planning_frame(self, position: np.ndarray, heading: float, previous_yaw: float | None = None) -> Frame2D:
        """The robot-centric planning frame (docs/frames.md)."""
        if self.limits.kinematics == "unicycle":
            return Frame2D(position, heading)
        to_goal = self.route.goal - position
        if np.linalg.norm(to_goal) < 1e-3 and previous_yaw is not None:
            return Frame2D(position, previous_yaw)
        return Frame2D(position, float(math.atan2(to_goal[1], to_goal[0])))

    def observe(self, localization: tuple[np.ndarray, float] | None = None, previous_yaw: float | None = None) -> Observation:
        """Sense: LiDAR, detections (line of sight), odometry, in the planning frame.

        ``localization`` overrides the ground-truth pose used for the frame (fault injection).
        """
        sc = self.scenario
        t = self.time
        if self.robot_present:
            true_pos, heading = self.robot_position, self.robot_heading
        else:  # warm-up: the sensors already run at the start, unseen by anyone
            to_goal = self.route.goal - self.route.start
            true_pos, heading = self.route.start.copy(), float(math.atan2(to_goal[1], to_goal[0]))
        loc_pos, loc_heading = localization if localization is not None else (true_pos, heading)
        frame = self.planning_frame(np.asarray(loc_pos, float), float(loc_heading), previous_yaw)
        pos, vel = self.participant_positions(), self.participant_velocities()
        act = np.flatnonzero(self.active)
        discs = np.concatenate([self.static_map.discs, np.column_stack([pos[act], self.specs.radii[act]])])
        angles, ranges = lidar_model.simulate_scan(true_pos, heading, sc.sensors.lidar, discs, self._edges, self._lidar_rng)
        scan = LidarScan(stamp=t, angles=angles + (loc_heading - frame.yaw), ranges=ranges,
                         range_min=sc.sensors.lidar.range_min, range_max=sc.sensors.lidar.range_max)
        det = self._detect(true_pos, pos, act)
        rel_pos = frame.points_to_frame(pos[det]) if len(det) else np.zeros((0, 2))
        rel_vel = frame.vectors_to_frame(vel[det]) if len(det) else np.zeros((0, 2))
        detections = Detections(stamp=t, ids=det, positions=rel_pos, velocities=rel_vel,
                                radii=self.specs.radii[det], classes=tuple(self.specs.classes[i] for i in det))
        odo = Odometry(stamp=t, velocity=getattr(self, "odometry_velocity", np.zeros(2)),
                       yaw_rate=getattr(self, "odometry_yaw_rate", 0.0), pose=self.odometry_pose)
        robot = RobotState(stamp=t, position=np.zeros(2),
                           velocity=frame.vectors_to_frame(self.robot_velocity),
                           heading=float(loc_heading - frame.yaw),
                           yaw_rate=float(self.robot_body.angular_velocity))
        goal = Goal(position=frame.points_to_frame(self.route.goal), tolerance=sc.episode.goal_tolerance)
        return Observation(stamp=t, frame=frame, robot=robot, goal=goal, scan=scan, odometry=odo,
                           detections=detections, static_map=self.static_map.transformed(frame))

    def _detect(self, origin: np.ndarray, pos: np.ndarray, act: np.ndarray) -> np.ndarray:
        """Ids of active participants in range and in line of sight (props and other people occlude)."""
        if not len(act):
            return np.zeros(0, np.int64)
        radii = self.specs.radii
        # (np.linalg.norm(pos[act] - origin, axis=1), written out: the same operations)
        off = pos[act] - origin
        dist = np.sqrt(off[:, 0] * off[:, 0] + off[:, 1] * off[:, 1])
        near = dist <= self.scenario.sensors.detection_range
        cand = act[near]
        if not len(cand):
            return np.zeros(0, np.int64)
        seen = lidar_model.visible(origin, pos[cand], radii[cand], self._edges, self.static_map.discs)
        vis = cand[seen]
        if not len(vis) or len(act) < 2:
            return vis.astype(np.int64)
        # Another participant hides j when it covers most of the line of sight to j's centre:
        # all (visible j, other k) pairs at once (geometry.point_segment_distance on x / y).
        d_j = dist[near][seen]  # (J,)
        closer = dist[None, :] < d_j[:, None]
        p_k, p_j = pos[act], pos[vis]
        gap = _point_segment_distance_xy(p_k[None, :, 0], p_k[None, :, 1], origin[0], origin[1],
                                         p_j[:, None, 0], p_j[:, None, 1])  # (J, A)
        hides = closer & (gap < 0.8 * radii[act][None, :]) & (act[None, :] != vis[:, None])
        return vis[~np.any(hides, axis=1)].astype(np.int64)

    # --------------------------------------------------------------------- snapshot / restore
    # Fixed for the episode once reset: shared by a snapshot and the world it is restored into.
    _STATIC = ("scenario", "static_map", "_segments", "_edges", "limits", "specs", "scripted", "_scripted_cache",
               "recorded", "jitter", "accel_limits", "_batch_buffers", "_batch_read", "_batch_write", "_timed",
               "_is_scripted_model", "_is_recorded_model", "_orca_rows", "_sf_rows", "_goal_counts", "_goals",
               "_final", "_pauses", "_leaves", "_new_goal", "_corridor", "_mates", "_radii1", "_padded1", "_reactive1", "_max_speeds1",
               "_yields", "_has_goal", "_goals_flat", "_goal_row0", "_reach", "_pause_lo", "_pause_hi", "_limited",
               "_accel_cap", "_any_pause", "_any_corridor", "_any_mates", "_observer_cache",
               "_batch_slots", "_batch_rows", "_batch_count", "_batch_perm")  # (these four: _index_bodies)

    def snapshot(self) -> bytes | dict[str, Any]:
        """Every mutable part of the world (physics, schedules, streams), serialised.

        One pickle of all of it, so shared references stay shared (the space and the bodies and
        shapes it holds). It holds what ``copy.deepcopy`` of the same state held before (pymunk's
        ``__getstate__``, numpy arrays and random generators exactly), several times faster.
        Known limit, before as now: pymunk 7 keeps no body's bias velocity (the contact solver's
        position correction, carried into the next step), so a snapshot taken while two bodies
        overlap does not replay bit for bit (tests/sim/test_world.py).
        """
        state = {k: v for k, v in self.__dict__.items() if k not in self._STATIC}
        try:
            return pickle.dumps(state, protocol=pickle.HIGHEST_PROTOCOL)
        except (pickle.PicklingError, AttributeError, TypeError):  # something set on the world that
            return copy.deepcopy(state)  # pickle cannot store (a local function): copy as before

    def restore(self, snapshot: bytes | dict[str, Any]) -> None:
        """Return the world to ``snapshot`` (which stays valid for further restores)."""
        state = pickle.loads(snapshot) if isinstance(snapshot, bytes) else copy.deepcopy(snapshot)
        self.__dict__.update(state)
        self._index_bodies()  # the restored space has new bodies (new ids)
