# Paper optimisation (Table 7): batch 128, 150 epochs; dVAE lr 3e-4 without warmup, the rest 1e-4
# with a 30k-step linear warmup; Gumbel temperature cosine 1.0 -> 0.1 over 30k steps.
# Pong: 1200 x 99 transitions / 128 = 928 steps per epoch, 139k steps in all.
batch_size: 128       # global batch (split across DDP ranks)
epochs: 150           # passes over the train transitions
max_steps: null       # when set, overrides epochs
dvae_lr: 3.0e-4       # dVAE: no warmup
lr: 1.0e-4            # slot encoder, transformer, reward head
warmup_steps: 30000   # linear warmup of lr
tau_start: 1.0        # Gumbel temperature, cosine-annealed
tau_end: 0.1
tau_steps: 30000
grad_clip: 1.0        # max gradient norm (null: off)
gumbel_noise: true    # false: deterministic tempered softmax (exact reproducibility)
reconstruction_coef: 1.0
current_tokens_coef: 0.2
next_tokens_coef: 0.8
reward_coef: null     # reward head on ("next", "reward"); null: 1 on TriFinger (dense reward), else 0
slot_dynamics_coef: 1.0   # slot-space dynamics head (model.dynamics=slots)
codebook_coef: 0.0    # dVAE codebook-usage term against token collapse (0: off, the paper)
changed_tokens_weight: 1.0  # weight in L_t+1 of the tokens that change from frame t (1: the paper)
rare_tokens_power: 0.0  # L_t and L_t+1 weigh each token by its code's share of the batch ** -p (0: off, the paper)
foreground_weight: 1.0  # weight in L_rec of the pixels unlike their frame's most common colour (1: the paper)
slot_decoder_coef: 0.0    # per-slot mixture decoder loss on frame t (needs model.mixture_decoder=true; 0: off, the paper)
slot_decoder_warmup_steps: 0  # after the dVAE warm start, the mixture decoder first learns alone (on detached slots) for these steps
lr_schedule: constant # constant after the warmup (the paper) | cosine (to 0 at the last step)
codebook_steps: null  # the codebook term fades out linearly over these steps (null: constant)
dvae_warmup_steps: 0  # the first steps train the dVAE alone (0: the paper)
allow_dvae_only: false  # true: a tokenizer-only run, max_steps may end within the dVAE warm start
freeze_dvae: false   # true: the dVAE trains in its warm start only, its lr annealed over it (false: the paper, L_rec all along)
split_codes_every: 0  # in the dVAE warm start, unused codes take the worst-drawn cells every this many steps (0: off, the paper)
split_codes_max: 4    # codes split at most per check
split_codes_min_error: 0.01  # cells drawn better than this (squared error per value) are not split off
