# @package _global_
# DPG with batch norm, no target networks (Fig. 2 light grey)
network:
  batch_norm: true
agent:
  target_networks: false
