"""The MJCF of one episode: floor, walls and props, the wheeled robot, participant capsules.

Collision bits (contype / conaffinity) keep the contacts to those the episode needs: wheels and
casters on the floor (bit 0), the robot's chassis against walls, props and participants (bit 1).
Participants are mocap bodies moved by their own models (they touch only the robot, as people
are not pushed by a robot); their capsules reach below the floor so the chassis meets their full
radius at any height. Walls are 1 m high boxes 2 x ``WALL_HALF_THICKNESS_M`` thick on their
segment, disc props cylinders, polygon and box props extruded convex meshes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from jppd_core.sim3d import base
from jppd_core.sim3d.lidar import FLOOR_GROUP, PARTICIPANT_GROUP, ROBOT_GROUP, STATIC_GROUP
from jppd_core.types import StaticMap

WALL_HEIGHT_M = 1.0
WALL_HALF_THICKNESS_M = 0.005  # thin, so a wall's face is within 5 mm of its segment (LiDAR, contact)
HEIGHT_M = {"pedestrian": 1.7, "cart": 1.0, "wheelchair": 1.2, "obstacle": 1.0}
HIDDEN_Z_M = -50.0  # inactive participants wait below the floor: no ray or contact reaches them


@dataclass(frozen=True)
class EpisodeModel:
    """What ``build_xml`` was asked for, kept to read the compiled model back."""

    xml: str
    participant_bodies: tuple[str, ...]  # mocap body names, row i = participant i
    wheel_friction: float  # wheel-ground sliding friction of this episode


def _f(*values: float) -> str:
    return " ".join(f"{v:.9g}" for v in values)


def _static_geoms(static_map: StaticMap) -> tuple[list[str], list[str]]:
    """Assets and geoms of the walls and props (collision bit 1, geom group ``STATIC_GROUP``)."""
    common = f'contype="2" conaffinity="0" group="{STATIC_GROUP}" rgba="0.6 0.6 0.65 1"'
    assets, geoms = [], []
    for k, (a, b) in enumerate(np.asarray(static_map.segments, float).reshape(-1, 2, 2)):
        mid, d = (a + b) / 2.0, b - a
        half = max(float(np.hypot(*d)) / 2.0, 1e-4)
        yaw = math.degrees(math.atan2(d[1], d[0]))
        geoms.append(f'<geom name="wall{k}" type="box" pos="{_f(mid[0], mid[1], WALL_HEIGHT_M / 2)}" '
                     f'euler="0 0 {yaw:.9g}" size="{_f(half, WALL_HALF_THICKNESS_M, WALL_HEIGHT_M / 2)}" {common}/>')
    for k, (cx, cy, r) in enumerate(np.asarray(static_map.discs, float).reshape(-1, 3)):
        geoms.append(f'<geom name="disc{k}" type="cylinder" pos="{_f(cx, cy, WALL_HEIGHT_M / 2)}" '
                     f'size="{_f(r, WALL_HEIGHT_M / 2)}" {common}/>')
    for k, poly in enumerate(static_map.polygons):
        v = np.asarray(poly, float).reshape(-1, 2)
        verts = np.concatenate([np.column_stack([v, np.zeros(len(v))]),
                                np.column_stack([v, np.full(len(v), WALL_HEIGHT_M)])])
        assets.append(f'<mesh name="poly{k}" vertex="{_f(*verts.ravel())}"/>')  # MuJoCo takes the convex hull
        geoms.append(f'<geom name="poly{k}" type="mesh" mesh="poly{k}" {common}/>')
    return assets, geoms


def _robot_body(geom: base.BaseGeometry, friction: float, parking: np.ndarray) -> str:
    """The base: free body (frame at axle height), chassis cylinder, two driven wheels, two casters."""
    wr, r = base.WHEEL_RADIUS_M, geom.radius
    z0, z1 = base.CHASSIS_BOTTOM_M - wr, base.CHASSIS_TOP_M - wr
    ixx = base.ROBOT_MASS_KG * (3 * r * r + (z1 - z0) ** 2) / 12.0  # a solid cylinder's
    izz = base.ROBOT_MASS_KG * r * r / 2.0
    robot = f'group="{ROBOT_GROUP}"'
    # Wheels and casters take their own friction (priority 1): the floor's does not mix in.
    wheel = (f'type="cylinder" size="{_f(wr, base.WHEEL_HALF_WIDTH_M)}" zaxis="0 1 0" mass="{base.WHEEL_MASS_KG}" '
             f'contype="1" conaffinity="1" priority="1" condim="3" friction="{_f(friction, 0.005, 0.0001)}" {robot}')
    caster = (f'type="sphere" size="{base.CASTER_RADIUS_M}" contype="1" conaffinity="1" priority="1" condim="1" '
              f'friction="0 0 0" {robot}')
    cz = -wr + base.CASTER_RADIUS_M
    return f"""
    <body name="robot" pos="{_f(parking[0], parking[1], wr)}">
      <freejoint name="robot"/>
      <inertial pos="0 0 0.02" mass="{base.ROBOT_MASS_KG}" diaginertia="{_f(ixx, ixx, izz)}"/>
      <geom name="chassis" type="cylinder" fromto="0 0 {z0:.9g} 0 0 {z1:.9g}" size="{r:.9g}" mass="0"
            contype="2" conaffinity="2" {robot} rgba="0.2 0.4 0.9 1"/>
      <geom name="caster_front" pos="{_f(geom.caster_x, 0, cz)}" mass="0" {caster}/>
      <geom name="caster_back" pos="{_f(-geom.caster_x, 0, cz)}" mass="0" {caster}/>
      <body name="wheel_left" pos="{_f(0, geom.half_track, 0)}">
        <joint name="wheel_left" type="hinge" axis="0 1 0" armature="0.01" damping="0.01"/>
        <geom name="wheel_left" {wheel}/>
      </body>
      <body name="wheel_right" pos="{_f(0, -geom.half_track, 0)}">
        <joint name="wheel_right" type="hinge" axis="0 1 0" armature="0.01" damping="0.01"/>
        <geom name="wheel_right" {wheel}/>
      </body>
    </body>"""


def build_xml(static_map: StaticMap, geom: base.BaseGeometry, friction: float, parking: np.ndarray,
              radii: np.ndarray, classes: tuple[str, ...], timestep: float) -> EpisodeModel:
    """The episode's MJCF.

    Args:
        static_map: walls, disc props, polygons [m].
        geom: the base's geometry; friction: wheel-ground sliding friction.
        parking: (2,) [m] where the robot waits before it appears.
        radii: (N,) [m] participants' radii; classes: (N,) their classes (capsule heights).
        timestep: [s] physics step.
    """
    assets, statics = _static_geoms(static_map)
    people = []
    for i, (r, c) in enumerate(zip(np.asarray(radii, float), classes)):
        height = HEIGHT_M.get(c, 1.0)
        people.append(f'<body name="participant{i}" mocap="true" pos="0 0 {HIDDEN_Z_M}">'
                      f'<geom name="participant{i}" type="capsule" fromto="0 0 -1 0 0 {height - r:.9g}" '
                      f'size="{max(float(r), 0.01):.9g}" contype="2" conaffinity="0" group="{PARTICIPANT_GROUP}" '
                      f'rgba="0.9 0.5 0.2 1"/></body>')
    kv, tq = base.DRIVE_KV_NMS, base.DRIVE_TORQUE_NM
    xml = f"""<mujoco model="jppd_episode">
  <option timestep="{timestep:.9g}" integrator="implicitfast"/>
  <default><geom contype="0" conaffinity="0"/></default>
  <asset>{''.join(assets)}</asset>
  <worldbody>
    <geom name="floor" type="plane" size="0 0 1" contype="1" conaffinity="1" friction="0 0 0" group="{FLOOR_GROUP}"/>
    {''.join(statics)}
    {_robot_body(geom, friction, parking)}
    {''.join(people)}
  </worldbody>
  <actuator>
    <velocity name="wheel_left" joint="wheel_left" kv="{kv}" forcerange="{_f(-tq, tq)}"/>
    <velocity name="wheel_right" joint="wheel_right" kv="{kv}" forcerange="{_f(-tq, tq)}"/>
  </actuator>
</mujoco>"""
    return EpisodeModel(xml, tuple(f"participant{i}" for i in range(len(radii))), float(friction))
