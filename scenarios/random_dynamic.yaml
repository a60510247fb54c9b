# A 12 m x 12 m arena with scripted, non-reactive obstacles drawn from 11 motion patterns.
# Sweep the obstacle count with --set participants.scripted.count=N (e.g. 2, 4, 8, 12, 16).
name: random_dynamic
family: random_dynamic
description: >
  Scripted obstacles (radius 0.15-0.45 m, 0.1-0.6 m/s) move with linear, curved, circular,
  accelerating, decelerating, zigzag, sinusoidal, spiral, random-walk, stop-and-go and group
  motions. They do not react to the robot.
world:
  size: [12, 12]
robot:
  kinematics: holonomic
  radius: 0.2
  max_speed: 1.0
  max_accel: 1.5
  start: {rect: {min: [0.8, 0.8], max: [2.5, 2.5]}}
  goal: {rect: {min: [9.5, 9.5], max: [11.2, 11.2]}}
  min_start_goal_distance: 9.0
  keep_clear_radius: 1.0
participants:
  scripted:
    count: 8
    speed: [0.1, 0.6]
    radius: [0.15, 0.45]
    region: {min: [0.5, 0.5], max: [11.5, 11.5]}
sensors:
  lidar: {beams: 450, range_min: 0.03, range_max: 12.0, noise_std: 0.01}
episode:
  control_period: 0.1
  substeps: 10
