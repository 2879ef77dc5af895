"""compas-train's Hydra configs (``train.yaml`` and its groups), shipped with the package."""
