# A short deployment for CI and the two-process test: the blind-corner deployment scene, the LiDAR
# Kalman tracker, the cheap ORCA planner and the cbf_qp filter, two people, 20 s at most.
#   jppd deploy scenarios/deploy/ci_corridor.yaml --mode lockstep
scenario: ../jppd_cbf_deployment.yaml
set:
  - "stack.planner={type: orca}"
  - episode.time_limit=20
  - participants.populations.0.count=1
  - participants.populations.1.count=1
  - participants.populations.2.count=0
  - participants.populations.3.count=0
plugins: [kalman, cbf]  # SAFETY.md rule 8: only these besides the built-in one
seed: 1000
transport: sim
mode: lockstep
topics:
  scan: {name: /scan, type: sensor_msgs/msg/LaserScan}
  odom: {name: /odom, type: nav_msgs/msg/Odometry}
  goal: {name: /goal_pose, type: geometry_msgs/msg/PoseStamped}
  cmd_vel: {name: /cmd_vel, type: geometry_msgs/msg/Twist}
frames: {map: map, odom: odom, base: base_link, scan: base_link}
