# Aggregate suite: random_dynamic with the obstacle count swept (one family per count).
# Default protocol is quick (1 seed x 50 episodes per family); `--protocol full` runs 5 x 200.
name: aggregate
description: Scripted random_dynamic obstacles, count swept over 2, 4, 8, 12, 16.
seeds: [0]
episodes: 50
methods: [straight, orca, dwa, vo, mpc_cv, sicnav]
reference: orca
families:
  - scenario: ../random_dynamic.yaml
    sweep: {key: participants.scripted.count, values: [2, 4, 8, 12, 16]}
