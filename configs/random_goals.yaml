# 100 random reachable goals, one run each (python experiments/random_goals.py)
defaults:
  - config
  - _self_
num_goals: 100
goal_seed: 0
figures: false
hydra:
  run:
    dir: outputs/random_goals/${task.name}/${now:%Y-%m-%d_%H-%M-%S}
