env:
  name: shapes
  data_root: data
  train_episodes: 1000
  eval_episodes: 200
  steps: 100
  collect: true
  workers: 2
  data_seed: 0
  overwrite: false
model:
  preset: cswm_soft
  image_size: 20
  num_slots: null
  slot_init: gaussian
  dynamics: tokens
  position_std: null
  memory_norm: null
  input_mask: null
  encoder: null
  embedding_dim: null
  hidden_dim: null
  sigma: 0.5
  hinge: 1.0
optim:
  batch_size: 1024
  epochs: 100.0
  max_steps: 600
  dvae_lr: 0.001
  lr: 0.0005
  warmup_steps: 0
  tau_start: 1.0
  tau_end: 0.1
  tau_steps: 800
  grad_clip: null
  gumbel_noise: true
  reconstruction_coef: 1.0
  current_tokens_coef: 0.2
  next_tokens_coef: 0.8
  reward_coef: null
  slot_dynamics_coef: 1.0
  codebook_coef: 0.01
  changed_tokens_weight: 1.0
  codebook_steps: 500
  dvae_warmup_steps: 0
  lr_schedule: constant
logger:
  backend: csv
  every: 10
  project: torchrl_compas
checkpoint:
  every: 500
validation:
  every: 300
  batches: 2
  final_eval: true
  horizons:
  - 1
  - 5
  - 10
  pool_size: null
  ties: pessimistic
  distance: hungarian
  curve_horizons:
  - 5
  - 10
seed: 0
device: auto
precision: fp32
compile: false
threads: 1
resume: false
overwrite: false
run_dir: runs/cswm_soft
progress: false
