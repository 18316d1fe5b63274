# @package _global_
# The pixel variant of +experiment=paper_figure (Fig. 2 blue): target networks and batch norm
# (in the actor, its conv layers included) from 64x64 renders, on three tasks x the same fresh
# seeds, 300k frames each. The 300k pixel runs in docs/results/paper_figure were made before
# the pixel readings (own actor encoder, no bn_output, the decay as run: their stored configs
# say so); this file now runs variant=pixels as it is. paper_figure_pixels_500k is the budget.
#   ddpg train -m +experiment=paper_figure_pixels hydra/launcher=joblib hydra.launcher.n_jobs=2
defaults:
  - override /variant: pixels

train:
  frames: 300000
eval:
  every: 25000
  episodes: 10
checkpoint:
  every: 100000
  buffer: false
logger:
  progress: false
  tensorboard: false

hydra:
  sweep:
    dir: outputs/multirun/paper_figure/${now:%Y-%m-%d}/pixels-${now:%H-%M-%S}
  sweeper:
    params:
      env: cartpole_balance,cartpole_swingup,reacher_easy
      seed: 200,201,202
