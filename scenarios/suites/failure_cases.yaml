# Failure-case suite (issue 24 item 3; the paper's supplementary "Failure Case Analysis"): one
# family per failure mode, 100 evaluation episodes each (episode seeds 0-99), the shared-space
# table's methods (benchmarks/paper_tables.py RUNS["shared"]). Classify the failures with
# `python benchmarks/failure_cases.py OUT_DIR` (docs/results/failure_cases.md).
name: failure_cases
description: Dense scene beyond n_max, extreme LiDAR occlusion, sudden reversal, narrow two-way passage, box obstacles.
seeds: [0]
episodes: 100
methods: [orca, mpc_cv, blade_separate, blade_separate+cbf_qp, jppd_uni, jppd_fixedrep, jppd, jppd+cbf_qp]
reference: blade_separate
families:
  - scenario: ../failure/dense_crowd.yaml
    name: dense_crowd
  - scenario: ../failure/lidar_occlusion.yaml
    name: lidar_occlusion
  - scenario: ../failure/sudden_reversal.yaml
    name: sudden_reversal
  - scenario: ../failure/narrow_two_way.yaml
    name: narrow_two_way
  - scenario: ../failure/box_obstacles.yaml
    name: box_obstacles
