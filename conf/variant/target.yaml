# @package _global_
# Target networks, no batch norm (Fig. 2 dark grey)
network:
  batch_norm: false
agent:
  target_networks: true
