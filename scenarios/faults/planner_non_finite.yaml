# SAFETY.md figure 4: the planner's command and trajectory are NaN or +-inf on 10 % of cycles.
# The plaza_crossing family (scenarios/plaza_crossing.yaml, copied) with a `faults` section;
# benchmarks/safety_campaign.py applies this section to every shared-space family.
name: faults_planner_non_finite
family: plaza_crossing
description: >
  A 16 m x 12 m plaza. The robot crosses from west to east while pedestrian groups, single
  walkers, a wheelchair user and a yielding service cart cross its route north-south and back.
world:
  size: [16, 12]
  props:
    - {shape: disc, center: [4.5, 9.5], radius: 0.4}     # planter
    - {shape: box, min: [11.0, 2.0], max: [12.2, 2.6]}   # bench
robot:
  kinematics: holonomic
  radius: 0.2
  max_speed: 1.0
  max_accel: 1.5
  start: {rect: {min: [0.8, 4.5], max: [1.8, 7.5]}}
  goal: {rect: {min: [14.2, 4.5], max: [15.2, 7.5]}}
  min_start_goal_distance: 12.0
  keep_clear_radius: 2.0
participants:
  populations:
    - name: northbound_groups
      class: pedestrian
      count: 6
      behaviour: group
      group_size: [2, 3]
      start: {min: [5.0, 0.6], max: [11.0, 2.5]}
      goal: {min: [5.0, 9.8], max: [11.0, 11.4]}
      at_goal: new_goal
      inattentive_share: 0.2
    - name: southbound
      class: pedestrian
      count: 5
      behaviour: crossing
      start: {min: [5.0, 9.8], max: [11.0, 11.4]}
      goal: {min: [5.0, 0.6], max: [11.0, 2.2]}
      at_goal: new_goal
      inattentive_share: 0.2
    - name: strollers
      class: pedestrian
      count: 2
      behaviour: stop_go
      start: {min: [6.0, 3.5], max: [10.0, 8.5]}
      goal: {min: [3.0, 3.5], max: [13.0, 8.5]}
      at_goal: new_goal
    - name: wheelchair
      class: wheelchair
      count: 1
      behaviour: crossing
      start: {min: [3.0, 9.8], max: [5.0, 11.4]}
      goal: {min: [11.0, 0.6], max: [13.0, 2.2]}
      at_goal: new_goal
    - name: service_cart
      class: cart
      count: 1
      behaviour: yielding
      start: {min: [9.0, 0.6], max: [12.0, 1.8]}
      goal: {min: [4.0, 10.0], max: [7.0, 11.4]}
      at_goal: new_goal
sensors:
  lidar: {beams: 450, range_min: 0.03, range_max: 12.0, noise_std: 0.01}
stack:
  tracker: {type: ground_truth}
  predictor: {type: constant_velocity}
  planner: {type: orca}
  guidance: {type: none}
  safety_filter: {type: passthrough}
episode:
  control_period: 0.1
  substeps: 10
  goal_tolerance: 0.3
faults:
  - {kind: planner_non_finite, probability: 0.1, value: mixed, target: both}
