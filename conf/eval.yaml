# ddpg eval checkpoint=PATH: deterministic episodes of a trained actor.
defaults:
  - eval_schema
  - _self_

episodes: 10
video: false
device: auto
threads: 1

hydra:
  run:
    dir: outputs/eval/${now:%Y-%m-%d}/${now:%H-%M-%S}
  sweep:
    dir: outputs/multirun/eval/${now:%Y-%m-%d}/${now:%H-%M-%S}
    subdir: ${hydra.job.num}
  job:
    name: eval
    chdir: false
  job_logging:
    loggers:
      absl: {level: WARNING}
      OpenGL: {level: WARNING}
