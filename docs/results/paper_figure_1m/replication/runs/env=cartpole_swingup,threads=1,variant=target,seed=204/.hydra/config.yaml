env:
  suite: dm_control
  id: cartpole-swingup
  seed: null
  action_repeat: 3
  pixels: false
  frame_stack: 3
  pixel_obs: repeat
  image_size: 64
  camera_id: 0
  max_episode_steps: null
agent:
  actor_lr: 0.0001
  critic_lr: 0.001
  critic_weight_decay: 0.01
  critic_weight_decay_scope: hidden_weights
  reward_scale: 1.0
  gamma: 0.99
  tau: 0.001
  batch_size: 64
  warmup_frames: 1000
  updates_per_step: 1
  target_networks: true
  update: fused
  precision: fp32
  cudagraphs: false
  critics: 1
  target_noise: 0.0
  target_noise_clip: 0.5
  actor_delay: 1
  actor_pre_tanh_penalty: 0.0
  huber: 0.0
  bootstrap_bn: train
network:
  kind: mlp
  hidden_sizes:
  - 400
  - 300
  batch_norm: false
  critic_action_layer: 2
  bn_scope: actor
  actor_encoder: own
  bn_output: true
  bn_momentum: 0.1
  bn_eps: 1.0e-05
  final_init: 0.003
  filters: 32
  conv_layers: 3
  trunk_dim: 0
  critic_layer_norm: false
  width: 512
  blocks: 2
  actor_width: 128
  actor_blocks: 1
  expansion: 4
  obs_norm: false
  init: fan_in
noise:
  kind: ou
  theta: 0.15
  sigma: 0.2
  mu: 0.0
  dt: 1.0
  sigma_end: null
  schedule_frames: 100000
buffer:
  kind: uniform
  capacity: 1000000
  n_step: 1
  alpha: 0.6
  beta0: 0.4
  eps: 1.0e-06
train:
  frames: 1000000
  objective: final
population:
  size: 1
  seeds: []
  tau: []
  actor_lr: []
  critic_lr: []
  sigma: []
eval:
  every: 25000
  episodes: 10
  video: false
  video_size: 256
  q_stride: 5
checkpoint:
  every: 250000
  buffer: false
logger:
  tensorboard: false
  progress: false
  wandb: false
  wandb_project: ddpg
  wandb_entity: null
  wandb_group: null
  wandb_tags: []
  wandb_mode: online
seed: 204
device: auto
threads: 1
resume: null
