# Failure mode "sudden participant reversal within 0.3 s": pushed trolleys shuttle back and forth
# across the robot's route and turn round instantly at the ends of their beat.
name: failure_sudden_reversal
family: failure_sudden_reversal
description: >
  A 16 m x 6 m hall. Five scripted, non-reactive obstacles (pushed trolleys, 0.25-0.4 m, 0.5-1.0
  m/s) move in straight lines inside a 6 m x 2 m zone on the robot's route. Their motion is
  folded into the zone by mirror reflection (jppd_core/sim/scripted.py), so at the zone's edges,
  in open floor, the velocity component across the edge flips within one physics substep
  (0.01 s): an obstacle heading within about 23 degrees of an axis reverses (turns by more than
  134 degrees) well inside 0.3 s, either 0.6-0.75 m beside the route (heading across it) or at
  the zone's ends straight back toward the approaching robot (heading along it). A
  constant-velocity forecast carries it on while it comes straight back.
world:
  size: [16, 6]
robot:
  kinematics: holonomic
  radius: 0.2
  max_speed: 1.0
  max_accel: 1.5
  start: {rect: {min: [0.8, 2.5], max: [1.6, 3.5]}}
  goal: {rect: {min: [14.4, 2.5], max: [15.2, 3.5]}}
  min_start_goal_distance: 12.0
  keep_clear_radius: 1.5
participants:
  scripted:
    count: 5
    patterns: [linear]
    speed: [0.5, 1.0]
    radius: [0.25, 0.4]
    region: {min: [5.0, 2.0], max: [11.0, 4.0]}
sensors:
  lidar: {beams: 450, range_min: 0.03, range_max: 12.0, noise_std: 0.01}
episode:
  control_period: 0.1
  substeps: 10
