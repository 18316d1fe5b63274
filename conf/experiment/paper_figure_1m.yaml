# @package _global_
# Issue 40: +experiment=paper_figure at 1M frames (333k agent steps at action repeat 3) on the
# four tasks still learning at 300k (cartpole_swingup, reacher_easy, walker_walk, cheetah_run),
# the four low-dim variants, the same fresh seeds 200-202: 48 runs. Measured at 300k frames on
# the AMD EPYC, two runs at a time, one a core: 520-1017 s a run, so about 30-55 minutes a run
# at 1M, about 24 core-hours for the 48 (12 hours on 2 cores: several sessions; each run is
# one command and finishes where it starts, a checkpoint never travels).
#   ddpg train -m +experiment=paper_figure_1m threads=1 env=<task> variant=<v> seed=<s>
#   ddpg plot outputs/multirun/paper_figure_1m
defaults:
  - paper_figure

train:
  frames: 1000000
checkpoint:
  every: 250000

hydra:
  sweep:
    dir: outputs/multirun/paper_figure_1m/${now:%Y-%m-%d}/${now:%H-%M-%S}
  sweeper:
    params:
      env: cartpole_swingup,reacher_easy,walker_walk,cheetah_run
      variant: dpg,dpg_bn,target,target_bn
      seed: 200,201,202
