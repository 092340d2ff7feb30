# The paper's experiment (Huang et al., ICRA 2018), hand-shaking on COMAN, paper defaults.
# Switch task:      python experiments/run.py task=striking
# Switch weighting: python experiments/run.py optimizer=pibb
# Sweep (multirun): python experiments/run.py -m optimizer.c=1,3,10 seed=0,1
defaults:
  - robot: coman
  - task: handshake
  - optimizer: paper
  - nullspace: constant
  - _self_

gradient:            # beyond the paper: Adam through the IK pass
  enabled: true
  learning_rate: 0.01
  num_steps: 250
cmaes:               # evosax CMA-ES on the same cost
  enabled: true
  sigma0: 0.01       # = sqrt(Sigma_eps)
  population: 32
cost:
  gamma: [0.01, 0.1, 1.0]   # paper
  d_floor: 0.01             # relative floor of the joint-DMP step covariance D (see costs.step_precisions)
  num_components: 4         # paper: 4-state GMMs
  cost_feedback: false      # eq. 8 as in the paper (open-loop increments)
  exact_endpoint: true      # DMP attractors placed so the 7-s rollouts end at their goals (dmp.endpoint_goal)
ik:
  feedback: true
seed: 0
figures: true

hydra:
  run:
    dir: outputs/${task.name}/${now:%Y-%m-%d_%H-%M-%S}
  sweep:
    dir: multirun/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra.job.num}
  job:
    chdir: false
