# jppd train configs/train_jppd_v3_r1.yaml   (resumable: rerun the same command after an interruption)
# DAgger round 1 of issue 19 (docs/data.md "DAgger"): round 0 (train_jppd_v2.yaml on data_v3) fine-tuned
# on the base campaign, less the teacher's episodes that stood to the time cap, and on the teacher's
# labels of the states round 0 visited in the corridor and gap families, drawn four times as often
# per window as the base windows (they are a tenth of them).
# Labels: jppd data dagger --checkpoint /tmp/jppd_runs/v3_r0.pt --out /tmp/jppd_runs/dagger_v3_r1
#   --episodes 100 --workers 2 --seed-base 10000 --noise 0.2 --label-every 5 --round 1
#   --families corridor_bottleneck,gap_corridor   (stopped early; the manifest says how many)
data: [/tmp/jppd_runs/data_v3, /tmp/jppd_runs/dagger_v3_r1]
data_weights: [1.0, 4.0]
drop_outcomes: [timeout]
init_from: /tmp/jppd_runs/v3_r0.pt
work_dir: /tmp/jppd_runs/train_v3_r1
output: /tmp/jppd_runs/v3_r1.pt
model: {attention: bidirectional, ego_extras: [route, rest, progress]}
loss: {ego_velocity_dropout: 0.3}
steps: 6000
batch: 64
lr: 1.0e-4
warmup: 200
stride: 1
threads: 2
val_fraction: 0.05
