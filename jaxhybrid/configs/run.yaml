# `jaxhybrid run`: the paper's experiment (Huang et al., ICRA 2018), hand-shaking on COMAN, paper defaults.
# Switch task:      jaxhybrid run task=striking
# Another robot:    jaxhybrid run robot=sawyer demos=sawyer_pouring task=sawyer_pouring
# Your own files:   jaxhybrid run robot.name=myarm +robot.path=/abs/arm.xml robot.ee=tool demos=files demos.path=/abs/demos.h5 task.goals=[[0.5,0,0.3]]
# Sweep (multirun): jaxhybrid run -m optimizer.c=1,3,10 seed=0,1
defaults:
  - run_schema
  - robot: coman
  - demos: coman_teacher
  - task: handshake
  - optimizer: paper
  - nullspace: constant
  - _self_

hydra:
  callbacks:
    failed_jobs:   # a multirun with a failed job exits non-zero and lists the failed folders
      _target_: jaxhybrid.cli.FailedJobs
  run:
    dir: outputs/${run_name:${robot.name},${task.name}}/${now:%Y-%m-%d_%H-%M-%S}_${uid:}   # e.g. outputs/coman_handshake/...
  sweep:
    dir: multirun/${now:%Y-%m-%d_%H-%M-%S}_${uid:}
    subdir: ${cfg_hash:}   # a hash of the job's configuration: a re-run with the same sweep.dir skips finished jobs
  job:
    name: run   # the log file: <run folder>/run.log
    chdir: false
