# The paper's settings (supplement 7). warmup_frames and updates_per_step are not in the paper.
actor_lr: 1.0e-4
critic_lr: 1.0e-3
critic_weight_decay: 1.0e-2
critic_weight_decay_scope: hidden_weights
reward_scale: 1.0
gamma: 0.99
tau: 1.0e-3
batch_size: 64
warmup_frames: 1000
updates_per_step: 1
target_networks: true
# How the update is computed, not what: fused (MLP only) is the autograd one by hand.
update: fused
# fp32 (the paper's) or bf16: the fused update's hidden-layer products on bf16 matrix units
precision: fp32
cudagraphs: false
