# Aggregate suite of the paper's tables (issue 6): random_dynamic at 2, 8 and 16 scripted obstacles.
# Committed protocol 1 seed x 30 episodes per family; `--protocol full` runs 5 x 200.
# Made by benchmarks/paper_tables.py (aggregate and ablation tables).
name: aggregate_paper
description: Scripted random_dynamic obstacles, count swept over 2, 8, 16 (paper tables, issue 6).
seeds: [0]
episodes: 30
methods: [dwa, vo, orca, mpc_cv, sicnav, blade_separate, jppd_uni, jppd_noguide, jppd_fixedrep, jppd_ddpm, jppd]
reference: blade_separate
families:
  - scenario: ../random_dynamic.yaml
    sweep: {key: participants.scripted.count, values: [2, 8, 16]}
