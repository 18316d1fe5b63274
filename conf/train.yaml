# ddpg train: DDPG with the paper's settings (Lillicrap et al. 2015, supplement 7).
defaults:
  - train_schema
  - env: cartpole_swingup
  - agent: ddpg
  - network: mlp
  - noise: ou
  - buffer: uniform
  - variant: target_bn
  - preset: paper
  - _self_

seed: 0
device: auto
threads: 1
resume: null

train:
  frames: 1000000
  objective: final
eval:
  every: 10000
  episodes: 10
checkpoint:
  every: 10000
  buffer: true
logger:
  tensorboard: true
  progress: true

hydra:
  callbacks:
    # after a sweep: name the jobs that failed and exit 1 (every job still runs)
    sweep_report:
      _target_: ddpg_cli.sweeps.SweepReport
  run:
    dir: outputs/${now:%Y-%m-%d}/${now:%H-%M-%S}
  sweep:
    dir: outputs/multirun/${now:%Y-%m-%d}/${now:%H-%M-%S}
    subdir: ${ddpg_job_dir:${hydra.job.override_dirname},${seed}}
  job:
    name: train
    chdir: false
    config:
      override_dirname:
        exclude_keys: [seed, experiment]
  job_logging:
    loggers:
      absl: {level: WARNING}
      OpenGL: {level: WARNING}
