hydra:
  run:
    dir: outputs/${now:%Y-%m-%d}/${now:%H-%M-%S}
  sweep:
    dir: /tmp/tmp.mKQb5RzrIe/frozen/outputs/q13/abl_reacher
    subdir: ${ddpg_job_dir:${hydra.job.override_dirname},${seed}}
  launcher:
    _target_: hydra._internal.core_plugins.basic_launcher.BasicLauncher
  sweeper:
    _target_: hydra._internal.core_plugins.basic_sweeper.BasicSweeper
    max_batch_size: null
    params:
      env: cartpole_swingup,reacher_easy
      +td3_step: ddpg,twin,smoothing,delay,schedule
      seed: 0,1,2
  help:
    app_name: ${hydra.job.name}
    header: '${hydra.help.app_name} is powered by Hydra.

      '
    footer: 'Powered by Hydra (https://hydra.cc)

      Use --hydra-help to view Hydra specific help

      '
    template: '${hydra.help.header}

      == Configuration groups ==

      Compose your configuration from those groups (group=option)


      $APP_CONFIG_GROUPS


      == Config ==

      Override anything in the config (foo.bar=value)


      $CONFIG


      ${hydra.help.footer}

      '
  hydra_help:
    template: 'Hydra (${hydra.runtime.version})

      See https://hydra.cc for more info.


      == Flags ==

      $FLAGS_HELP


      == Configuration groups ==

      Compose your configuration from those groups (For example, append hydra/job_logging=disabled
      to command line)


      $HYDRA_CONFIG_GROUPS


      Use ''--cfg hydra'' to Show the Hydra config.

      '
    hydra_help: ???
  hydra_logging:
    version: 1
    formatters:
      simple:
        format: '[%(asctime)s][HYDRA] %(message)s'
    handlers:
      console:
        class: logging.StreamHandler
        formatter: simple
        stream: ext://sys.stdout
    root:
      level: INFO
      handlers:
      - console
    loggers:
      logging_example:
        level: DEBUG
    disable_existing_loggers: false
  job_logging:
    version: 1
    formatters:
      simple:
        format: '[%(asctime)s][%(name)s][%(levelname)s] - %(message)s'
    handlers:
      console:
        class: logging.StreamHandler
        formatter: simple
        stream: ext://sys.stdout
      file:
        class: logging.FileHandler
        formatter: simple
        filename: ${hydra.runtime.output_dir}/${hydra.job.name}.log
    root:
      level: INFO
      handlers:
      - console
      - file
    disable_existing_loggers: false
    loggers:
      absl:
        level: WARNING
      OpenGL:
        level: WARNING
  env: {}
  mode: MULTIRUN
  searchpath: []
  callbacks:
    sweep_report:
      _target_: ddpg_cli.sweeps.SweepReport
  output_subdir: .hydra
  overrides:
    hydra:
    - hydra.sweep.dir=/tmp/tmp.mKQb5RzrIe/frozen/outputs/q13/abl_reacher
    - hydra.mode=MULTIRUN
    task:
    - +experiment=td3_ablation
    - env=reacher_easy
    - +td3_step=ddpg,twin,smoothing,schedule
    - seed=0,1,2
  job:
    name: train
    chdir: false
    override_dirname: +td3_step=ddpg,twin,smoothing,schedule,env=reacher_easy
    id: ???
    num: ???
    config_name: train
    env_set: {}
    env_copy: []
    config:
      override_dirname:
        kv_sep: '='
        item_sep: ','
        exclude_keys:
        - seed
        - experiment
  runtime:
    version: 1.3.8
    version_base: '1.3'
    cwd: /tmp/tmp.mKQb5RzrIe/frozen
    config_sources:
    - path: hydra.conf
      schema: pkg
      provider: hydra
    - path: /tmp/fvenv1/lib/python3.11/site-packages/ddpg_cli/conf
      schema: file
      provider: main
    - path: ''
      schema: structured
      provider: schema
    output_dir: ???
    choices:
      experiment: td3_ablation
      preset: td3
      variant: target_bn
      buffer: uniform
      noise: gaussian
      network: mlp
      agent: ddpg
      env: reacher_easy
      hydra/env: default
      hydra/callbacks: null
      hydra/job_logging: default
      hydra/hydra_logging: default
      hydra/hydra_help: default
      hydra/help: default
      hydra/sweeper: basic
      hydra/launcher: basic
      hydra/output: default
  verbose: false
env:
  suite: dm_control
  id: reacher-easy
  seed: null
  action_repeat: 1
  pixels: false
  frame_stack: 3
  image_size: 64
  camera_id: 0
  max_episode_steps: null
agent:
  actor_lr: 0.001
  critic_lr: 0.001
  critic_weight_decay: 0.0
  critic_weight_decay_scope: hidden_weights
  reward_scale: 1.0
  gamma: 0.99
  tau: 0.005
  batch_size: 100
  warmup_frames: 10000
  updates_per_step: 1
  target_networks: true
  update: autograd
  precision: fp32
  cudagraphs: false
  critics: 2
  target_noise: 0.2
  target_noise_clip: 0.5
  actor_delay: 2
  bootstrap_bn: train
network:
  kind: mlp
  hidden_sizes:
  - 256
  - 256
  batch_norm: false
  critic_action_layer: 1
  bn_scope: actor
  bn_momentum: 0.1
  bn_eps: 1.0e-05
  final_init: 0.003
  filters: 32
  conv_layers: 3
  trunk_dim: 0
  init: fan_in
noise:
  kind: gaussian
  theta: 0.15
  sigma: 0.1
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
  frames: 100000
  objective: final
population:
  size: 1
  seeds: []
  tau: []
  actor_lr: []
  critic_lr: []
  sigma: []
eval:
  every: 10000
  episodes: 10
  video: false
  video_size: 256
checkpoint:
  every: 50000
  buffer: true
logger:
  tensorboard: false
  progress: false
  wandb: false
  wandb_project: ddpg
  wandb_entity: null
  wandb_group: null
  wandb_tags: []
  wandb_mode: online
seed: 0
device: auto
threads: 1
resume: null
