# The realtime deployment of the product's planner: ci_short.yaml's episode (4-5 m along the
# blind-corner corridor, one person coming the other way, kalman on LiDAR, cbf_qp) with the
# scenario's own JPPD planner (the shipped checkpoint) instead of ORCA, in real time, so the
# deadlines meet the real planner (tests/test_deploy_dds.py's slow test; docs/deploy.md).
#   jppd deploy scenarios/deploy/ci_short_jppd.yaml                      (in process)
#   jppd sim-serve scenarios/deploy/ci_short_jppd.yaml & jppd deploy scenarios/deploy/ci_short_jppd.yaml --transport ros2
scenario: ../jppd_cbf_deployment.yaml
set:
  - "robot.start={rect: {min: [0.8, 1.0], max: [1.0, 1.5]}}"
  - "robot.goal={rect: {min: [5.2, 1.0], max: [5.5, 1.5]}}"
  - robot.min_start_goal_distance=4.0
  - episode.time_limit=10
  - participants.populations.0.count=0
  - participants.populations.1.count=0
  - participants.populations.2.count=0
  - participants.populations.3.count=1
plugins: [kalman, cbf, joint]  # SAFETY.md rule 8: only these besides the built-in one
seed: 1000
transport: sim
mode: realtime
frames: {map: map, odom: odom, base: base_link, scan: base_link}
