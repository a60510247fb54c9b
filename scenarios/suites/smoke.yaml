# CI smoke suite: one family, 2 episodes.
name: smoke
seeds: [0]
episodes: 2
methods: [straight, orca]
reference: orca
families:
  - scenario: ../plaza_crossing.yaml
