# @package _global_
# The runner's second ablation: DDPG, then TD3's changes added one at a time, on 2 tasks x 3
# seeds at 100k frames (preset=td3's settings throughout, so only the named change differs):
#   ddpg        one critic, no smoothing, no delay           (DDPG at TD3's settings)
#   +twin       two critics, the clipped double-Q target
#   +smoothing  + target policy smoothing (0.2, clip 0.5)
#   +delay      + the delayed actor and target update (d=2): TD3
#   +schedule   + exploration annealed from 0.5 to 0.1 over the first 50k frames
#   ddpg train -m +experiment=td3_ablation hydra/launcher=joblib hydra.launcher.n_jobs=2
#   ddpg plot outputs/multirun/td3_ablation/<date> group_by=+td3_step
# Every step keeps 1-step returns, no LayerNorm in the critic, no pre-tanh penalty and tau
# 0.005 (buffer.n_step=1, network.critic_layer_norm=false, agent.actor_pre_tanh_penalty=0,
# agent.tau=0.005: preset=td3's before its 3-step, LayerNorm, penalty and tau 0.01
# defaults), the settings the committed figure docs/results/td3_ablation was measured at.
defaults:
  - override /preset: td3

buffer:
  n_step: 1
network:
  critic_layer_norm: false
agent:
  actor_pre_tanh_penalty: 0.0
  tau: 5.0e-3

train:
  frames: 100000
eval:
  every: 10000
  episodes: 10
checkpoint:
  every: 50000
logger:
  progress: false
  tensorboard: false

hydra:
  sweep:
    dir: outputs/multirun/td3_ablation/${now:%Y-%m-%d}/${now:%H-%M-%S}
  sweeper:
    params:
      env: cartpole_swingup,reacher_easy
      +td3_step: ddpg,twin,smoothing,delay,schedule
      seed: 0,1,2
