# A CBF-filtered JPPD deployment: the blind corner as a delivery robot meets it, with the LiDAR
# Kalman tracker (no ground truth), JPPD planning jointly with the people it sees, and the
# cbf_qp filter as the last stage before the actuators. Run:
#   jppd run scenarios/jppd_cbf_deployment.yaml --episodes 5 --plot --out runs/deploy
# or the explicit receding-horizon loop: python examples/deploy_jppd_cbf.py
name: jppd_cbf_deployment
family: blind_corner
description: >
  Blind-corner corridor (2.5 m wide, hidden side entrance) with JPPD + kalman tracker + cbf_qp:
  the stack a deployment runs, end to end from LiDAR to velocity commands.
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
stack:
  tracker: {type: kalman}
  predictor: {type: constant_velocity}   # unused: JPPD predicts jointly
  planner: {type: jppd, params: {steps: 10, samples: 16}}
  guidance: {type: none}                 # none: the planner's default (jppd: dspg, evaluated in its sampler)
  safety_filter: {type: cbf_qp}
episode:
  control_period: 0.1
  substeps: 10
