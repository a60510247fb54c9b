# A tiny run for tests only (tests/test_sarl.py): a small network, a few short episodes.
work_dir: /tmp/jppd_runs/sarl_tiny
output: /tmp/jppd_runs/sarl_tiny/sarl_tiny.pt
families: {random_dynamic: 1.0}
time_limit: 2.0
model:
  state: {max_humans: 3, max_static: 2}
  network: {mlp1: [16, 8], mlp2: [8, 8], attention: [8], mlp3: [16]}
il: {episodes: 2, epochs: 2, batch: 16}
rl: {episodes: 3, batch: 16, train_batches: 3, epsilon_decay: 2, target_update: 2, capacity: 200, eval_every: 2, eval_episodes: 1, keep_timeouts: true}
save_every: 1
