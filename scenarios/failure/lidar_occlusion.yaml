# Failure mode "extreme LiDAR occlusion": people step out of cross aisles between tall shelving
# that hides them until they are about a metre from the robot's lane.
name: failure_lidar_occlusion
family: failure_lidar_occlusion
description: >
  An 18 m x 9 m warehouse. The robot drives a 2.2 m lane between two rows of 2 m deep shelving
  (boxes, which block the LiDAR and the detections) broken by three 1.2 m cross aisles. Walkers in
  the walkways behind the shelving cross the lane through the cross aisles, out of sight until
  they reach the aisle's mouth; half of them ignore the robot.
world:
  size: [18, 9]
  props:
    # north shelving (y 5.6 - 7.6), cross aisles at x 4.8-6.0, 8.8-10.0, 12.8-14.0
    - {shape: box, min: [1.6, 5.6], max: [4.8, 7.6]}
    - {shape: box, min: [6.0, 5.6], max: [8.8, 7.6]}
    - {shape: box, min: [10.0, 5.6], max: [12.8, 7.6]}
    - {shape: box, min: [14.0, 5.6], max: [16.4, 7.6]}
    # south shelving (y 1.4 - 3.4), the same cross aisles
    - {shape: box, min: [1.6, 1.4], max: [4.8, 3.4]}
    - {shape: box, min: [6.0, 1.4], max: [8.8, 3.4]}
    - {shape: box, min: [10.0, 1.4], max: [12.8, 3.4]}
    - {shape: box, min: [14.0, 1.4], max: [16.4, 3.4]}
robot:
  kinematics: holonomic
  radius: 0.2
  max_speed: 1.0
  max_accel: 1.5
  start: {rect: {min: [0.6, 4.0], max: [1.2, 5.0]}}
  goal: {rect: {min: [16.8, 4.0], max: [17.4, 5.0]}}
  min_start_goal_distance: 15.0
  keep_clear_radius: 1.5
participants:
  populations:
    - &southbound
      name: southbound_aisle_1
      class: pedestrian
      count: 4
      behaviour: crossing
      start: {min: [3.0, 7.9], max: [7.8, 8.7]}
      waypoints: [[5.4, 7.9], [5.4, 1.1]]
      goal: {min: [3.0, 0.3], max: [7.8, 1.1]}
      spawn_time: [0.0, 16.0]
      at_goal: leave
      inattentive_share: 0.5
      speed: [0.8, 1.5]
    - <<: *southbound
      name: southbound_aisle_2
      start: {min: [7.0, 7.9], max: [11.8, 8.7]}
      waypoints: [[9.4, 7.9], [9.4, 1.1]]
      goal: {min: [7.0, 0.3], max: [11.8, 1.1]}
    - <<: *southbound
      name: southbound_aisle_3
      start: {min: [11.0, 7.9], max: [15.8, 8.7]}
      waypoints: [[13.4, 7.9], [13.4, 1.1]]
      goal: {min: [11.0, 0.3], max: [15.8, 1.1]}
    - <<: *southbound
      name: northbound_aisle_1
      start: {min: [3.0, 0.3], max: [7.8, 1.1]}
      waypoints: [[5.4, 1.1], [5.4, 7.9]]
      goal: {min: [3.0, 7.9], max: [7.8, 8.7]}
    - <<: *southbound
      name: northbound_aisle_2
      start: {min: [7.0, 0.3], max: [11.8, 1.1]}
      waypoints: [[9.4, 1.1], [9.4, 7.9]]
      goal: {min: [7.0, 7.9], max: [11.8, 8.7]}
    - <<: *southbound
      name: northbound_aisle_3
      start: {min: [11.0, 0.3], max: [15.8, 1.1]}
      waypoints: [[13.4, 1.1], [13.4, 7.9]]
      goal: {min: [11.0, 7.9], max: [15.8, 8.7]}
sensors:
  lidar: {beams: 450, range_min: 0.03, range_max: 12.0, noise_std: 0.01}
episode:
  control_period: 0.1
  substeps: 10
