# Train COMPAS (recipes/train.py). Composed from the groups below; every key is typed by the
# structured schema torchrl_compas.training.config.TrainConfig, so an unknown key fails at start.
#
#   python recipes/train.py                                   # the README's quick CPU demo (this file)
#   python recipes/train.py experiment=paper                  # paper Table 7: batch 128, 150 epochs
#   python recipes/train.py env=trifinger_push experiment=paper precision=bf16
#   torchrun --nproc_per_node=2 recipes/train.py ...          # data parallel (gloo on CPU, NCCL on GPU)
defaults:
  - train_schema
  - env: pong
  - optim: paper
  - model: paper      # after optim: the C-SWM model files set their own optimisation
  - logger: csv
  - checkpoint: default
  - validation: default
  - _self_
  - experiment: quick   # quick (default, CPU minutes) | paper (Table 7)

seed: 0               # seeds the model init, the batches and the noise (all a function of the step)
device: auto          # auto (CUDA if available) | cpu | cuda | cuda:N
precision: fp32       # fp32 | bf16 (autocast; CPUs with AMX and GPUs)
compile: false        # torch.compile the dVAE and the transformer
threads: null         # torch CPU threads (null: torch's default); set 1 per run when several runs share the cores
resume: false         # continue from ${run_dir}/checkpoint.pt (same config required)
overwrite: false      # start afresh in a run_dir that holds a run (deletes its checkpoints, logs, reports); else refused
progress: true        # tqdm progress bar (rank 0)
run_dir: runs/${env.name}-${model.preset}-seed${seed}   # config.yaml, logs/, checkpoint.pt

hydra:
  run:
    dir: ${run_dir}
  output_subdir: null # we write the resolved config ourselves
  job:
    chdir: false
