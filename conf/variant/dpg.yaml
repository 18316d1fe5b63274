# @package _global_
# Original DPG (minibatch NFQCA): no target networks, no batch norm
network:
  batch_norm: false
agent:
  target_networks: false
