# jppd sarl-train configs/train_sarl_pilot.yaml   (a short pilot: do the curves move?)
# The shipped plugins/jppd_sarl/checkpoints/sarl_pilot.pt came from this file (docs/sarl.md).
work_dir: /tmp/jppd_runs/sarl_pilot
output: /tmp/jppd_runs/sarl_pilot/sarl_pilot.pt
seed: 0
seed_base: 1000
families: {plaza_crossing: 0.3, random_dynamic: 0.25, blind_corner: 0.2, corridor_bottleneck: 0.25}
time_limit: 30.0
il: {episodes: 24, epochs: 8, batch: 100, lr: 0.01}
rl:
  episodes: 100
  batch: 100
  train_batches: 50
  lr: 0.001
  epsilon_start: 0.5
  epsilon_end: 0.1
  epsilon_decay: 50
  target_update: 25
  capacity: 100000
  eval_every: 50
  eval_episodes: 5
save_every: 10
threads: 1
