# @package _global_
# CrossQ's critic (Bhatt, Palenicek et al., ICLR 2024) on DDPG's deterministic actor: batch
# renormalisation after every hidden layer of the critic, (s, a) and (s', a') through it as
# one joint training-mode batch, and no target networks. From TD3 (preset=td3): twin critics,
# target smoothing, the action at the critic's input, Gaussian exploration. docs/presets.md
# says what comes from where and what differs from CrossQ (its actor is SAC's).
defaults:
  - td3
network:
  batch_norm: true
  bn_scope: critic
  critic_bn_every_layer: true
  batch_renorm: true
  renorm_warmup: 100000
  bn_momentum: 0.01
  bn_eps: 1.0e-3
  critic_layer_norm: false
  hidden_sizes: [256, 256]
  critic_hidden_sizes: [2048, 2048]
agent:
  target_networks: false
  bootstrap_bn: joint
  actor_critic_bn: eval
  update: autograd
  actor_delay: 3
  batch_size: 256
  actor_lr: 1.0e-3
  critic_lr: 1.0e-3
  warmup_frames: 5000
buffer:
  n_step: 1
