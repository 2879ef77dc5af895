# trifinger_push: the paper's random-policy splits (1200 train / 1000 eval episodes x 100 steps, seeds 0 / 1).
name: trifinger_push
data_root: data       # datasets in data/<env>-<size>px/<split>-<episodes>x<steps>-seed<seed>
train_episodes: 1200
eval_episodes: 1000
steps: 100
collect: true         # collect a missing dataset (false: fail instead)
workers: 2            # collector processes at most (one per 10k frames)
data_seed: 0          # collection seeds: train 2*data_seed, eval 2*data_seed+1 (not the model seed)
overwrite: false      # collect the splits again even when present
