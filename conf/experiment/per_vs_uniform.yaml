# @package _global_
# Prioritized against uniform replay (Hou et al. 2017's claim, with Schaul et al.'s
# proportional PER): buffer x 2 tasks x 5 seeds, the paper's DDPG settings but tau = 0.01:
# with the paper's 0.001 neither buffer learns either task within 15k frames (measured: see
# docs/results/per/README.md), so that comparison says nothing.
# The sensitivity half of the claim (buffer size, batch size, tau) is per_sensitivity.yaml.
#   ddpg train -m +experiment=per_vs_uniform hydra/launcher=joblib hydra.launcher.n_jobs=2
#   ddpg plot outputs/multirun/per_vs_uniform/<date>/<time> group_by=buffer
#   ddpg summarize outputs/multirun/per_vs_uniform/<date>/<time> by=env,buffer
agent:
  tau: 0.01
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
    dir: outputs/multirun/per_vs_uniform/${now:%Y-%m-%d}/${now:%H-%M-%S}
  sweeper:
    params:
      buffer: uniform,prioritized
      env: inverted_pendulum,cartpole_balance
      seed: 0,1,2,3,4
