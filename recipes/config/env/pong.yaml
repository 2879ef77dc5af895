# pong: the paper's random-policy splits (1200 train / 1000 eval episodes x 100 steps, seeds 0 / 1).
name: pong
data_root: data       # datasets in data/<env>-<size>/<split>-<episodes>x<steps>
train_episodes: 1200
eval_episodes: 1000
steps: 100
collect: true         # collect a missing dataset (false: fail instead)
workers: 2            # collector processes
