# Failure mode "narrow passage, two-way flow, no feasible gap": a 0.9 m, 5 m long passage that
# the robot (0.4 m across) and an oncoming walker (0.4-0.6 m) cannot pass in at once.
name: failure_narrow_two_way
family: failure_narrow_two_way
description: >
  A 20 m x 2.4 m corridor whose middle 5 m (x 8 - 13) is narrowed by racking on both sides to a
  0.9 m passage. Walkers come the other way through the passage at staggered times, a few
  ignoring the robot, and one walks the robot's way ahead of it. Two cannot pass inside the
  passage: someone must wait outside it, or both stop (deadlock) or touch.
world:
  size: [20, 2.4]
  props:
    - {shape: box, min: [8.0, 0.0], max: [13.0, 0.75]}    # racking, south side
    - {shape: box, min: [8.0, 1.65], max: [13.0, 2.4]}   # racking, north side
robot:
  kinematics: holonomic
  radius: 0.2
  max_speed: 1.0
  max_accel: 1.5
  start: {rect: {min: [0.6, 0.6], max: [1.2, 1.8]}}
  goal: {rect: {min: [18.8, 0.6], max: [19.4, 1.8]}}
  min_start_goal_distance: 17.0
  keep_clear_radius: 2.0
participants:
  populations:
    - name: oncoming
      class: pedestrian
      count: 6
      behaviour: corridor_following
      start: {min: [14.5, 0.5], max: [19.5, 1.9]}
      waypoints: [[13.5, 1.2], [7.5, 1.2]]
      goal: {min: [0.4, 0.5], max: [1.0, 1.9]}
      spawn_time: [0.0, 20.0]
      at_goal: leave
      inattentive_share: 0.2
    - name: same_way
      class: pedestrian
      count: 1
      behaviour: corridor_following
      speed: [0.5, 0.9]
      start: {min: [3.0, 0.5], max: [6.0, 1.9]}
      waypoints: [[7.5, 1.2], [13.5, 1.2]]
      goal: {min: [19.0, 0.5], max: [19.6, 1.9]}
      at_goal: leave
sensors:
  lidar: {beams: 450, range_min: 0.03, range_max: 12.0, noise_std: 0.01}
episode:
  control_period: 0.1
  substeps: 10
