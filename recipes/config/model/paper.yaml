# Paper architecture (Tables 5-7): dVAE vocab 512, slot dim 64, 5 iterations, transformer 6x4x128.
preset: paper
image_size: null      # null: the env's paper size (Pong/Shapes 64, TriFinger 96)
num_slots: null       # null: Pong/Shapes 5, TriFinger 6
slot_init: gaussian   # gaussian (paper) | learned (deterministic starting slots)
dynamics: tokens      # tokens (the paper's transition) | slots (adds and steps with the slot-space dynamics head)
