# jppd train configs/distill_jppd.yaml   (resumable: rerun the same command after an interruption)
# Few-step shortcut student of a flow-matching teacher (issue 22 item 1; training/distill.py):
# the teacher's network with a step-size input, learning the teacher's 10-step Euler jumps for the
# samplers of 1, 2 and 4 steps (planner params `sampler: shortcut, steps: S`). The encoder and the
# occupancy head stay the teacher's. The pilot (400 steps from jppd.pt on 20 episodes) ran at
# 1.0-1.8 s/step on one thread of the shared VM (load 7-11): 4,000 steps are about 60 min there.
# On the new model:
#   jppd train configs/distill_jppd.yaml --data /tmp/jppd_runs/data_v3 \
#     --set 'distill={"teacher": "/tmp/jppd_runs/jppd_v2.pt"}' \
#     --set work_dir=/tmp/jppd_runs/distill_jppd_v2 --set output=/tmp/jppd_runs/jppd_v2_shortcut.pt
data: /tmp/jppd_runs/data_v1
work_dir: /tmp/jppd_runs/distill_jppd
output: /tmp/jppd_runs/jppd_shortcut.pt
distill: {teacher: jppd.pt, levels: [1, 2, 4], teacher_steps: 10, flow_share: 0.2}
steps: 4000
batch: 64
lr: 3.0e-4
warmup: 200
checkpoint_every: 250
log_every: 25
threads: 1
