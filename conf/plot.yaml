# ddpg plot DIR: curves per task grouped by an override, and Table 1's normalised scores.
defaults:
  - plot_schema
  - override hydra/job_logging: none
  - override hydra/hydra_logging: none
  - _self_

group_by: variant
compare: null
band: std
out: null
random_episodes: 10

hydra:
  output_subdir: null
  run:
    dir: .
  job:
    name: plot
    chdir: false
