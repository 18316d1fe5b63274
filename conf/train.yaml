# ddpg train: DDPG with the paper's settings (Lillicrap et al. 2015, supplement 7).
defaults:
  - train_schema
  - env: cartpole_swingup
  - agent: ddpg
  - network: mlp
  - noise: ou
  - buffer: uniform
  - variant: target_bn
  - _self_

seed: 0
device: auto
threads: 1

train:
  steps: 1000000
eval:
  every: 10000
  episodes: 10
checkpoint:
  every: 10000
logger:
  tensorboard: true
  progress: true

hydra:
  run:
    dir: outputs/${now:%Y-%m-%d}/${now:%H-%M-%S}
  sweep:
    dir: outputs/multirun/${now:%Y-%m-%d}/${now:%H-%M-%S}
    subdir: ${hydra.job.num}
  job:
    name: train
    chdir: false
  job_logging:
    loggers:
      absl: {level: WARNING}
      OpenGL: {level: WARNING}
