# @package _global_
# The paper's hand-shaking experiment on COMAN (Huang et al., ICRA 2018): four scripted teacher
# demonstrations around one goal, adapted to the paper's two new goals, five runs of 250 updates of
# reward-weighted policy search (H = 32 rollouts each), scored against the teacher's own motion.
#   jaxhybrid run +experiment=paper_handshake
#   jaxhybrid run +experiment=paper_handshake optimizer.num_updates=20 optimizer.num_runs=1   # a short try
defaults:
  - override /robot: coman
  - override /demos: coman_teacher
  - override /task: handshake
  - override /optimizer: paper
  - override /nullspace: constant

task:
  goals:                 # the paper's two new goals (Waist frame, m)
    - [0.35, -0.2, 0.2]
    - [0.15, -0.15, 0.1]
  num_demos: 4
optimizer:
  num_runs: 5
  num_updates: 250
  num_rollouts: 32
  c: 3.0
  sigma_eps: 1.0e-4
cost:
  gamma: [0.01, 0.1, 1.0]
methods: [hybrid, theta0, joint_prior]

hydra:
  run:
    dir: outputs/paper_handshake/${now:%Y-%m-%d_%H-%M-%S}_${uid:}
