# @package _global_
# tau x exploration noise on a cheap task: soft target rate (4 values) x OU / Gaussian x
# two noise scales x 3 seeds = 48 runs of 12k frames on Pendulum-v1 (paper settings otherwise).
# Fits a 2-core machine with joblib in about half an hour.
#   ddpg train -m +experiment=tau_noise_sweep hydra/launcher=joblib hydra.launcher.n_jobs=2
#   ddpg summarize outputs/multirun/tau_noise_sweep/<date>/<time>
#   ddpg plot outputs/multirun/tau_noise_sweep/<date>/<time> group_by=agent.tau,noise
defaults:
  - override /env: pendulum

train:
  frames: 12000
eval:
  every: 2000
  episodes: 5
checkpoint:
  every: 12000
logger:
  progress: false
  tensorboard: false

hydra:
  sweep:
    dir: outputs/multirun/tau_noise_sweep/${now:%Y-%m-%d}/${now:%H-%M-%S}
  sweeper:
    params:
      agent.tau: 0.001,0.005,0.01,0.05
      noise: ou,gaussian
      noise.sigma: 0.1,0.3
      seed: 0,1,2
