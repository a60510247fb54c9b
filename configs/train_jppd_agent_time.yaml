# jppd train configs/train_jppd_agent_time.yaml   (resumable: rerun the same command after an interruption)
# The paper's token layout (one token per agent and step) at jppd.pt's training budget in wall-clock
# time (docs/results/jppd.md, "Token layout"): 1,900 steps at about 0.45 s, 16,000 at about 0.05 s.
# Data: jppd data generate --out /tmp/jppd_runs/data_v1 --episodes 2000 --workers 2
data: /tmp/jppd_runs/data_v1
work_dir: /tmp/jppd_runs/train_jppd_agent_time
output: plugins/jppd_joint/checkpoints/jppd_agent_time.pt
model: {attention: bidirectional, layout: agent_time}
steps: 1900
batch: 64
lr: 3.0e-4
warmup: 500
stride: 1
threads: 2
