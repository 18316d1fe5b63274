# @package _global_
# preset=td3_obs_norm: preset=td3 with running observation normalisation (network.obs_norm,
# SimBa's: each observation centred and scaled by the running mean and variance of the
# observations seen so far, kept in checkpoints). Frozen for issue 31's reported runs
# (2026-12-18) on the development seeds alone (seeds 0-4 of cartpole_swingup, reacher_easy,
# cheetah_run and walker_walk; docs/results/sample_efficiency): the median final return rose
# on all four (860 -> 865, 877 -> 942, 471 -> 518, 802 -> 825), P(with > without) = 0.68
# [0.49, 0.85] over the four tasks, with lower seeds on cartpole_swingup (one, 659) and
# reacher_easy (two). Tried on top of it and not kept: Huber (agent.huber=1; cheetah_run
# seeds 0-2: 578, 372, 462 against 518, 513, 627) and two updates a frame (cheetah_run seed 0:
# 351 against 518); 512-512 networks were not run (21 minutes per 100k frames). Its reported
# numbers come from seeds 100-104 and the held-out tasks (+experiment=sample_efficiency_report).
defaults:
  - td3

network:
  obs_norm: true
