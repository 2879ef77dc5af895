# @package _global_
# TriFinger Push on a laptop CPU (ours, not the paper's): the small preset at 32x32 (64 tokens),
# K = 5 (three fingertips, the cube, the arena), with the slot-space dynamics head and the reward
# head that recipes/plan.py plans with. 1000 train / 100 eval random-policy episodes x 100 steps;
# 4000 steps at batch 64, the quick experiment's schedule.
#
#   python recipes/train.py experiment=push_cpu        # writes runs/trifinger_push-small-seed0
#   python recipes/plan.py push --run runs/trifinger_push-small-seed0
defaults:
  - override /env: trifinger_push
  - override /model: small
env:
  train_episodes: 1000
  eval_episodes: 100
model:
  image_size: 32
  num_slots: 5
  dynamics: slots
optim:
  batch_size: 64
  max_steps: 4000
  dvae_lr: 1.0e-3
  lr: 5.0e-4
  warmup_steps: 200
  tau_end: 0.1
  tau_steps: 800
  dvae_warmup_steps: 800
  lr_schedule: cosine
  codebook_coef: 0.01
  codebook_steps: 500
validation:
  every: 1000
  batches: 2
  horizons: [1, 3, 5]
checkpoint:
  every: 500
