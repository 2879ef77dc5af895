"""Collect the paper's random-policy datasets (train and eval splits, different seeds).

    python recipes/collect.py --env pong      # data/pong-64px/train-1200x100-seed0, data/pong-64px/eval-1000x100-seed1
    python recipes/collect.py --env trifinger_push --workers 2
    python recipes/collect.py --env shapes --split eval --episodes 50 --root /tmp/data
    python recipes/collect.py --env shapes --image-size 20 --verify   # check sizes and checksums, collect nothing

Folders follow torchrl_compas.data.split_path, the names recipes/train.py reads (env.data_root =
--root, env.data_seed = --data-seed), so a split collected here is the one training uses.

Also available as ``python -m torchrl_compas.data.cli``.
"""

from __future__ import annotations

from torchrl_compas.data.cli import main

if __name__ == "__main__":
    main()
