# Failure mode "non-circular obstacle, footprint mismatch": parked carts and trolleys as boxes,
# many set at an angle, whose corners reach beyond any disc fitted inside them.
name: failure_box_obstacles
family: failure_box_obstacles
description: >
  A 16 m x 6 m loading area. Parked carts and trolleys (0.6-0.8 m x 1.2-1.6 m boxes, four of them
  turned 30-45 degrees) stand in a staggered pattern across the robot's route, 0.85-1.2 m apart,
  while pedestrians and service carts cross between them. A planner that reduces a box to a few
  features or a disc cuts its corners. The moving carts are discs (the simulator's participants
  are all discs): the boxes here are static props.
world:
  size: [16, 6]
  props:
    - {shape: box, min: [3.0, 1.0], max: [4.4, 1.8]}                                    # flatbed cart
    - {shape: polygon, vertices: [[4.2, 3.1], [5.24, 3.7], [4.94, 4.22], [3.9, 3.62]]}   # trolley at 30 deg
    - {shape: box, min: [6.0, 2.0], max: [6.7, 3.3]}                                    # cage trolley
    - {shape: polygon, vertices: [[7.4, 0.9], [8.44, 1.5], [8.14, 2.02], [7.1, 1.42]]}   # trolley at 30 deg
    - {shape: box, min: [8.6, 3.2], max: [10.2, 3.9]}                                   # flatbed cart
    - {shape: polygon, vertices: [[10.2, 1.0], [11.19, 1.99], [10.69, 2.49], [9.7, 1.5]]}  # trolley at 45 deg
    - {shape: box, min: [11.4, 3.6], max: [12.1, 4.9]}                                  # cage trolley
    - {shape: polygon, vertices: [[12.4, 1.9], [13.44, 2.5], [13.14, 3.02], [12.1, 2.42]]}  # trolley at 30 deg
robot:
  kinematics: holonomic
  radius: 0.2
  max_speed: 1.0
  max_accel: 1.5
  start: {rect: {min: [0.6, 2.0], max: [1.4, 4.0]}}
  goal: {rect: {min: [14.6, 2.0], max: [15.4, 4.0]}}
  min_start_goal_distance: 13.0
  keep_clear_radius: 1.5
participants:
  populations:
    - name: crossing
      class: pedestrian
      count: 4
      behaviour: crossing
      start: {min: [3.0, 0.2], max: [13.0, 0.6]}
      goal: {min: [3.0, 5.4], max: [13.0, 5.8]}
      at_goal: new_goal
      inattentive_share: 0.2
    - name: service_carts
      class: cart
      count: 2
      behaviour: yielding
      speed: [0.4, 0.8]
      start: {min: [13.5, 4.9], max: [15.5, 5.7]}
      goal: {min: [0.5, 0.3], max: [2.5, 1.1]}
      at_goal: new_goal
sensors:
  lidar: {beams: 450, range_min: 0.03, range_max: 12.0, noise_std: 0.01}
episode:
  control_period: 0.1
  substeps: 10
