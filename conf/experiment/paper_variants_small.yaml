# @package _global_
# The paper's Fig. 2 on a 2-core CPU: the four low-dim variants x 2 tasks x 3 seeds, each task
# at a budget where the paper preset (batch norm in the actor, its output layer included)
# learns it (figure_task/: cartpole_balance 300k frames, Pendulum-v1 30k). About 70
# minutes with joblib on 2 cores; the pixel variant is its own sweep
# (+experiment=paper_variants_small_pixels, about 35 minutes). Per task, the seeds can run
# as one population: add population.size=3 (and drop seed from the sweep); on a CPU it
# takes as long as 3 separate runs.
#   ddpg train -m +experiment=paper_variants_small hydra/launcher=joblib hydra.launcher.n_jobs=2
#   ddpg plot outputs/multirun/paper_variants_small/<date>
logger:
  progress: false
  tensorboard: false

hydra:
  sweep:
    dir: outputs/multirun/paper_variants_small/${now:%Y-%m-%d}/${now:%H-%M-%S}
  sweeper:
    params:
      +figure_task: cartpole_balance,pendulum
      variant: dpg,dpg_bn,target,target_bn
      seed: 0,1,2
