"""``MujocoWorld``: the 2D world's episode played on MuJoCo physics (``world: {engine: mujoco}``).

What it shares with ``jppd_core.sim.world.World`` (it subclasses it): the route, the
participants drawn at reset and every decision they take (schedules, perception, ORCA / social
force, acceleration bounds, spawn clearance, scripted and recorded motion), the sensor streams,
the detections and the planning frame. What MuJoCo does instead of pymunk:

- the robot is a differential-drive base (``jppd_core.sim3d.base``) whose two wheel servos get
  the actuator-limited forward speed and yaw rate as wheel-speed targets, ramped over the
  control period (a motor controller's setpoint ramp); the base's motion is what wheel-floor
  contact with this episode's friction (``robot/wheel_friction`` stream, uniform in
  ``world.mujoco.wheel_friction``) makes of it; odometry integrates the wheel encoders;
- participants are mocap capsules, moved every physics step along the velocity their model
  decided (timed rows along their recording / script), touching only the robot;
- the LiDAR is ``mj_multiRay`` (``jppd_core.sim3d.lidar``) with the 2D model's noise;
- a collision is a MuJoCo contact between the chassis and a participant's, wall's or prop's
  geom, checked after every physics step. The clearances recorded for the metrics are the 2D
  world's exact closest approaches over the substeps from MuJoCo's states, but contacts decide:
  a clearance is floored at 0 when MuJoCo saw no contact, and is the contact's distance (< 0)
  when it did.

While the robot is absent (warm-up, the twin) nothing in MuJoCo moves but the mocap bodies, so
no physics step runs. Physics steps are ``ceil(substep / world.mujoco.timestep)`` per substep.
"""

from __future__ import annotations

import copy
import math
import pickle
from typing import Any

import numpy as np

from jppd_core import config
from jppd_core.sim.geometry import closest_approach, swept_static_clearances
from jppd_core.sim.robot import apply_actuator_limits
from jppd_core.sim.world import World
from jppd_core.sim3d import base, lidar, model, require_mujoco
from jppd_core.streams import stream
from jppd_core.types import Detections, Goal, LidarScan, Observation, Odometry, RobotState

SETTLE_STEPS = 100  # physics steps the parked base settles on its wheels at reset (0.2 s at 2 ms)


class _Slot:
    """Stands in for the pymunk body / shape that ``World._update_activity`` writes to (its
    ``filter`` and ``velocity``); the MuJoCo world reads ``World.active`` afterwards instead."""

    filter: Any = None
    velocity: Any = None


