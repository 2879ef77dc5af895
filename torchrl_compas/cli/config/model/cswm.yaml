# @package _global_
# C-SWM (Kipf et al., 2020): the action bound to objects by the env's rule (Shapes: object x direction; Pong, TriFinger: copied to every object).
# Architecture per env (torchrl_compas.baselines.CSWMConfig): Shapes small encoder, 5 objects,
# 2-d embeddings; Pong medium encoder, 3 objects, 4-d; TriFinger medium at 96 px, 6 objects, 4-d;
# hidden width 512, sigma 0.5, hinge 1. Optimisation as published: Adam 5e-4, batch 1024,
# 100 epochs, no warmup or clipping (use experiment=paper; experiment=quick shrinks it to a smoke run).
model:
  preset: cswm
  image_size: null      # null: the env's size (Pong/Shapes 64, TriFinger 96), datasets shared with COMPAS
  num_slots: null       # objects; null: the env's C-SWM preset
  encoder: null         # small | medium | large; null: the env's
  embedding_dim: null
  hidden_dim: null
  sigma: 0.5
  hinge: 1.0
optim:
  batch_size: 1024
  epochs: 100
  lr: 5.0e-4
  warmup_steps: 0
  grad_clip: null
