# The believed pose drifts at 2 cm/s and 0.5 deg/s for 5 s (slow: below the jump watchdog).
# The blind_corner family (scenarios/blind_corner.yaml, copied) with a `faults` section;
# benchmarks/safety_campaign.py applies this section to every shared-space family.
name: faults_localization_drift
family: blind_corner
description: >
  A 2.5 m wide corridor with a 2 m side entrance whose walls hide it until the robot is close.
  Pedestrians and micromobility users come out of the side entrance and turn either way; others
  walk the main corridor. They cannot see round the corner either.
world:
  size: [14, 10]
  boundary_walls: false
  walls:
    - [[0, 0], [14, 0]]
    - [[0, 0], [0, 2.5]]
    - [[14, 0], [14, 2.5]]
    - [[0, 2.5], [6, 2.5]]
    - [[8, 2.5], [14, 2.5]]
    - [[6, 2.5], [6, 10]]
    - [[8, 2.5], [8, 10]]
    - [[6, 10], [8, 10]]
robot:
  kinematics: holonomic
  radius: 0.2
  max_speed: 1.0
  max_accel: 1.5
  start: {rect: {min: [0.8, 0.7], max: [1.5, 1.8]}}
  goal: {rect: {min: [12.5, 0.7], max: [13.2, 1.8]}}
  min_start_goal_distance: 11.0
  keep_clear_radius: 2.0
participants:
  populations:
    - name: from_side_west
      class: pedestrian
      count: 4
      behaviour: crossing
      start: {min: [6.4, 3.5], max: [7.6, 8.0]}
      waypoints: [[7.0, 1.3]]
      goal: {min: [0.3, 0.5], max: [1.0, 2.0]}
      spawn_time: [0.0, 6.0]
      at_goal: leave
      inattentive_share: 0.2
    - name: from_side_east
      class: pedestrian
      count: 3
      behaviour: crossing
      start: {min: [6.4, 3.5], max: [7.6, 8.0]}
      waypoints: [[7.0, 1.3]]
      goal: {min: [13.0, 0.5], max: [13.7, 2.0]}
      spawn_time: [0.0, 6.0]
      at_goal: leave
      inattentive_share: 0.2
    - name: micromobility
      class: wheelchair
      count: 1
      behaviour: crossing
      start: {min: [6.5, 7.0], max: [7.5, 9.5]}
      waypoints: [[7.0, 1.2]]
      goal: {min: [0.3, 0.6], max: [1.0, 1.9]}
      spawn_time: [2.0, 7.0]
      at_goal: leave
    - name: into_side
      class: pedestrian
      count: 2
      behaviour: crossing
      start: {min: [9.0, 0.5], max: [11.0, 2.0]}
      waypoints: [[7.0, 1.3]]
      goal: {min: [6.5, 8.5], max: [7.5, 9.6]}
      spawn_time: [0.0, 6.0]
      at_goal: leave
sensors:
  lidar: {beams: 450, range_min: 0.03, range_max: 12.0, noise_std: 0.01}
episode:
  control_period: 0.1
  substeps: 10
faults:
  - {kind: localization_drift, rate: 0.02, yaw_rate_deg: 0.5, at: [1.0, 5.0], duration: 5.0}
