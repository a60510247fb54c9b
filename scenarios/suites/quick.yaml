# Quick protocol over both suites: 1 seed x 50 episodes per family (shared_space + aggregate).
name: quick
description: shared_space and aggregate families at 1 seed x 50 episodes each.
seeds: [0]
episodes: 50
methods: [straight, orca, dwa, vo, mpc_cv, sicnav]
reference: orca
families:
  - {scenario: ../corridor_bottleneck.yaml, group: shared_space}
  - {scenario: ../blind_corner.yaml, group: shared_space}
  - {scenario: ../plaza_crossing.yaml, group: shared_space}
  - scenario: ../random_dynamic.yaml
    sweep: {key: participants.scripted.count, values: [2, 4, 8, 12, 16]}
    group: aggregate
