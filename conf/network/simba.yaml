# SimBa's networks (Lee et al. 2024) for flat states: a linear embedding, residual blocks
# (x + W2 relu(W1 LayerNorm(x)), 4x wider inside), a final LayerNorm, the output layer; the
# critic takes state and action together. SimBa's sizes: critic 512 wide with 2 blocks, actor
# 128 with 1. Running observation normalisation on (SimBa's RSNorm). No batch norm. The fused
# update is written for plain MLPs: these run through agent.update=autograd (or compiled).
kind: simba
width: 512
blocks: 2
actor_width: 128
actor_blocks: 1
expansion: 4
batch_norm: false
obs_norm: true
