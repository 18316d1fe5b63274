# @package _global_
# A reduced paper_variants that finishes on a 2-core CPU in well under an hour with joblib:
# the four paper variants x 2 tasks x 3 seeds, 20k frames each (the paper's settings otherwise).
#   ddpg train -m +experiment=paper_variants_small hydra/launcher=joblib
#   ddpg plot outputs/multirun/paper_variants_small/<date>/<time>
train:
  steps: 20000
agent:
  warmup_steps: 1000
eval:
  every: 5000
  episodes: 3
checkpoint:
  every: 20000
logger:
  progress: false
  tensorboard: false

hydra:
  sweep:
    dir: outputs/multirun/paper_variants_small/${now:%Y-%m-%d}/${now:%H-%M-%S}
  sweeper:
    params:
      variant: dpg_bn,target,target_bn,pixels
      env: cartpole_balance,cartpole_swingup
      seed: 0,1,2
