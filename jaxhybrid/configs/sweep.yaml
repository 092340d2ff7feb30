# `jaxhybrid sweep`: traced hyper-parameters swept as ONE vmapped, compiled call over all their
# combinations (the cartesian product), one result row per combination (results.csv, results.json).
#   jaxhybrid sweep sweep.c=[1,3,10] sweep.d_floor=[1e-4,1e-2] sweep.seeds=[0,1,2]
# An empty list uses the single value of the normal config (optimizer.c, optimizer.sigma_eps,
# cost.gamma, cost.d_floor, seed, task.goals). Structural settings (task, robot, nullspace, shapes)
# stay hydra groups/overrides as in `jaxhybrid run`, and a multirun (-m) over them still works.
defaults:
  - sweep_schema
  - robot: coman
  - demos: coman_teacher
  - task: handshake
  - optimizer: paper
  - nullspace: constant
  - _self_

sweep:
  c: []            # temperatures of eq. 15
  sigma_eps: []    # exploration variances (times I)
  gamma: []        # cost weights, 3 values each: [[0.01,0.1,1],[0.1,0.1,1]]
  d_floor: []      # relative floors of the step covariances
  seeds: []
  goals: []        # Cartesian goals [[x,y,z],...] (Waist frame for COMAN, m)
  batch_size: 0    # combinations per compiled call (0: all at once); set it to bound memory

hydra:
  run:
    dir: outputs/sweep/${now:%Y-%m-%d_%H-%M-%S}_${uid:}
  sweep:
    dir: multirun/${now:%Y-%m-%d_%H-%M-%S}_${uid:}
    subdir: ${cfg_hash:}   # as jaxhybrid run: a re-run with the same sweep.dir skips finished jobs
  job:
    name: sweep   # the log file: <run folder>/sweep.log
    chdir: false
