# @package _global_
# Fig. 2 / Table 1 of the paper: the four variants x five tasks x five seeds, 1M frames each
# (the paper trains up to 2.5M on some tasks: raise train.frames for those).
#   ddpg train -m +experiment=paper_variants [hydra/launcher=joblib]
#   ddpg plot outputs/multirun/paper_variants/<date>/<time>
train:
  frames: 1000000
eval:
  every: 20000
  episodes: 10
checkpoint:
  every: 50000
logger:
  progress: false

hydra:
  sweep:
    dir: outputs/multirun/paper_variants/${now:%Y-%m-%d}/${now:%H-%M-%S}
  sweeper:
    params:
      variant: dpg_bn,target,target_bn,pixels
      env: cartpole_swingup,pendulum_swingup,cartpole_balance,reacher_easy,cheetah_run
      seed: 0,1,2,3,4
