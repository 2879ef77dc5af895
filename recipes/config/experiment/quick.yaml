# @package _global_
# The README's quick CPU demo: a small Pong dataset, the paper model, a few minutes of training
# with the warmup and the temperature annealing shrunk to the run.
env:
  train_episodes: 60
  eval_episodes: 10
optim:
  batch_size: 16
  max_steps: 240
  lr: 3.0e-4
  warmup_steps: 40
  tau_end: 0.5
  tau_steps: 240
validation:
  every: 80
  batches: 2
checkpoint:
  every: 120
