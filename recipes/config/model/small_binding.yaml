# The main job's model (experiment=quick): the CPU preset (small.yaml) with slot attention that
# binds objects (README, "Where we differ": binding): K = 7 (five objects, the background and a
# spare), keys that see what a token is, not where, taken from fixed random codes of the token ids.
defaults:
  - small
  - _self_

num_slots: 7
key_position: 0.0
fixed_keys: true
