# jppd train configs/distill_jppd.yaml   (resumable: rerun the same command after an interruption)
# Few-step shortcut student of a flow-matching teacher (issue 22 item 1; training/distill.py):
# the teacher's network with a step-size input, learning the teacher's 10-step Euler jumps for the
# samplers of 1, 2 and 4 steps (planner params `sampler: shortcut, steps: S`). The encoder and the
# occupancy head stay the teacher's. About 60 min on one thread of an idle core.
# On the new model: --set 'distill={"teacher": "/tmp/jppd_runs/jppd_v2.pt"}' --data /tmp/jppd_runs/data_v3
data: /tmp/jppd_runs/data_v1
work_dir: /tmp/jppd_runs/distill_jppd
output: /tmp/jppd_runs/jppd_shortcut.pt
distill: {teacher: jppd.pt, levels: [1, 2, 4], teacher_steps: 10, flow_share: 0.2}
steps: 6000
batch: 64
lr: 1.0e-4
warmup: 200
checkpoint_every: 250
log_every: 25
threads: 1
