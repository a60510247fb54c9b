# jppd train configs/train_blade_planner.yaml   (resumable: rerun the same command after an interruption)
# BLADE-Separate stage (planner): the same data, budget and recipe as configs/train_jppd.yaml; only model.role differs.
data: /tmp/jppd_runs/data_v1
work_dir: /tmp/jppd_runs/train_blade_planner
output: plugins/jppd_joint/checkpoints/blade_planner.pt
model: {attention: bidirectional, role: planner}
steps: 16000
batch: 64
lr: 3.0e-4
warmup: 500
stride: 1
threads: 1
