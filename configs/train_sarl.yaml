# jppd sarl-train configs/train_sarl.yaml   (resumable: rerun the same command after an interruption)
# SARL (docs/sarl.md): imitation of orca, then TD RL, on episode seeds 1000 and above only.
# The full budget: about 60 min of one CPU core (the pilot's per-episode cost x these counts).
work_dir: /tmp/jppd_runs/sarl
output: plugins/jppd_sarl/checkpoints/sarl.pt
seed: 0
seed_base: 1000
families: {plaza_crossing: 0.3, random_dynamic: 0.25, blind_corner: 0.2, corridor_bottleneck: 0.25}
time_limit: 30.0
il: {episodes: 200, epochs: 30, batch: 100, lr: 0.01}
rl:
  episodes: 1500
  batch: 100
  train_batches: 50
  lr: 0.001
  epsilon_start: 0.5
  epsilon_end: 0.1
  epsilon_decay: 600
  target_update: 50
  capacity: 100000
  eval_every: 100
  eval_episodes: 10
save_every: 25
threads: 1
