# @package _global_
# Issue 31's reported runs, made once the preset is frozen and never used to choose: the four
# development tasks on seeds 100-104 and the two held-out tasks (finger_spin,
# ball_in_cup_catch; nothing was chosen on them) on seeds 100-102, 100k frames, for the new
# preset and preset=td3 alike (`preset=` on the command line). 2 x (20 + 6) = 52 runs at
# preset=td3's cost is about 10 core-hours on the AMD EPYC.
#   ddpg train -m +experiment=sample_efficiency_report preset=td3
#   ddpg train -m +experiment=sample_efficiency_report preset=td3 env=finger_spin,ball_in_cup_catch seed=100,101,102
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
    dir: outputs/multirun/sample_efficiency_report/${now:%Y-%m-%d}/${now:%H-%M-%S}
  sweeper:
    params:
      env: cartpole_swingup,reacher_easy,cheetah_run,walker_walk
      seed: 100,101,102,103,104
