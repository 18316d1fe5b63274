# @package _global_
# XQC's critic (Palenicek et al., ICLR 2026; its conf/agent/xqc.yaml) on DDPG's deterministic
# actor: batch norm before every activation of a 4 x 512 critic with weight normalisation, a
# categorical critic (101 atoms on [-5, 5], cross-entropy) on rewards scaled into its support,
# the joint pass, and a Polyak target critic run on the joint batch (tau 0.005); a 4 x 256
# actor, policy delay 3, Adam's rate decayed linearly 3e-4 -> 3e-5, batch 256, one update per
# frame. docs/presets.md says what comes from where and what differs (XQC's actor is SAC's).
defaults:
  - crossq
network:
  batch_renorm: false
  weight_norm: true
  weight_norm_output: true
  hidden_sizes: [256, 256, 256, 256]
  critic_hidden_sizes: [512, 512, 512, 512]
  critic_bins: 101
  critic_vmin: -5.0
  critic_vmax: 5.0
agent:
  target_networks: true
  tau: 0.005
  actor_lr: 3.0e-4
  critic_lr: 3.0e-4
  lr_decay: 0.1
  # dm_control: rewards in [0, 1], so discounted returns up to 100 at gamma 0.99: into [0, 5]
  reward_scale: 0.05
