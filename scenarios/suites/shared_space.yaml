# Shared-space suite: the three human-populated families (EVALUATION.md "Scenario families").
# Default protocol is quick (1 seed x 50 episodes per family); `--protocol full` runs 5 x 200.
name: shared_space
description: Corridor bottleneck, blind corner and plaza crossing with reactive participants.
seeds: [0]
episodes: 50
methods: [straight, orca, dwa, vo, mpc_cv, sicnav]
reference: orca
families:
  - scenario: ../corridor_bottleneck.yaml
  - scenario: ../blind_corner.yaml
  - scenario: ../plaza_crossing.yaml
