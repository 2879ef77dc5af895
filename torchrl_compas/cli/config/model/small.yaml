# CPU preset (ours): 2D Shapes at 20x20 (one 4x4 token per grid cell, 25 tokens), vocabulary 64,
# 6 slots of width 64, 3 slot-attention iterations, a 4-layer decoder of width 128.
preset: small
image_size: null      # null: 20 on shapes, else the env's paper size
num_slots: null       # null: 6 (five objects and the background)
slot_init: gaussian   # gaussian (paper) | learned (deterministic starting slots) | farthest (seeds from the tokens, k-means on keys)
dynamics: tokens      # tokens (the paper's transition) | slots (adds and steps with the slot-space dynamics head)
position_std: null    # null: 1.0 (the public code's); 0.02: GPT-2 init
memory_norm: null     # null: true; false: the memory enters cross-attention un-normalised
input_mask: null      # null: 0.0; share of teacher-forced decoder inputs hidden in training
parallel_decoder: null # null: false; true: the decoder predicts all tokens of a frame at once from the slots (one pass per frame)
key_position: null    # null: 1.0 (the paper's: one input for keys and values); below 1, slot attention's keys see less of where a token is
local_decoder: null  # null: false; true: the dVAE decoder's 3x3 kernels are 1x1, so each token draws its own 4x4 patch
fixed_keys: null      # null: false; true: slot attention's keys are fixed random codes of the tokens (never trained)
appearance_keys: null # null: false; true (with fixed_keys, slot_init farthest): a token's key is its decoded patch, so look-alike tokens share a slot
appearance_hue: null  # null: false; true (with appearance_keys): the keys see colour by hue, so greys of any shade fall together
attention_grad: null  # null: true; false: the attention weights are detached (the loss never moves which tokens a slot takes)
mixture_decoder: null # null: false; true adds the per-slot mixture decoder (trained with optim.slot_decoder_coef > 0)
mixture_positions: null # null: true (a spatial-broadcast mixture decoder); false: each slot predicts one token distribution for all its tokens
