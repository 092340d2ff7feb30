# @package _global_
# The relative floor rho of the step covariances (cost.d_floor) swept on the paper's hand-shake task:
# four values x five seeds x both goals, one batched, compiled call (jaxhybrid sweep). Switch the task
# with task=striking; tabulate with experiments/paper_studies/rho_table.py or `jaxhybrid collect`.
#   jaxhybrid sweep +experiment=rho_sweep hydra.run.dir=outputs/rho_sweep/handshake
#   jaxhybrid sweep +experiment=rho_sweep task=striking hydra.run.dir=outputs/rho_sweep/striking
defaults:
  - override /robot: coman
  - override /demos: coman_teacher
  - override /task: handshake
  - override /optimizer: paper

sweep:
  d_floor: [1.0e-4, 1.0e-3, 1.0e-2, 1.0e-1]
  seeds: [0, 1, 2, 3, 4]

hydra:
  run:
    dir: outputs/rho_sweep/${task.name}/${now:%Y-%m-%d_%H-%M-%S}_${uid:}
