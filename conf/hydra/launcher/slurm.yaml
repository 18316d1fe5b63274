# SLURM through submitit: one CPU-sized job per run by default. Override any key, e.g.
#   hydra/launcher=slurm hydra.launcher.partition=gpu hydra.launcher.gpus_per_node=1
# SLURM's pre-emption signal (USR1, 120 s before the end) makes ddpg checkpoint and stop.
defaults:
  - submitit_slurm

partition: null
cpus_per_task: 1
gpus_per_node: 0
tasks_per_node: 1
mem_gb: 8
timeout_min: 240
signal_delay_s: 120
max_num_timeout: 3
