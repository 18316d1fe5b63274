# @package _global_
# The sensitivity half of per_vs_uniform: uniform and prioritized replay over a grid of
# buffer capacity x batch size x tau on InvertedPendulum-v5, 1 seed each (16 runs).
# "Less sensitive" = a smaller spread of final returns across the grid.
#   ddpg train -m +experiment=per_sensitivity hydra/launcher=joblib hydra.launcher.n_jobs=2
#   ddpg summarize outputs/multirun/per_sensitivity/<date>/<time> by=buffer,buffer.capacity,agent.batch_size,agent.tau
defaults:
  - override /env: inverted_pendulum

train:
  frames: 15000
eval:
  every: 1500
  episodes: 5
checkpoint:
  every: 15000
logger:
  progress: false
  tensorboard: false

hydra:
  sweep:
    dir: outputs/multirun/per_sensitivity/${now:%Y-%m-%d}/${now:%H-%M-%S}
  sweeper:
    params:
      buffer: uniform,prioritized
      buffer.capacity: 5000,1000000
      agent.batch_size: 32,128
      agent.tau: 0.001,0.01
      seed: 0
