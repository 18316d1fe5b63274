# @package _global_
# Target networks and batch norm, from pixels only (Fig. 2 blue): 64x64 RGB renders,
# 3 frames stacked (9 channels), action repeat 3, the conv networks, minibatch 16.
defaults:
  - override /network: conv

env:
  pixels: true
  action_repeat: 3
  frame_stack: 3
  image_size: 64
network:
  batch_norm: true
agent:
  target_networks: true
  batch_size: 16
  update: autograd  # the fused update is written for MLP networks
