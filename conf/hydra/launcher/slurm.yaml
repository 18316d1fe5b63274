# SLURM through submitit: one CPU-sized job per run by default. Override any key, e.g.
#   hydra/launcher=slurm hydra.launcher.partition=gpu hydra.launcher.gpus_per_node=1
# SLURM's warning (submitit asks for USR2, signal_delay_s before the time limit; a pre-emption
# by hand: scancel --signal=USR1) makes the run finish its episode, checkpoint, and hand the
# signal to submitit, which requeues the job (up to max_num_timeout times for time limits);
# the requeued job continues the run from its last.pt (README "SLURM").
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
