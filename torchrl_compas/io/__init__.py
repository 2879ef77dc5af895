"""Files a run leaves behind: checkpoints (:mod:`~torchrl_compas.io.checkpoint`) and saved world
models, exported or inside a checkpoint (:mod:`~torchrl_compas.io.saved`). Knows no model family:
each one builds itself from the description a file carries."""

from __future__ import annotations
