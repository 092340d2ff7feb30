robot:
  name: sawyer
  path: null
  ee: right_hand
  joints: null
  start: demos
  data_root: null
demos:
  kind: files
  name: sawyer_pouring
  path: pkg://jaxhybrid.data.sawyer_pouring/sawyer_pouring.hdf5
  format: hdf5
  group: participants
  include: []
  keys:
    time: t
    joints: q
    quats: ee_quat_xyzw
  joint_columns: {}
  cartesian: fk
  dt: null
  num_steps: 200
  time_normalisation: auto
  common_duration: null
  data_root: ''
  quat_order: xyzw
  flag_keys:
    upright: constraints[0]
    over_target: constraints[1]
    planar_z: constraints[2]
task:
  name: sawyer_pouring
  goals:
  - - 0.7
    - -0.37
    - -0.05
  tau: null
  num_steps: 200
  demo_goal:
  - 0.25
  - -0.2
  - 0.15
  spread: 0.04
  num_demos: 4
  demo_seed: 0
  orientation: false
  orientation_weight: 0.5
  goal_quats: null
  goal_quat_order: null
  goal_angle_tolerance_deg: 0.5
  orientation_chart: start
  cone_deg: null
  cone_flag: null
  cone_axis: 2
  cone_smoothing: 0.02
  cone_margin_deg: 1.0
optimizer:
  num_runs: 5
  num_updates: 250
  num_rollouts: 32
  c: 3.0
  sigma_eps: 0.0001
  weighting: paper
  chunk: 50
nullspace:
  kind: constant
  num_basis: 5
  gain: 1.0
cost:
  gamma:
  - 0.01
  - 0.1
  - 1.0
  d_floor: 0.01
  num_components: auto
  gmm_max_components: 6
  gmm_regs:
  - 0.0001
  - 0.001
  - 0.01
  gmm_rule: one_se
  gmm_k_offset: 0
  em_max_iter: 1000
  em_tol: 1.0e-06
  cost_feedback: false
  exact_endpoint: true
ik:
  feedback: true
  enforce_limits: null
gradient:
  enabled: false
  learning_rate: 0.01
  num_steps: 250
cmaes:
  enabled: false
  sigma0: 0.01
  population: 32
prior:
  kind: pdmp
  gain: 1.0
  branches: true
evaluate:
  methods:
  - fusion
  - hybrid_residual
  - joint_prior
  - theta0
  - hybrid
  - joint_dmp0
  num_seeds: 5
  cone_deg: null
  cone_axis: 2
methods:
- hybrid
- theta0
- fusion
kinematics: chain
seed: 0
figures: false
media: true
num_goals: 100
goal_seed: 0
quiet: false
compile_cache: null
