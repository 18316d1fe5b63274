env:
  suite: gym
  id: Pendulum-v1
  seed: null
  action_repeat: 1
  pixels: false
  frame_stack: 3
  image_size: 64
  camera_id: 0
  max_episode_steps: null
agent:
  actor_lr: 0.0001
  critic_lr: 0.001
  critic_weight_decay: 0.01
  gamma: 0.99
  tau: 0.005
  batch_size: 64
  warmup_steps: 1000
  updates_per_step: 1
  target_networks: true
network:
  kind: mlp
  hidden_sizes:
  - 400
  - 300
  batch_norm: true
  final_init: 0.003
  filters: 32
  conv_layers: 3
noise:
  kind: ou
  theta: 0.15
  sigma: 0.1
  mu: 0.0
  dt: 1.0
buffer:
  kind: uniform
  capacity: 1000000
train:
  steps: 12000
  objective: final
eval:
  every: 2000
  episodes: 5
checkpoint:
  every: 12000
  buffer: true
logger:
  tensorboard: false
  progress: false
seed: 0
device: auto
threads: 1
resume: null
