# Failure mode "N > n_max" (paper, supplementary Failure Case Analysis): more relevant participants
# than the model's slots. JPPD keeps n_max = 12 slots (smallest clearance first), mpc_cv 6, sicnav 4.
name: failure_dense_crowd
family: failure_dense_crowd
description: >
  A 14 m x 10 m concourse. The robot crosses west to east through two dense pedestrian flows
  crossing its route north and south (20 each, shuttling between the concourse's edges) and a
  counterflow of 14 walking against it, so that usually more than 12 participants are within
  the detection range and in line of sight at once: the slots fill and the rest are dropped. 40 % of them ignore the robot.
world:
  size: [14, 10]
robot:
  kinematics: holonomic
  radius: 0.2
  max_speed: 1.0
  max_accel: 1.5
  start: {rect: {min: [0.8, 4.0], max: [1.6, 6.0]}}
  goal: {rect: {min: [12.4, 4.0], max: [13.2, 6.0]}}
  min_start_goal_distance: 11.0
  keep_clear_radius: 1.5
participants:
  populations:
    - name: northbound
      class: pedestrian
      count: 20
      behaviour: crossing
      start: {min: [3.0, 0.4], max: [11.0, 2.2]}
      goal: {min: [3.0, 7.8], max: [11.0, 9.6]}
      at_goal: new_goal
      inattentive_share: 0.4
    - name: southbound
      class: pedestrian
      count: 20
      behaviour: crossing
      start: {min: [3.0, 7.8], max: [11.0, 9.6]}
      goal: {min: [3.0, 0.4], max: [11.0, 2.2]}
      at_goal: new_goal
      inattentive_share: 0.4
    - name: counterflow
      class: pedestrian
      count: 14
      behaviour: crossing
      start: {min: [8.0, 3.0], max: [13.6, 7.0]}
      goal: {min: [0.4, 3.0], max: [3.0, 7.0]}
      at_goal: new_goal
      inattentive_share: 0.4
sensors:
  lidar: {beams: 450, range_min: 0.03, range_max: 12.0, noise_std: 0.01}
  detection_range: 12.0
episode:
  control_period: 0.1
  substeps: 10
