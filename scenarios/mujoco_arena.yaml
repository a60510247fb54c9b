# The paper's 3D validation protocol on MuJoCo physics (issue 24 item 2, docs/simulator3d.md):
# a 12 m x 12 m indoor arena, obstacle radii 0.15-0.45 m, speeds 0.1-0.6 m/s, the robot a
# differential-drive base whose wheels grip the floor with friction drawn per episode in [0.4, 1.0].
name: mujoco_arena
family: mujoco_arena
description: >
  A 12 m x 12 m arena played by the MuJoCo engine: four static pillars, four scripted obstacles
  (random_dynamic's patterns) and six reactive walkers (ORCA and social force), all of radius
  0.15-0.45 m at 0.1-0.6 m/s. The robot crosses the arena diagonally on two driven wheels; LiDAR by
  MuJoCo ray casting, collisions by MuJoCo contacts.
world:
  size: [12, 12]
  engine: mujoco
  mujoco: {wheel_friction: [0.4, 1.0], lidar_height: 0.3, timestep: 0.002}
  props:
    - {shape: disc, center: [4.0, 4.5], radius: 0.3}
    - {shape: disc, center: [7.5, 4.0], radius: 0.45}
    - {shape: disc, center: [4.5, 7.5], radius: 0.15}
    - {shape: disc, center: [8.0, 8.0], radius: 0.25}
robot:
  kinematics: unicycle
  radius: 0.2
  max_speed: 1.0
  max_accel: 1.5
  max_yaw_rate: 1.5
  start: {rect: {min: [0.8, 0.8], max: [2.5, 2.5]}}
  goal: {rect: {min: [9.5, 9.5], max: [11.2, 11.2]}}
  min_start_goal_distance: 9.0
  keep_clear_radius: 1.0
participants:
  populations:
    - name: crossing_walkers
      class: pedestrian
      count: 4
      speed: [0.1, 0.6]
      radius: [0.15, 0.45]
      behaviour: crossing
      motion_model: mixed
      start: {min: [1.0, 8.5], max: [4.0, 11.0]}
      goal: {min: [8.0, 1.0], max: [11.0, 3.5]}
      at_goal: new_goal
    - name: wanderers
      class: pedestrian
      count: 2
      speed: [0.1, 0.6]
      radius: [0.15, 0.45]
      behaviour: stop_go
      motion_model: orca
      start: {min: [5.0, 5.0], max: [7.0, 7.0]}
      goal: {min: [2.0, 2.0], max: [10.0, 10.0]}
      at_goal: new_goal
  scripted:
    count: 4
    speed: [0.1, 0.6]
    radius: [0.15, 0.45]
    region: {min: [0.5, 0.5], max: [11.5, 11.5]}
sensors:
  lidar: {beams: 450, range_min: 0.03, range_max: 12.0, noise_std: 0.01}
episode:
  control_period: 0.1
  substeps: 10
