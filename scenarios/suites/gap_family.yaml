# Randomized-geometry family: a new gap corridor per episode seed (scenarios/gap_corridor.yaml,
# jppd_core/layouts.py), run paired like shared_space.yaml: every method plays the same layouts,
# the same participants and the same twin. Report it beside the shared-space suite.
# Default protocol is quick (1 seed x 50 episodes); `--protocol full` runs 5 x 200.
name: gap_family
description: Gap corridors with geometry drawn per episode from its seed (1-3 narrowings, gaps >= 0.8 m).
seeds: [0]
episodes: 50
methods: [straight, orca, dwa, vo, mpc_cv, sicnav]
reference: orca
families:
  - scenario: ../gap_corridor.yaml
