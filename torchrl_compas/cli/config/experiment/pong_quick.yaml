# @package _global_
# The former main job: a small Pong dataset, the paper model, a few CPU minutes (240 steps) with
# the warmup and temperature annealing shrunk to the run. Too short to learn Pong (README, Results).
defaults:
  - override /env: pong
  - override /model: paper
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
