# ddpg summarize DIR: a ranked table of a sweep's override combinations (summary.csv).
defaults:
  - summarize_schema
  - override hydra/job_logging: none
  - override hydra/hydra_logging: none
  - _self_

by: null
objective: final


hydra:
  output_subdir: null
  run:
    dir: .
  job:
    name: summarize
    chdir: false
