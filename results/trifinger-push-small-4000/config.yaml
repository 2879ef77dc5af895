env:
  name: trifinger_push
  data_root: data
  train_episodes: 1000
  eval_episodes: 100
  steps: 100
  collect: true
  workers: 2
  data_seed: 0
  overwrite: false
model:
  preset: small
  image_size: 32
  num_slots: 5
  slot_init: gaussian
  dynamics: slots
  position_std: null
  memory_norm: null
  input_mask: null
  encoder: null
  embedding_dim: null
  hidden_dim: null
  sigma: 0.5
  hinge: 1.0
optim:
  batch_size: 64
  epochs: 150.0
  max_steps: 4000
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
  every: 1000
  batches: 2
  final_eval: true
  horizons:
  - 1
  - 3
  - 5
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
run_dir: runs/tf_push32
progress: false
