# jppd train configs/train_jppd_nostall.yaml   (resumable: rerun the same command after an interruption)
# The corridor-stall experiment (docs/results/jppd.md, "Why jppd stalls in the corridor"): train_jppd.yaml
# with the long deadlock waits left out of the training windows (robot at rest >= 1 s and staying: 25,859 of 332,268 windows).
# Data: jppd data generate --out /tmp/jppd_runs/data_v1 --episodes 2000 --workers 2
data: /tmp/jppd_runs/data_v1
work_dir: /tmp/jppd_runs/train_jppd_nostall
output: /tmp/jppd_runs/train_jppd_nostall/jppd_nostall.pt
model: {attention: bidirectional}
steps: 16000
batch: 64
lr: 3.0e-4
warmup: 500
stride: 1
threads: 1
drop_stalls_after_s: 1.0
