# A small model on 32x32 frames for smoke runs and tests.
preset: tiny
image_size: null      # null: 32
num_slots: null       # null: 3
slot_init: gaussian
dynamics: tokens      # tokens (the paper's transition) | slots (adds and steps with the slot-space dynamics head)
