hydra:
  run:
    dir: outputs/${now:%Y-%m-%d}/${now:%H-%M-%S}
  sweep:
    dir: outputs/multirun/paper_figure_1m/${now:%Y-%m-%d}/${now:%H-%M-%S}
    subdir: ${ddpg_job_dir:${hydra.job.override_dirname},${seed}}
  launcher:
    _target_: hydra._internal.core_plugins.basic_launcher.BasicLauncher
  sweeper:
    _target_: hydra._internal.core_plugins.basic_sweeper.BasicSweeper
    max_batch_size: null
    params:
      env: cartpole_swingup,reacher_easy,walker_walk,cheetah_run
      variant: dpg,dpg_bn,target,target_bn
      seed: 200,201,202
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
    - hydra.mode=MULTIRUN
    task:
    - env=cartpole_swingup
    - variant=target
    - seed=204
    - +experiment=paper_figure_1m
    - threads=1
  job:
    name: train
    chdir: false
    override_dirname: env=cartpole_swingup,threads=1,variant=target
    id: '0'
    num: 0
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
    cwd: /tmp/fig/frozen
    config_sources:
    - path: hydra.conf
      schema: pkg
      provider: hydra
    - path: /tmp/fig/frozen/conf
      schema: file
      provider: main
    - path: ''
      schema: structured
      provider: schema
    output_dir: /tmp/fig/frozen/outputs/multirun/paper_figure_1m/2026-12-25/16-53-34/env=cartpole_swingup,threads=1,variant=target,seed=204
    choices:
      experiment: paper_figure_1m
      preset: paper
      variant: target
      buffer: uniform
      noise: ou
      network: mlp
      agent: ddpg
      env: cartpole_swingup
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
