# `jaxhybrid evaluate`: leave-one-demo-out on a demonstration set, every method scored the same way.
# Default: the 15 real Sawyer pouring demonstrations shipped with the package, paper settings
# (250 updates, H = 32, 5 seeds per fold).
# On the COMAN teacher: jaxhybrid evaluate robot=coman demos=coman_teacher task=handshake task.num_demos=8
defaults:
  - run_schema
  - robot: sawyer
  - demos: sawyer_pouring
  - task: sawyer_pouring
  - optimizer: paper
  - nullspace: constant
  - _self_

figures: true

hydra:
  callbacks:
    failed_jobs:   # a multirun with a failed job exits non-zero and lists the failed folders
      _target_: jaxhybrid.cli.FailedJobs
  run:
    dir: outputs/evaluate/${demos.name}/${now:%Y-%m-%d_%H-%M-%S}_${uid:}
  sweep:
    dir: multirun/evaluate/${now:%Y-%m-%d_%H-%M-%S}_${uid:}
    subdir: ${cfg_hash:}   # a hash of the job's configuration: a re-run with the same sweep.dir skips finished jobs
  job:
    name: evaluate   # the log file: <run folder>/evaluate.log
    chdir: false
