# The main job's model (experiment=quick): the CPU preset (small.yaml) with slot attention that
# binds objects (README, "Where we differ": binding): K = 8 (five objects, the background and two
# spare slots that split the background), keys that see what a token is, not where, taken from
# fixed random codes of the token ids, and slots that start at the frame's most different tokens
# and take tokens by key distance (farthest-point seeds, soft k-means on the keys).
defaults:
  - small
  - _self_

num_slots: 8
key_position: 0.0
fixed_keys: true
slot_init: farthest
