# @package _global_
# The README's main job (the default): COMPAS learns 2D Shapes on a laptop CPU in about 14
# minutes (2-vCPU AMD EPYC, all included) and is ranked against the copy baseline on 200 held-out episodes (full pool,
# pessimistic ties). The CPU preset model=small at 20x20 (one token per grid cell); warmup and
# temperature annealing sized to the run. Other envs/models: override env=... model=...
defaults:
  - override /env: shapes
  - override /model: small_binding   # small.yaml with binding slot attention (model=small: without)
env:
  train_episodes: 1000
  eval_episodes: 200
optim:
  batch_size: 64
  max_steps: 2800        # 3400 took 16.6 minutes on a 2-vCPU AMD EPYC (11.3 on a Xeon with AMX)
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
  every: 500
  batches: 2
checkpoint:
  every: 500
