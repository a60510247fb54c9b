# SAFETY.md figure 8: the localization jumps by 0.5 m / 30 deg at a random time and stays jumped.
# The corridor_bottleneck family (scenarios/corridor_bottleneck.yaml, copied) with a `faults` section;
# benchmarks/safety_campaign.py applies this section to every shared-space family.
name: faults_localization_jump
family: corridor_bottleneck
description: >
  A 20 m long, 1.8 m wide service corridor. A parked trolley and a bin narrow it to about 1 m.
  Pedestrians and a service cart come the other way; a slower walker goes the robot's way.
world:
  size: [20, 1.8]
  props:
    - {shape: box, min: [7.0, 0.0], max: [8.4, 0.75]}    # parked trolley
    - {shape: disc, center: [13.0, 1.5], radius: 0.28}   # bin
robot:
  kinematics: holonomic
  radius: 0.2
  max_speed: 1.0
  max_accel: 1.5
  start: {rect: {min: [0.6, 0.5], max: [1.2, 1.3]}}
  goal: {rect: {min: [18.8, 0.5], max: [19.4, 1.3]}}
  min_start_goal_distance: 16.0
  keep_clear_radius: 2.5
participants:
  populations:
    - name: oncoming
      class: pedestrian
      count: 4
      behaviour: corridor_following
      start: {min: [10.0, 0.4], max: [19.4, 1.4]}
      goal: {min: [0.4, 0.4], max: [1.0, 1.4]}
      spawn_time: [0.0, 12.0]
      at_goal: leave
      inattentive_share: 0.15
    - name: same_way
      class: pedestrian
      count: 1
      behaviour: stop_go
      speed: [0.4, 0.8]
      start: {min: [3.5, 0.4], max: [6.0, 1.4]}
      goal: {min: [19.0, 0.4], max: [19.6, 1.4]}
      at_goal: leave
    - name: service_cart
      class: cart
      count: 1
      behaviour: yielding
      start: {min: [15.0, 0.6], max: [19.0, 1.2]}
      goal: {min: [0.4, 0.6], max: [1.0, 1.2]}
      spawn_time: [0.0, 8.0]
      at_goal: leave
sensors:
  lidar: {beams: 450, range_min: 0.03, range_max: 12.0, noise_std: 0.01}
episode:
  control_period: 0.1
  substeps: 10
faults:
  - {kind: localization_jump, offset: 0.5, yaw_deg: 30.0, at: [1.0, 7.0]}