class MujocoWorld(World):
    """One episode's world on MuJoCo. Call ``reset()`` before anything else.

    Args:
        scenario: a validated scenario with ``world.engine: mujoco`` and a unicycle robot.
        episode_seed: the episode's seed (every stream derives from it).
        mode: ``"robot"`` or ``"twin"`` (the robot never appears), as ``World``.
    """

    def __init__(self, scenario: config.Scenario, episode_seed: int, mode: str = "robot"):
        self.mujoco = require_mujoco()
        super().__init__(scenario, episode_seed, mode)
        self.settings = scenario.world.mujoco or config.MujocoSettings()
        self.geometry = base.BaseGeometry.for_radius(scenario.robot.radius)
        h = self.dt / self.substeps
        self.physics_steps = max(1, int(math.ceil(h / self.settings.timestep - 1e-9)))  # per substep

    # ------------------------------------------------------------------------------ building
    def _build_space(self) -> None:
        """(Called by ``World.reset``.) Compile the episode's model; the base settles while parked."""
        mj = self.mujoco
        lo, hi = self.settings.wheel_friction
        self.wheel_friction = float(lo + (hi - lo) * stream(self.episode_seed, "robot/wheel_friction").random())
        sp = self.specs
        em = model.build_xml(self.static_map, self.geometry, self.wheel_friction, self.parking, sp.radii,
                             sp.classes, self.dt / self.substeps / self.physics_steps)
        self.model = mj.MjModel.from_xml_string(em.xml)
        self.data = mj.MjData(self.model)
        m = self.model
        self._mocap_rows = np.array([m.body_mocapid[m.body(b).id] for b in em.participant_bodies], dtype=np.int64)
        self._chassis = m.geom("chassis").id
        # geom id -> participant row (>= 0), static (-2), anything else (-1)
        role = np.full(m.ngeom, -1, dtype=np.int64)
        role[[m.geom(b).id for b in em.participant_bodies]] = np.arange(len(em.participant_bodies))
        role[m.geom_group == lidar.STATIC_GROUP] = -2
        self._geom_role = role
        self._free_q = m.jnt_qposadr[m.joint("robot").id]
        self._free_v = m.jnt_dofadr[m.joint("robot").id]
        self._wheel_v = np.array([m.jnt_dofadr[m.joint(j).id] for j in ("wheel_left", "wheel_right")])
        mj.mj_forward(m, self.data)
        for _ in range(SETTLE_STEPS):
            mj.mj_step(m, self.data)
        self.data.time = 0.0
        self._p_pos = np.array(sp.starts, dtype=float).reshape(-1, 2).copy()  # (N, 2) [m]
        self._p_vel = np.zeros_like(self._p_pos)  # (N, 2) [m/s], zero while inactive
        self.bodies = [_Slot() for _ in range(sp.count)]
        self.shapes = [_Slot() for _ in range(sp.count)]
        self._wheel_ctrl = np.zeros(2)  # [rad/s] the servos' current targets
        self.last_slip = np.zeros(2)  # [m/s] the wheels' slip at the end of the last cycle

    def _index_bodies(self) -> None:
        """No pymunk batch order here: rows are the model's (row 0 the robot)."""

    def _place_robot(self) -> None:
        """At t = 0 the settled base appears at its start (or stays parked), facing its goal."""
        if self.mode == "twin":
            return
        self.robot_present = True
        to_goal = self.route.goal - self.route.start
        yaw = math.atan2(to_goal[1], to_goal[0])
        q, v = self.data.qpos, self.data.qvel
        a = self._free_q
        if not self.robot_parked:
            q[a:a + 2] = self.route.start
        settled = q[a + 3:a + 7].copy()
        turn = np.array([math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)])
        out = np.empty(4)
        self.mujoco.mju_mulQuat(out, turn, settled)
        q[a + 3:a + 7] = out
        v[:] = 0.0
        self.mujoco.mj_forward(self.model, self.data)
        self.odometry_pose = np.array([*self.robot_position, self.robot_heading])

    # ------------------------------------------------------------------------------ accessors
    @property
    def robot_position(self) -> np.ndarray:
        a = self._free_q
        return np.array(self.data.qpos[a:a + 2], dtype=float)

    @property
    def robot_velocity(self) -> np.ndarray:
        """(2,) [m/s] the chassis's planar velocity, world frame (a free joint's linear velocity)."""
        a = self._free_v
        return np.array(self.data.qvel[a:a + 2], dtype=float)

    @property
    def robot_heading(self) -> float:
        w, x, y, z = self.data.qpos[self._free_q + 3:self._free_q + 7]
        return float(math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z)))

    @property
    def robot_yaw_rate_true(self) -> float:
        """[rad/s] about the world's z axis (a free joint's angular velocity is in the body frame)."""
        w_local = self.data.qvel[self._free_v + 3:self._free_v + 6]
        return float(self.data.xmat[self.model.body("robot").id].reshape(3, 3)[2] @ w_local)

    @property
    def wheel_speeds(self) -> np.ndarray:
        """(2,) [rad/s] left and right wheel speeds (the encoders)."""
        return np.array(self.data.qvel[self._wheel_v], dtype=float)

    def _body_state(self) -> tuple[np.ndarray, np.ndarray]:
        """Positions and velocities (1 + N, 2), row 0 the robot, as ``World._body_state``."""
        pos = np.empty((self.specs.count + 1, 2))
        vel = np.empty_like(pos)
        pos[0], vel[0] = self.robot_position, self.robot_velocity
        pos[1:], vel[1:] = self._p_pos, self._p_vel
        return pos, vel

    def _body_read(self) -> np.ndarray:
        raise NotImplementedError("MujocoWorld keeps no pymunk batch records")

    # ------------------------------------------------------------------------------ activity
    def _update_activity(self) -> None:
        """``World._update_activity`` (spawn times, spawn clearance, leaving), then the bodies follow."""
        super()._update_activity()
        self._p_vel[~self.active] = 0.0
        self._sync_mocap()

    def _sync_mocap(self, positions: np.ndarray | None = None) -> None:
        """Mocap capsules at ``positions`` (N, 2) [m] (default: the participants'); inactive ones hidden."""
        mp = self.data.mocap_pos
        rows = self._mocap_rows
        mp[rows, :2] = self._p_pos if positions is None else positions
        mp[rows, 2] = np.where(self.active, 0.0, model.HIDDEN_Z_M)

    # ----------------------------------------------------------------------------------- step
    def step(self, command_velocity: np.ndarray, command_yaw_rate: float) -> dict[str, Any]:
        """Advance one control period with the robot commanded in the world frame.

        Returns what ``World.step`` returns (``min_clearance`` (N,) [m], ``min_static_clearance``
        [m], ``executed`` (3,) the actuator-limited (vx, vy, yaw rate) sent to the wheels,
        ``rejected_non_finite``) plus ``contacts``: (what, depth [m]) of the chassis's contacts
        this cycle ("participant:<i>" or "static"), ``slip`` (2,) [m/s] the wheels' slip at the end.
        """
        if not self._ready:
            raise RuntimeError("MujocoWorld.step() called before reset()")
        present = self.robot_present
        heading = self.robot_heading
        out = apply_actuator_limits(self.robot_velocity if present else np.zeros(2), heading,
                                    command_velocity, command_yaw_rate, self.limits, self.dt)
        if not present:
            out = type(out)(np.zeros(2), 0.0, out.rejected_non_finite)
        self._decide_participants()
        n, h = self.specs.count, self.dt / self.substeps
        forward = float(out.velocity @ np.array([math.cos(heading), math.sin(heading)]))
        target = self.geometry.wheel_targets(forward, out.yaw_rate)
        act = self.active.nonzero()[0]
        driven = self.active & ~self._timed
        self._p_vel[driven] = self.decided_velocities[driven]
        p_r, v_r = np.zeros((self.substeps, 2)), np.zeros((self.substeps, 2))
        p_p, v_p = np.zeros((self.substeps, len(act), 2)), np.zeros((self.substeps, len(act), 2))
        touch_p = np.zeros(n)  # deepest contact distance per participant [m] (< 0: touched)
        touch_s = 0.0
        contacts: list[tuple[str, float]] = []
        start_ctrl = self._wheel_ctrl.copy()
        for s in range(self.substeps):
            self._timed_state(s)
            p_p[s], v_p[s] = self._p_pos[act], self._p_vel[act]
            if present:
                p_r[s], v_r[s] = self.robot_position, self.robot_velocity
                self._wheel_ctrl = start_ctrl + (target - start_ctrl) * ((s + 1) / self.substeps)
                self.data.ctrl[:] = self._wheel_ctrl
                touch_s = self._physics(h, touch_p, touch_s, contacts)
            self._p_pos = self._p_pos + self._p_vel * h
        min_clear = np.full(n, np.inf)
        min_static = np.inf
        if present:
            if len(act):
                d = closest_approach(p_r[:, None, :] - p_p, v_r[:, None, :] - v_p, h) \
                    - self.scenario.robot.radius - self.specs.radii[act]
                min_clear[act] = d.min(axis=0)
            min_static = float(np.min(swept_static_clearances(p_r, p_r + v_r * h, self.scenario.robot.radius,
                                                              self.static_map)))
            # MuJoCo's contacts decide: touched -> the contact's distance, untouched -> at least 0.
            min_clear = np.where(touch_p < 0.0, np.minimum(min_clear, touch_p), np.maximum(min_clear, 0.0))
            min_static = min(min_static, touch_s) if touch_s < 0.0 else max(min_static, 0.0)
            self.last_slip = self.geometry.slip(self.wheel_speeds, float(self.robot_velocity @ np.array(
                [math.cos(self.robot_heading), math.sin(self.robot_heading)])), self.robot_yaw_rate_true)
        self.cycle += 1
        if self.recorded is not None:  # exactly the recording at the new time, as World does
            pos, vel, on = self._recorded_state(self.time)
            self._p_pos[self.recorded_rows] = pos
            self._p_vel[self.recorded_rows] = np.where(on[:, None], vel, 0.0)
        self._update_activity()
        if self.robot_present:
            self._integrate_odometry()
        if self.cycle == 0:
            self._place_robot()
        return {"min_clearance": min_clear, "min_static_clearance": min_static,
                "executed": np.array([out.velocity[0], out.velocity[1], out.yaw_rate]),
                "rejected_non_finite": out.rejected_non_finite, "contacts": contacts, "slip": self.last_slip.copy()}

    def _timed_state(self, substep: int) -> None:
        """Scripted and recorded rows where their script / recording puts them at ``substep``."""
        t_sub = self.time + substep * self.dt / self.substeps
        if self.recorded is not None:
            pos, vel, on = self._recorded_state(t_sub)
            self._p_pos[self.recorded_rows] = pos
            self._p_vel[self.recorded_rows] = np.where(on[:, None], vel, 0.0)
        if self.scripted is not None:
            pos, vel = self._scripted_state(substep)
            self._p_pos[self.scripted_rows] = pos
            self._p_vel[self.scripted_rows] = vel

    def _physics(self, h: float, touch_p: np.ndarray, touch_s: float, contacts: list) -> float:
        """One substep of ``physics_steps`` MuJoCo steps, participants moving along their velocities.

        Records the chassis's contacts in ``touch_p`` (N,) [m] (in place), ``contacts``; returns
        the deepest static contact distance so far [m].
        """
        mj, m, d = self.mujoco, self.model, self.data
        k = self.physics_steps
        self._sync_mocap()
        mp, rows = d.mocap_pos, self._mocap_rows
        pos, step = self._p_pos.copy(), self._p_vel * (h / k)
        chassis = self._chassis
        for j in range(k):
            if j:
                pos += step
                mp[rows, :2] = pos
            mj.mj_step(m, d)
            # The wheels' floor contacts are always there: look further only when the chassis touches.
            if any(chassis in pair for pair in d.contact.geom.tolist()):
                touch_s = self._contacts(touch_p, touch_s, contacts)
        return touch_s

    def _contacts(self, touch_p: np.ndarray, touch_s: float, contacts: list) -> float:
        """Fold this physics step's chassis contacts into ``touch_p`` / ``contacts``; the static depth."""
        c = self.data.contact
        for (g1, g2), dd in zip(c.geom.tolist(), c.dist.tolist()):
            if self._chassis not in (g1, g2):
                continue
            other = g2 if g1 == self._chassis else g1
            role = int(self._geom_role[other])
            dd = min(float(dd), -1e-9)  # a reported contact is a touch, even at distance 0
            if role >= 0:
                touch_p[role] = min(touch_p[role], dd)
                contacts.append((f"participant:{role}", -dd))
            elif role == -2:
                touch_s = min(touch_s, dd)
                contacts.append(("static", -dd))
        return touch_s

    # ------------------------------------------------------------------------------ sensors
    def _integrate_odometry(self) -> None:
        """Dead reckoning from the wheel encoders (the 2D world's noise draws): slip becomes drift."""
        cfg = self.scenario.sensors.odometry
        noise = self._odom_rng.normal(size=3)
        forward, yaw_rate = self.geometry.wheel_odometry(self.wheel_speeds)
        yaw = float(self.odometry_pose[2])
        v = forward * np.array([math.cos(yaw), math.sin(yaw)]) + cfg.velocity_noise_std * noise[:2]
        w = yaw_rate + cfg.yaw_rate_noise_std * noise[2]
        self.odometry_velocity, self.odometry_yaw_rate = v, w
        self.odometry_pose = self.odometry_pose + np.array([v[0] * self.dt, v[1] * self.dt, w * self.dt])

    def sensor_origin(self) -> np.ndarray:
        """(3,) [m] the LiDAR's position: on the chassis's axis at ``lidar_height`` above the floor
        (at the route's start while the robot is absent, as ``World.observe`` senses there)."""
        if not self.robot_present:
            return np.array([*self.route.start, self.settings.lidar_height])
        b = self.model.body("robot").id
        up = self.settings.lidar_height - base.WHEEL_RADIUS_M  # the body frame is at axle height
        return self.data.xpos[b] + self.data.xmat[b].reshape(3, 3) @ np.array([0.0, 0.0, up])

    def observe(self, localization: tuple[np.ndarray, float] | None = None,
                previous_yaw: float | None = None) -> Observation:
        """``World.observe`` with the scan cast in MuJoCo (same frame, detections and odometry)."""
        sc = self.scenario
        t = self.time
        if self.robot_present:
            true_pos, heading = self.robot_position, self.robot_heading
        else:  # warm-up: the sensors already run at the start, unseen by anyone
            to_goal = self.route.goal - self.route.start
            true_pos, heading = self.route.start.copy(), float(math.atan2(to_goal[1], to_goal[0]))
        loc_pos, loc_heading = localization if localization is not None else (true_pos, heading)
        frame = self.planning_frame(np.asarray(loc_pos, float), float(loc_heading), previous_yaw)
        self._sync_mocap()
        self.mujoco.mj_kinematics(self.model, self.data)  # geom poses of the current state for the rays
        angles, true = lidar.cast_scan(self.mujoco, self.model, self.data, self.sensor_origin(), heading,
                                       sc.sensors.lidar)
        ranges = lidar.add_noise(true, sc.sensors.lidar, self._lidar_rng)
        scan = LidarScan(stamp=t, angles=angles + (loc_heading - frame.yaw), ranges=ranges,
                         range_min=sc.sensors.lidar.range_min, range_max=sc.sensors.lidar.range_max)
        pos, vel = self.participant_positions(), self.participant_velocities()
        det = self._detect(true_pos, pos, np.flatnonzero(self.active))
        rel_pos = frame.points_to_frame(pos[det]) if len(det) else np.zeros((0, 2))
        rel_vel = frame.vectors_to_frame(vel[det]) if len(det) else np.zeros((0, 2))
        detections = Detections(stamp=t, ids=det, positions=rel_pos, velocities=rel_vel,
                                radii=self.specs.radii[det], classes=tuple(self.specs.classes[i] for i in det))
        odo = Odometry(stamp=t, velocity=getattr(self, "odometry_velocity", np.zeros(2)),
                       yaw_rate=getattr(self, "odometry_yaw_rate", 0.0), pose=self.odometry_pose)
        yaw_rate = self.robot_yaw_rate_true if self.robot_present else 0.0
        robot = RobotState(stamp=t, position=np.zeros(2), velocity=frame.vectors_to_frame(self.robot_velocity),
                           heading=float(loc_heading - frame.yaw), yaw_rate=yaw_rate)
        goal = Goal(position=frame.points_to_frame(self.route.goal), tolerance=sc.episode.goal_tolerance)
        return Observation(stamp=t, frame=frame, robot=robot, goal=goal, scan=scan, odometry=odo,
                           detections=detections, static_map=self.static_map.transformed(frame))

    # --------------------------------------------------------------------- snapshot / restore
    _STATIC_3D = World._STATIC + ("mujoco", "model", "settings", "geometry", "_mocap_rows", "_chassis",
                                  "_geom_role", "_free_q", "_free_v", "_wheel_v", "data")

    def snapshot(self) -> tuple[bytes, Any]:
        """Every mutable part: the Python state pickled, MuJoCo's ``MjData`` copied."""
        state = {k: v for k, v in self.__dict__.items() if k not in self._STATIC_3D}
        return pickle.dumps(state, protocol=pickle.HIGHEST_PROTOCOL), copy.copy(self.data)

    def restore(self, snapshot: tuple[bytes, Any]) -> None:
        """Return the world to ``snapshot`` (which stays valid for further restores)."""
        state, data = snapshot
        self.__dict__.update(pickle.loads(state))
        self.data = copy.copy(data)
