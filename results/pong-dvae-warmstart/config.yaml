env:
  name: pong
  data_root: data
  train_episodes: 60
  eval_episodes: 10
  steps: 100
  collect: true
  workers: 1
model:
  preset: paper
  image_size: null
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
  batch_size: 16
  epochs: 150.0
  max_steps: 800
  dvae_lr: 0.001
  lr: 0.0003
  warmup_steps: 40
  tau_start: 1.0
  tau_end: 0.1
  tau_steps: 800
  grad_clip: 1.0
  gumbel_noise: true
  reconstruction_coef: 1.0
  current_tokens_coef: 0.2
  next_tokens_coef: 0.8
  reward_coef: null
  slot_dynamics_coef: 1.0
  codebook_coef: 0.01
  codebook_steps: 500
  dvae_warmup_steps: 800
  lr_schedule: constant
logger:
  backend: csv
  every: 10
  project: torchrl_compas
checkpoint:
  every: 120
validation:
  every: 800
  batches: 2
  final_eval: false
  horizons:
  - 1
  - 5
  - 10
  pool_size: null
  ties: pessimistic
  distance: hungarian
seed: 0
device: auto
precision: fp32
compile: false
threads: 1
resume: false
run_dir: runs/pong_dvae_cb0.01
progress: false
