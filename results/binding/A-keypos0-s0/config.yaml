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
  action_repeat: 1
  policy: random
model:
  preset: small
  image_size: null
  num_slots: null
  slot_init: gaussian
  dynamics: tokens
  position_std: null
  memory_norm: null
  input_mask: null
  key_position: 0.0
  mixture_decoder: null
  encoder: null
  embedding_dim: null
  hidden_dim: null
  sigma: 0.5
  hinge: 1.0
optim:
  batch_size: 64
  epochs: 150.0
  max_steps: 2800
  dvae_lr: 0.001
  lr: 0.0005
  warmup_steps: 200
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
  changed_tokens_weight: 1.0
  slot_decoder_coef: 0.0
  codebook_steps: 500
  dvae_warmup_steps: 800
  lr_schedule: cosine
logger:
  backend: csv
  every: 10
  project: torchrl_compas
checkpoint:
  every: 500
validation:
  every: 500
  batches: 2
  final_eval: true
  horizons:
  - 1
  - 5
  - 10
  pool_size: null
  ties: pessimistic
  distance: hungarian
  curve_horizons: []
seed: 0
device: auto
precision: fp32
compile: false
threads: 1
resume: false
overwrite: false
run_dir: runs/A-keypos0-s0
progress: false
