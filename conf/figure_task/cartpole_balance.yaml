# @package _global_
# cartpole_balance at the figure's budget: 300k frames (action repeat 3: 100k updates)
defaults:
  - override /env: cartpole_balance

train:
  frames: 300000
eval:
  every: 25000
  episodes: 10
checkpoint:
  every: 100000
