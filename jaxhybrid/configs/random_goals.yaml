# `jaxhybrid random-goals`: 100 random reachable goals of the COMAN teacher, one run each
defaults:
  - run
  - _self_
num_goals: 100
goal_seed: 0
figures: false
hydra:
  job:
    name: random_goals
  run:
    dir: outputs/random_goals/${task.name}/${now:%Y-%m-%d_%H-%M-%S}_${uid:}
