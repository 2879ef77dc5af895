# Atomic checkpoints (model, optimiser, scheduler, step, RNG states, resolved config).
every: 1000           # steps between checkpoints; one is always written at the end
