# The main job's model (experiment=quick): the CPU preset (small.yaml) with slot attention that
# binds objects (README, "Where we differ": binding): K = 8 (five objects, the background and two
# spare slots: the background sometimes takes two), keys that see what a token is, not where,
# taken from fixed random codes of the token ids.
defaults:
  - small
  - _self_

num_slots: 8
key_position: 0.0
fixed_keys: true
