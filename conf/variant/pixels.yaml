# @package _global_
# Target networks and batch norm, from pixels only (Fig. 2 blue): 64x64 RGB renders, action
# repeat 3, and the paper's observation: the 3 renders of one repeated step (9 channels,
# 1 physics frame apart; env.pixel_obs=stack is DrQ-v2's, the last frame of 3 agent steps);
# the conv networks, minibatch 16.
defaults:
  - override /network: conv

env:
  pixels: true
  action_repeat: 3
  frame_stack: 3
  pixel_obs: repeat
  image_size: 64
network:
  batch_norm: true
agent:
  target_networks: true
  batch_size: 16
  update: autograd  # the fused update is written for MLP networks
  # No L2 decay on the pixel critic (a departure from the paper's 1e-2 on Q): with Adam it
  # takes the conv kernels towards zero while the TD gradient is still small (10-60x smaller
  # after 150 updates), and an encoder whose features were all off did not come back: on
  # cartpole_swingup seed 300 every feature was 0 from 50k frames on, on reacher_easy seed 200
  # at 500k; on its fully connected layers the decay flattened Q in the action
  # (docs/results/pixel_readings). A decay asked for (agent.critic_weight_decay=1e-2) reaches
  # the conv kernels only.
  critic_weight_decay: 0.0
  critic_weight_decay_scope: conv_weights
buffer:
  # The paper's buffer holds 1e6 transitions; at 36,864 bytes an observation (9x64x64) that
  # is 37 GB. 1M frames at repeat 3 store 335,000 slots (333,334 agent steps and one final
  # frame an episode), so this capacity evicts nothing in a run of up to 1M frames: the same
  # replay as 1e6, in 12.5 GB, filled as the run goes.
  capacity: 340000
