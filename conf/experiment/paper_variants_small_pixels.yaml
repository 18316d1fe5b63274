# @package _global_
# The pixel variant of the small figure: cartpole_balance from 64x64 renders, 3 seeds, 30k
# frames (pixels run at ~40 frames/s on one CPU core: rendering and the conv update). Its
# low-dim counterpart at the same frames is the 25k / 50k evaluation of paper_variants_small.
#   ddpg train -m +experiment=paper_variants_small_pixels hydra/launcher=joblib hydra.launcher.n_jobs=2
defaults:
  - override /env: cartpole_balance
  - override /variant: pixels

train:
  frames: 30000
eval:
  every: 5000
  episodes: 10
checkpoint:
  every: 30000
logger:
  progress: false
  tensorboard: false

hydra:
  sweep:
    dir: outputs/multirun/paper_variants_small/${now:%Y-%m-%d}/pixels-${now:%H-%M-%S}
  sweeper:
    params:
      seed: 0,1,2
