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
from dataclasses import dataclass
from typing import Any

import numpy as np
import pymunk

from jppd_core import config
from jppd_core.shortest_path import shortest_path_length
from jppd_core.sim import lidar as lidar_model
from jppd_core.sim.geometry import closest_approach, point_segment_distance, swept_static_clearance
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
        return np.array([b.position for b in self.bodies], dtype=float).reshape(-1, 2)

    def participant_velocities(self) -> np.ndarray:
        """(N, 2) [m/s]; zero for inactive participants."""
        v = np.array([b.velocity for b in self.bodies], dtype=float).reshape(-1, 2)
        v[~self.active] = 0.0
        return v

    # ----------------------------------------------------------------------------- activity
    def _update_activity(self) -> None:
        sp = self.specs
        t = self.time + self.warmup
        recorded_active = self._recorded_state(self.time)[2] if self.recorded is not None else None
        for i in range(sp.count):
            should = (not self.left[i]) and (sp.motion_models[i] == "scripted" or t >= sp.spawn_times[i])
            if sp.motion_models[i] == "recorded":  # present only while recorded
                should = bool(recorded_active[i - self.recorded_rows[0]])
            timed = sp.motion_models[i] in ("scripted", "recorded")
            if should and not self.active[i] and not timed and self._spawn_blocked(i):
                should = False  # someone stands on the spawn point: enter once it is clear
            if should and not self.active[i]:
                self.active[i] = True
                self.shapes[i].filter = pymunk.ShapeFilter(group=1) if timed else pymunk.ShapeFilter()
            elif not should and self.active[i]:
                self.active[i] = False
                self.shapes[i].filter = NOTHING
                self.bodies[i].velocity = (0.0, 0.0)

    def _spawn_blocked(self, i: int) -> bool:
        """True when participant i's spawn disc is within SPAWN_CLEARANCE_M of the robot or anyone present.

        Without this a participant could appear on top of the robot (or another person) from
        behind a door or a corner: a collision no planner could avoid or cause.
        """
        p = np.asarray(self.bodies[i].position, float)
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
        """(N + 1, N + 1) bool: row i perceives column j; row/column 0 is the robot."""
        sp = self.specs
        n = sp.count
        perceives = np.zeros((n + 1, n + 1), bool)
        present = np.concatenate([[self.robot_present], self.active])
        discs = self.static_map.discs
        edges = self.static_map.all_segments()
        for i in range(n):
            if not (self.active[i] and sp.reactive[i]):
                continue
            me = pos[i + 1]
            offsets = pos - me
            dist = np.linalg.norm(offsets, axis=1)
            edge = dist - radii - radii[i + 1]
            in_range = present & (dist - radii <= sp.sensing_range[i])
            in_range[i + 1] = False
            if sp.inattentive[i]:
                in_range[0] = False
            if not in_range.any():
                continue
            # In view of where one walks or where one is about to turn (the next target), so a
            # turn toward a new goal does not walk blindly into someone behind.
            bearing = np.arctan2(offsets[:, 1], offsets[:, 0])
            in_view = edge <= PROXIMITY_AWARENESS_M
            for head in (self.headings[i], self.target_headings[i]):
                ang = np.abs((bearing - head + np.pi) % (2 * np.pi) - np.pi)
                in_view |= ang <= sp.fov[i] / 2
            cand = np.flatnonzero(in_range & in_view)
            if len(cand):
                seen = lidar_model.visible(me, pos[cand], radii[cand], edges, discs)
                perceives[i + 1, cand[seen]] = True
        return perceives

    def _preferred_velocities(self, pos: np.ndarray, perceives: np.ndarray) -> np.ndarray:
        """(N, 2) [m/s] what each reactive participant would like to do, from its schedule."""
        sp = self.specs
        t = self.time
        pref = np.zeros((sp.count, 2))
        for i in range(sp.count):
            if not (self.active[i] and sp.reactive[i]):
                continue
            goals = sp.goals[i]
            last = self._final_index(i)
            p = pos[i + 1]
            while self.goal_index[i] < last and np.linalg.norm(goals[self.goal_index[i]] - p) < GOAL_REACHED_M + sp.radii[i]:
                self.goal_index[i] += 1
            target = goals[self.goal_index[i]]
            to_target = target - p
            d = float(np.linalg.norm(to_target))
            if self.goal_index[i] == last and d < GOAL_REACHED_M + sp.radii[i]:
                if sp.at_goal[i] == "leave":
                    self.left[i] = True
                continue  # stop (or leave) at the final goal
            speed = sp.pref_speeds[i]
            pauses = sp.pauses[i]
            if len(pauses) and np.any((pauses[:, 0] <= t) & (t < pauses[:, 1])):
                continue
            if self.goal_index[i] == last and sp.at_goal[i] != "new_goal":
                speed = min(speed, d / 1.0)  # arrive gently at a final goal
            direction = to_target / max(d, 1e-9)
            if sp.behaviours[i] == "corridor_following" and d > 1.0:
                # Keep to the right: aim at a point beside the target (two-way corridor flow).
                right = np.array([direction[1], -direction[0]])
                aim = to_target + LANE_OFFSET_M * right
                direction = aim / float(np.linalg.norm(aim))
            if sp.groups[i] >= 0:
                mates = np.flatnonzero((sp.groups == sp.groups[i]) & perceives[i + 1, 1:])
                if len(mates):
                    pull = pos[mates + 1].mean(axis=0) - p
                    direction = direction + 0.3 * pull / max(1.0, float(np.linalg.norm(pull)))
                    direction = direction / max(float(np.linalg.norm(direction)), 1e-9)
            if sp.yield_distance[i] > 0 and perceives[i + 1, 0]:
                gap = float(np.linalg.norm(pos[0] - p)) - self.scenario.robot.radius - sp.radii[i]
                speed *= float(np.clip(gap / sp.yield_distance[i] - 0.5, 0.0, 1.0))
            pref[i] = speed * direction
        return pref

    def _final_index(self, i: int) -> int:
        """Index in ``goals[i]`` of the last target: all of them for new_goal, else the first goal."""
        sp = self.specs
        if sp.at_goal[i] == "new_goal":
            return len(sp.goals[i]) - 1
        return min(int(sp.waypoint_counts[i]), len(sp.goals[i]) - 1)

    def _decide_participants(self) -> None:
        """Once per control cycle: each reactive participant picks its velocity."""
        sp = self.specs
        if not sp.count:
            return
        pos = np.concatenate([self.robot_position[None], self.participant_positions()])
        vel = np.concatenate([self.robot_velocity[None], self.participant_velocities()])
        radii = np.concatenate([[self.scenario.robot.radius], sp.radii])
        # People keep a little personal space: avoidance uses padded radii, physics the true ones
        # (ORCA puts velocities on the velocity-obstacle boundary, i.e. exactly grazing).
        padded = radii + PERSONAL_SPACE_M
        for i in range(sp.count):
            if len(sp.goals[i]):
                g = sp.goals[i][self.goal_index[i]] - pos[i + 1]
                self.target_headings[i] = math.atan2(g[1], g[0])
            speed = float(np.linalg.norm(vel[i + 1]))
            self.headings[i] = math.atan2(vel[i + 1, 1], vel[i + 1, 0]) if speed > 0.05 else self.target_headings[i]
        perceives = self._participant_perception(pos, vel, radii)
        pref = self._preferred_velocities(pos, perceives)
        moving = np.linalg.norm(pref, axis=1) > 0
        # A small jitter from each participant's own schedule breaks symmetric deadlocks.
        pref[moving] += self.jitter[self.cycle + self.scenario.episode.history_steps][moving]
        pref = np.concatenate([np.zeros((1, 2)), pref])
        reactive = np.concatenate([[False], sp.reactive])
        responsibility = np.where(reactive[None, :] & perceives.T, 0.5, 1.0)
        # People expect a moving robot to do its half, as they do of each other; a robot that
        # stands still will not, so they go round it on their own.
        robot_moving = float(np.linalg.norm(vel[0])) >= STANDING_SPEED
        responsibility[:, 0] = ROBOT_RESPONSIBILITY if robot_moving else 1.0
        for i in np.flatnonzero(sp.yield_distance > 0):
            responsibility[i + 1, 0] = 1.0  # yielding participants take the whole avoidance
        max_speeds = np.concatenate([[0.0], sp.max_speeds])
        act = np.concatenate([[False], self.active & sp.reactive & ~self.left])
        orca_rows = act & np.array([False] + [m == "orca" for m in sp.motion_models])
        sf_rows = act & np.array([False] + [m == "social_force" for m in sp.motion_models])
        # Everyone present is a potential neighbour; the robot row is always in the set (the
        # twin hides it through ``perceives`` alone) so the twin takes the same arithmetic path.
        present = np.concatenate([[True], self.active & ~self.left])
        new = vel.copy()
        pc = self.scenario.participants
        if orca_rows.any():
            v = orca_velocities(pos, vel, padded, pref, max_speeds, perceives, responsibility,
                                pc.time_horizon_s, self.dt, segments=self._segments,
                                max_neighbours=pc.max_neighbours, active=present)
            new[orca_rows] = v[orca_rows]
        if sf_rows.any():
            v = social_force_velocities(pos, vel, padded, pref, max_speeds, perceives, self.dt,
                                        segments=self._segments, active=present)
            new[sf_rows] = v[sf_rows]
        decided = new[1:]
        # Everyone's velocity changes are bounded by their class (carts and wheelchairs smoother).
        limited = np.isfinite(self.accel_limits)
        if limited.any():
            dv = decided[limited] - vel[1:][limited]
            cap = (self.accel_limits[limited] * self.dt)[:, None]
            norm = np.linalg.norm(dv, axis=1, keepdims=True)
            decided[limited] = vel[1:][limited] + dv * np.minimum(1.0, cap / np.maximum(norm, 1e-12))
        decided[~self.active] = 0.0
        self.decided_velocities = decided

    # ----------------------------------------------------------------------------------- step
    def step(self, command_velocity: np.ndarray, command_yaw_rate: float) -> dict[str, Any]:
        """Advance one control period with the robot commanded in the world frame.

        The command goes through the actuator limits first. Returns per-cycle physics facts:
        ``min_clearance`` (N,) [m] closest approach to each participant within every substep
        (+inf when inactive or the robot is absent), ``min_static_clearance`` [m],
        ``executed`` (3,) the executed (vx, vy, yaw rate) and ``rejected_non_finite``.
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
        forward = float(np.linalg.norm(out.velocity))
        sign = 1.0 if forward == 0 or float(out.velocity @ [math.cos(self.robot_heading), math.sin(self.robot_heading)]) >= 0 else -1.0
        for s in range(self.substeps):
            t_sub = self.time + s * h
            if self.robot_present:
                if self.limits.kinematics == "unicycle":
                    a = self.robot_body.angle
                    v_r = sign * forward * np.array([math.cos(a), math.sin(a)])
                else:
                    v_r = out.velocity
                self.robot_body.velocity = tuple(v_r)
                self.robot_body.angular_velocity = out.yaw_rate
            else:
                self.robot_body.velocity = (0.0, 0.0)
                self.robot_body.angular_velocity = 0.0
            for i in np.flatnonzero(self.active):
                if self.specs.motion_models[i] not in ("scripted", "recorded"):
                    self.bodies[i].velocity = tuple(self.decided_velocities[i])
            if self.recorded is not None:
                self._place_recorded(t_sub)
            if self.scripted is not None:
                pos_s, vel_s = self._scripted_state(s)
                for k, row in enumerate(self.scripted_rows):
                    self.bodies[row].position = tuple(pos_s[k])
                    self.bodies[row].velocity = tuple(vel_s[k])
            if self.robot_present:
                p_r = self.robot_position
                v_r = self.robot_velocity
                act = np.flatnonzero(self.active)
                if len(act):
                    pos = self.participant_positions()[act]
                    vel = np.array([self.bodies[i].velocity for i in act], dtype=float).reshape(-1, 2)
                    d = closest_approach(p_r - pos, v_r - vel, h) - self.scenario.robot.radius - self.specs.radii[act]
                    min_clear[act] = np.minimum(min_clear[act], d)
                min_static = min(min_static, swept_static_clearance(p_r, p_r + v_r * h, self.scenario.robot.radius, self.static_map))
            self.space.step(h)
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

    def _recorded_state(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Recorded rows' (P, 2) positions, velocities and (P,) activity at episode time ``t`` [s]."""
        return self.recorded.state(t)

    def _place_recorded(self, t: float) -> None:
        """Put the recorded bodies where the recording says at ``t`` (zero velocity when absent)."""
        pos, vel, act = self._recorded_state(t)
        for k, row in enumerate(self.recorded_rows):
            self.bodies[row].position = tuple(pos[k])
            self.bodies[row].velocity = tuple(vel[k]) if act[k] else (0.0, 0.0)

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
        edges = self.static_map.all_segments()
        angles, ranges = lidar_model.simulate_scan(true_pos, heading, sc.sensors.lidar, discs, edges, self._lidar_rng)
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
        dist = np.linalg.norm(pos[act] - origin, axis=1)
        cand = act[dist <= self.scenario.sensors.detection_range]
        if not len(cand):
            return np.zeros(0, np.int64)
        seen = lidar_model.visible(origin, pos[cand], radii[cand], self.static_map.all_segments(), self.static_map.discs)
        out = []
        for j, ok in zip(cand, seen):
            if not ok:
                continue
            # Another participant hides j when it covers most of the line of sight to j's centre.
            d_j = np.linalg.norm(pos[j] - origin)
            others = act[act != j]
            if len(others):
                closer = np.linalg.norm(pos[others] - origin, axis=1) < d_j
                gap = point_segment_distance(pos[others], origin[None], pos[j][None])
                if np.any(closer & (gap < 0.8 * radii[others])):
                    continue
            out.append(j)
        return np.array(out, dtype=np.int64)

    # --------------------------------------------------------------------- snapshot / restore
    _STATIC = ("scenario", "static_map", "_segments", "limits", "specs", "scripted", "_scripted_cache", "recorded",
               "jitter", "accel_limits")

    def snapshot(self) -> dict[str, Any]:
        """A deep copy of every mutable part of the world (physics, schedules, streams)."""
        state = {k: v for k, v in self.__dict__.items() if k not in self._STATIC}
        return copy.deepcopy(state)

    def restore(self, snapshot: dict[str, Any]) -> None:
        """Return the world to ``snapshot`` (which stays valid for further restores)."""
        self.__dict__.update(copy.deepcopy(snapshot))


