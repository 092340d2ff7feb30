# `jaxhybrid random-goals`: 100 random reachable goals of the COMAN teacher, one run each
defaults:
  - run
  - _self_
num_goals: 100
goal_seed: 0
figures: false
hydra:
  callbacks:
    failed_jobs:   # a multirun with a failed job exits non-zero and lists the failed folders
      _target_: jaxhybrid.cli.FailedJobs
  job:
    name: random_goals
  run:
    dir: outputs/random_goals/${task.name}/${now:%Y-%m-%d_%H-%M-%S}_${uid:}
