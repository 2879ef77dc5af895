"""Collect the paper's random-policy datasets (train and eval splits, different seeds).

    python recipes/collect.py --env pong                      # data/pong/train (1200 x 100), data/pong/eval (1000 x 100)
    python recipes/collect.py --env trifinger_push --workers 2
    python recipes/collect.py --env shapes --split eval --episodes 50 --root /tmp/data

Also available as ``python -m torchrl_compas.data.collect``.
"""

from __future__ import annotations

from torchrl_compas.data.collect import main

if __name__ == "__main__":
    main()
