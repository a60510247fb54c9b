# Tuning suite: the three shared-space families on tuning seeds only. Suite seed 10 plays episode
# seeds 2000 and up; `tuning: true` refuses any suite seed below 5 (episode seeds 0-999 are the
# evaluation seeds, EVALUATION.md). No default methods: give variants, e.g.
#   jppd bench scenarios/suites/tuning.yaml --episodes 10 --reference default \
#       --variant default='{"planner": "jppd"}' --variant w0='{"planner": "jppd", "params": {"w_consistency": 0.0}}'
# benchmarks/planner_variants.py and benchmarks/tune_planner.py run their variants on it.
name: tuning
description: Corridor bottleneck, blind corner and plaza crossing on tuning seeds (episode seeds >= 1000).
tuning: true
seeds: [10]
episodes: 10
families:
  - scenario: ../corridor_bottleneck.yaml
  - scenario: ../blind_corner.yaml
  - scenario: ../plaza_crossing.yaml
