# TorchRL logger: tags train/*, val/*, time/*.
backend: none
every: 10             # steps between logged training scalars
project: torchrl_compas   # wandb project
