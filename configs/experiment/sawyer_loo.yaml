# @package _global_
# Leave-one-demo-out on the 15 real Sawyer pouring demonstrations shipped with the package: each
# demonstration in turn is held out, the model is fitted on the others and every method adapts to the
# held-out end point; scored against the held-out motion (joint RMS, goal error, limits), 5 seeds per fold.
#   jaxhybrid evaluate +experiment=sawyer_loo
#   jaxhybrid evaluate +experiment=sawyer_loo optimizer.num_updates=50 evaluate.num_seeds=1   # a short try
defaults:
  - override /robot: sawyer
  - override /demos: sawyer_pouring
  - override /task: sawyer_pouring
  - override /optimizer: paper
  - override /nullspace: constant

optimizer:
  num_updates: 250
  num_rollouts: 32
evaluate:
  methods: [hybrid, theta0, joint_prior, joint_dmp0]
  num_seeds: 5
figures: true

hydra:
  run:
    dir: outputs/sawyer_loo/${now:%Y-%m-%d_%H-%M-%S}_${uid:}
