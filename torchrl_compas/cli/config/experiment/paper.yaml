# @package _global_
# The paper's protocol: the env's full splits and Table 7's optimisation (optim/paper.yaml).
# Pong: about 139k steps of batch 128 at 5.5 GFLOP per sample, ~1e17 FLOP in all: an estimate of
# 1-3 hours on one A100-class GPU with precision=bf16 (not measured yet), weeks on a 2-core CPU.
validation:
  every: 2000
  batches: 8
checkpoint:
  every: 5000
