# @package _global_
# TriFinger Push for control on a laptop CPU (ours): push_cpu's model (32 px, K = 5, the small
# preset, the slot-space dynamics head and the reward head), on data where pushes are visible.
# - env.action_repeat=4: one action holds the fingertip targets for 4 x 0.04 s, so a fingertip
#   closes ~83% of the way to its target and a push moves the cube centimetres per step (at 1
#   period it moves ~1 cm, under a pixel at 32 px, and no model here learned it).
# - env.policy=expert:0.5: the scripted Push expert (planning/scripted.py), a uniform random
#   action at each step with probability 0.5: contacts and pushes in many more transitions
#   than the random policy gives (>2 cm cube moves in 11% of steps, against 5%).
#
#   python recipes/train.py experiment=push_contact      # writes runs/trifinger_push-small-seed0
#   python recipes/plan.py push --run runs/trifinger_push-small-seed0
defaults:
  - push_cpu
env:
  action_repeat: 4
  policy: expert:0.5
