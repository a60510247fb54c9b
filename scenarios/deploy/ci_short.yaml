# The two-process CI deployment: 4-5 m along the blind-corner corridor, one person coming the
# other way, the Kalman tracker on LiDAR, ORCA (cheap) and the cbf_qp filter; about 50 cycles.
#   jppd deploy scenarios/deploy/ci_short.yaml                  (in process, lockstep)
#   jppd sim-serve scenarios/deploy/ci_short.yaml & jppd deploy scenarios/deploy/ci_short.yaml --transport ros2
scenario: ../jppd_cbf_deployment.yaml
set:
  - "stack.planner={type: orca}"
  - "robot.start={rect: {min: [0.8, 1.0], max: [1.0, 1.5]}}"
  - "robot.goal={rect: {min: [5.2, 1.0], max: [5.5, 1.5]}}"
  - robot.min_start_goal_distance=4.0
  - episode.time_limit=10
  - participants.populations.0.count=0
  - participants.populations.1.count=0
  - participants.populations.2.count=0
  - participants.populations.3.count=1
plugins: [kalman, cbf]  # SAFETY.md rule 8: only these besides the built-in one
seed: 1000
transport: sim
mode: lockstep
frames: {map: map, odom: odom, base: base_link, scan: base_link}
