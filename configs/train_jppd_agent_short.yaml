# jppd train configs/train_jppd_agent_short.yaml   (resumable: rerun the same command after an interruption)
# jppd.pt's model and settings at jppd_agent_time.pt's 1,900 steps: the token-layout comparison at
# equal steps (docs/results/jppd.md, "Token layout").
# Data: jppd data generate --out /tmp/jppd_runs/data_v1 --episodes 2000 --workers 2
data: /tmp/jppd_runs/data_v1
work_dir: /tmp/jppd_runs/train_jppd_agent_short
output: plugins/jppd_joint/checkpoints/jppd_agent_short.pt
model: {attention: bidirectional, layout: agent}
steps: 1900
batch: 64
lr: 3.0e-4
warmup: 500
stride: 1
threads: 2
