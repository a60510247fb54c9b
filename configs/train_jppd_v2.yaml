# jppd train configs/train_jppd_v2.yaml   (resumable: rerun the same command after an interruption)
# The learned planner of issue 19: the rollout teacher's data, the ego extras against the copycat
# shortcut (ego_context.py) and ego-velocity dropout.
# Data: jppd data generate --out /tmp/jppd_runs/data_v3 --episodes 250 --workers 2 --seed-base 3000
#   (the teacher of e440385 / 7cda3a6, which play the same corridor episodes; add DAgger rounds with
#   repeated --data, docs/data.md)
# Round 0 without any of the three mechanisms (the copycat baseline, same budget):
#   --set 'model={"attention": "bidirectional", "ego_extras": []}' --set 'loss={"ego_velocity_dropout": 0.0}'
# Ablations of item 4 (reduced budget, say so): --set steps=16000 and one of
#   --set 'model={"attention": "bidirectional", "ego_extras": ["rest", "progress"]}'   (no route)
#   --set 'model={"attention": "bidirectional", "ego_extras": ["route"]}'              (no clocks)
#   --set 'loss={"ego_velocity_dropout": 0.0}'                                   (no dropout)
data: /tmp/jppd_runs/data_v3
work_dir: /tmp/jppd_runs/train_jppd_v2
output: /tmp/jppd_runs/jppd_v2.pt
model: {attention: bidirectional, ego_extras: [route, rest, progress]}
loss: {ego_velocity_dropout: 0.3}
steps: 20000
batch: 64
lr: 3.0e-4
warmup: 500
stride: 1
threads: 1
val_fraction: 0.05  # about 12 episodes: a steadier validation curve than 0.02's 5
