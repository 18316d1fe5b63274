# @package _global_
# Target networks and batch norm = full DDPG, the default (Fig. 2 green)
network:
  batch_norm: true
agent:
  target_networks: true
