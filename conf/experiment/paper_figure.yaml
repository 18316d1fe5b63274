# @package _global_
# The paper's Fig. 2 / Table 1 at its breadth: the dm_control counterparts of its tasks x the
# four low-dim variants x 3 seeds no reading or choice was made on (200-202; the readings used
# 0-2, probes 0-9, the sample-efficiency issue keeps 100-104). 84 runs of 300k frames (100k
# agent steps at action repeat 3): about 10 minutes a run on one core of the AMD EPYC
# (the paper preset at ~500 frames/s), so about 15 core-hours, 7.5 hours on 2 cores.
# Its pixel runs are +experiment=paper_figure_pixels (the same sweep root: one `ddpg plot`).
#   ddpg train -m +experiment=paper_figure hydra/launcher=joblib hydra.launcher.n_jobs=2
#   ddpg train -m +experiment=paper_figure env=cartpole_balance,cartpole_swingup   # a batch
#   ddpg train -m +experiment=paper_figure hydra/launcher=slurm                    # an array
#   ddpg plot outputs/multirun/paper_figure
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
    dir: outputs/multirun/paper_figure/${now:%Y-%m-%d}/${now:%H-%M-%S}
  sweeper:
    params:
      env: cartpole_balance,cartpole_swingup,pendulum_swingup,reacher_easy,cheetah_run,walker_walk,hopper_stand
      variant: dpg,dpg_bn,target,target_bn
      seed: 200,201,202
