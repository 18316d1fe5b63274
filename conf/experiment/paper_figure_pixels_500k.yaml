# @package _global_
# Issue 39: the figure's pixel cells at a budget that can show them: target networks and
# batch norm from 64x64 renders (variant=pixels with the readings of
# docs/results/pixel_readings), cartpole_balance, cartpole_swingup and reacher_easy x the
# fresh seeds 200-202, 500k frames each (167k agent steps; 1M where a curve still rises at
# 500k, by resume= on the machine that holds the checkpoint). Into the 1M figure's sweep root,
# so one `ddpg plot` puts them beside low-dim target_bn at the same frames (Table 1's pix
# column and claim (c) compare at the last frame count both have). The replay is saved with
# each checkpoint (about 6 GB at 500k frames), so a run stopped by SIGTERM continues exactly
# where its machine is kept. Send the SIGTERM yourself a few minutes before a session ends
# (`pkill -TERM -f 'ddpg train'`, then wait for the processes to exit: the replay is GBs):
# the first two runs were killed with their session and left no last.pt, only best.pt.
# Two at a time, one a core: on the AMD EPYC the first cells ran on, 7191 and 7265 s
# (69-70 frames/s; an earlier pair beside a session's tests ran at 54-57), about 2 hours a
# run; on an AMD EPYC with AVX-512 (provenance.json's cpu_capability), 2770 and 2842 s
# (176-180 frames/s), about 47 minutes. network.actor_encoder=critic is 1.59x the own
# encoder's frames/s (bench/pixels.py).
#   ddpg train -m +experiment=paper_figure_pixels_500k threads=1 env=<task> seed=<s>
#   ddpg plot outputs/multirun/paper_figure_1m
defaults:
  - paper_figure_pixels

train:
  frames: 500000
checkpoint:
  every: 100000
  buffer: true

hydra:
  sweep:
    dir: outputs/multirun/paper_figure_1m/${now:%Y-%m-%d}/pixels-${now:%H-%M-%S}
