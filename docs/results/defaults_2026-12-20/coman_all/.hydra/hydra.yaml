hydra:
  run:
    dir: /tmp/ev/coman_all
  sweep:
    dir: multirun/evaluate/${now:%Y-%m-%d_%H-%M-%S}_${uid:}
    subdir: ${cfg_hash:}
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
  env: {}
  mode: RUN
  searchpath:
  - file:///work/main/configs
  callbacks:
    failed_jobs:
      _target_: jaxhybrid.cli.FailedJobs
  output_subdir: .hydra
  overrides:
    hydra:
    - hydra.searchpath=['file:///work/main/configs']
    - hydra.run.dir=/tmp/ev/coman_all
    - hydra.mode=RUN
    task:
    - robot=coman
    - demos=coman_teacher
    - task=handshake
    - task.num_demos=8
    - optimizer.num_updates=80
    - evaluate.methods=[fusion,hybrid_residual,joint_prior,theta0,hybrid,joint_dmp0]
    - figures=false
  job:
    name: evaluate
    chdir: false
    override_dirname: demos=coman_teacher,evaluate.methods=[fusion,hybrid_residual,joint_prior,theta0,hybrid,joint_dmp0],figures=false,optimizer.num_updates=80,robot=coman,task.num_demos=8,task=handshake
    id: ???
    num: ???
    config_name: evaluate
    env_set: {}
    env_copy: []
    config:
      override_dirname:
        kv_sep: '='
        item_sep: ','
        exclude_keys: []
  runtime:
    version: 1.3.8
    version_base: '1.3'
    cwd: /work/main
    config_sources:
    - path: hydra.conf
      schema: pkg
      provider: hydra
    - path: jaxhybrid.configs
      schema: pkg
      provider: main
    - path: /work/main/configs
      schema: file
      provider: hydra.searchpath in command-line
    - path: ''
      schema: structured
      provider: schema
    output_dir: /tmp/ev/coman_all
    choices:
      nullspace: constant
      optimizer: paper
      task: handshake
      demos: coman_teacher
      robot: coman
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
