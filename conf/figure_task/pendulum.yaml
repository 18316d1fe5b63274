# @package _global_
# Pendulum-v1 at the figure's budget: 30k frames (200-frame episodes, no action repeat)
defaults:
  - override /env: pendulum

train:
  frames: 30000
eval:
  every: 2500
  episodes: 10
checkpoint:
  every: 30000
