# @package _global_
# Issue 31's development runs: preset=td3 with the candidate named on the command line, on
# the four development tasks x seeds 0-4, 100k frames, evaluated every 10k frames on 10
# episodes. Choices are made on these runs only; nothing reported comes from them (the
# reports are +experiment=sample_efficiency_report, seeds 100-104 and two held-out tasks).
# About 10-13 minutes a run on one core of the AMD EPYC at preset=td3's cost: 20 runs, about
# 4 core-hours a candidate.
#   ddpg train -m +experiment=sample_efficiency_dev network.obs_norm=true
#   ddpg train -m +experiment=sample_efficiency_dev network.obs_norm=true env=cheetah_run   # one task
#   ddpg plot outputs/multirun/sample_efficiency_dev group_by=network.obs_norm compare=True:False
defaults:
  - override /preset: td3

train:
  frames: 100000
eval:
  every: 10000
  episodes: 10
checkpoint:
  every: 100000
  buffer: false
logger:
  progress: false
  tensorboard: false

hydra:
  sweep:
    dir: outputs/multirun/sample_efficiency_dev/${now:%Y-%m-%d}/${now:%H-%M-%S}
  sweeper:
    params:
      env: cartpole_swingup,reacher_easy,cheetah_run,walker_walk
      seed: 0,1,2,3,4
