hydra:
  run:
    dir: outputs/pixel_readings/balance_s302_shared_convdecay
  sweep:
    dir: outputs/multirun/${now:%Y-%m-%d}/${now:%H-%M-%S}
    subdir: ${ddpg_job_dir:${hydra.job.override_dirname},${seed}}
  launcher:
    _target_: hydra._internal.core_plugins.basic_launcher.BasicLauncher
  sweeper:
    _target_: hydra._internal.core_plugins.basic_sweeper.BasicSweeper
    max_batch_size: null
    params: null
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
  mode: RUN
  searchpath: []
  callbacks:
    sweep_report:
      _target_: ddpg_cli.sweeps.SweepReport
  output_subdir: .hydra
  overrides:
    hydra:
    - hydra.run.dir=outputs/pixel_readings/balance_s302_shared_convdecay
    - hydra.mode=RUN
    task:
    - env=cartpole_balance
    - variant=pixels
    - network.bn_output=true
    - train.frames=100000
    - eval.every=20000
    - eval.episodes=10
    - checkpoint.every=100000
    - checkpoint.buffer=false
    - logger.progress=false
    - logger.tensorboard=false
    - threads=1
    - network.actor_encoder=critic
    - agent.critic_weight_decay_scope=conv_weights
    - seed=302
  job:
    name: train
    chdir: false
    override_dirname: agent.critic_weight_decay_scope=conv_weights,checkpoint.buffer=false,checkpoint.every=100000,env=cartpole_balance,eval.episodes=10,eval.every=20000,logger.progress=false,logger.tensorboard=false,network.actor_encoder=critic,network.bn_output=true,threads=1,train.frames=100000,variant=pixels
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
    cwd: /tmp/frz4.Fugi/frozen
    config_sources:
    - path: hydra.conf
      schema: pkg
      provider: hydra
    - path: /tmp/frz4.Fugi/frozen/conf
      schema: file
      provider: main
    - path: ''
      schema: structured
      provider: schema
    output_dir: /tmp/frz4.Fugi/frozen/outputs/pixel_readings/balance_s302_shared_convdecay
    choices:
      preset: paper
      variant: pixels
      buffer: uniform
      noise: ou
      network: conv
      agent: ddpg
      env: cartpole_balance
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
