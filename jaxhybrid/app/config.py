"""The one configuration schema of the command line (typed dataclasses; hydra structured configs).

The YAML files in ``jaxhybrid/configs/`` fill these in; hydra checks every override against them,
so ``optimizer.num_rollouts=abc`` or a misspelt key is refused with the setting's dotted name.
The core library never reads configs: :mod:`jaxhybrid.cli` turns them into objects.

Groups: ``robot`` (a model file, MJCF or URDF, or a built-in name; end-effector site or body;
joint subset; start posture from a keyframe name, values, ``demos`` or ``robot``), ``demos``
(a teacher, a built-in data set or files through :class:`jaxhybrid.demos.loading.DemoSource`), ``task``
(goals, tau), ``optimizer`` (eq. 15), ``nullspace``, ``cost``, ``ik``, and the method settings.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any, Dict, List, Optional

ROBOT_PRESETS = ("coman", "sawyer", "panda", "iiwa14", "planar")


@dataclass
class RobotConfig:
    name: str = "coman"  # a preset (coman, sawyer, panda, iiwa14, planar) or any name with ``path``
    path: Optional[str] = None  # MJCF/URDF file; relative paths resolve against data_root
    ee: Optional[str] = None  # end-effector site or body name
    joints: Optional[List[str]] = None  # chain joint subset (default: all on the path to ee)
    start: Any = None  # start posture: null/"demos" (the demos' mean first posture), "robot", a keyframe name, or values
    data_root: Optional[str] = None  # folder of model files that are not shipped (e.g. ../shared/data)


@dataclass
class DemosConfig:
    kind: str = "teacher"  # teacher (the task's scripted COMAN teacher) | files (a DemoSource)
    name: str = "coman_teacher"
    # files settings (jaxhybrid.demos.loading.DemoSource)
    path: str = ""
    format: str = "auto"
    group: str = ""
    include: List[str] = field(default_factory=list)
    keys: Dict[str, str] = field(default_factory=dict)
    joint_columns: Dict[str, str] = field(default_factory=dict)
    cartesian: str = "file"
    dt: Optional[float] = None
    num_steps: Optional[int] = 700
    time_normalisation: str = "auto"
    common_duration: Optional[float] = None
    data_root: str = ""
    quat_order: Optional[str] = None  # component order of keys.quats in the file: wxyz | xyzw (required with it)
    flag_keys: Dict[str, str] = field(default_factory=dict)  # per-sample flags to load, name -> key


@dataclass
class TaskConfig:
    name: str = "handshake"
    # goals: a list of [x, y, z] (integers are valid coordinates); checked by jaxhybrid.methods.hybrid.check_goals
    goals: List[Any] = field(default_factory=lambda: [[0.35, -0.2, 0.2], [0.15, -0.15, 0.1]])
    tau: Optional[float] = 7.0  # null: the mean demonstration duration
    num_steps: int = 700
    # the scripted teacher (demos.kind=teacher): its demos scatter around demo_goal
    demo_goal: List[Any] = field(default_factory=lambda: [0.25, -0.20, 0.15])
    spread: float = 0.04
    num_demos: int = 4
    demo_seed: int = 0
    # full-pose tasks (position + hand orientation; jaxhybrid.primitives.qdmp, jaxhybrid.kinematics.pose_ik)
    orientation: bool = False
    orientation_weight: float = 0.5  # m/rad, weight of the orientation rows of the 6-D IK
    goal_quats: Optional[List[Any]] = None  # one per goal (or one for all); null: the demos' mean final one
    goal_quat_order: Optional[str] = None  # wxyz | xyzw: required with goal_quats (never guessed)
    goal_angle_tolerance_deg: float = 0.5  # a goal counts as reached within this angle (and cost.goal_tolerance)
    orientation_chart: str = "start"  # orientation DMP coordinates: start (one chart at the demos' start) | goal
    # an axis-cone constraint on the adapted pose path (jaxhybrid.methods.axis_cone): keep hand axis ``cone_axis``
    # (0 x, 1 y, 2 z) within ``cone_deg`` of its direction at the demos' start, where the demos' flag
    # ``cone_flag`` says it held (null flag: everywhere); cone_deg null: no constraint
    cone_deg: Optional[float] = None
    cone_flag: Optional[str] = None
    cone_axis: int = 2
    cone_smoothing: float = 0.02  # std of the Gaussian smoothing the flagged fraction, fraction of the duration
    cone_margin_deg: float = 1.0  # the path is held this far inside the cone (room for the IK's tracking error)


@dataclass
class OptimizerConfig:
    num_runs: int = 5
    num_updates: int = 250
    num_rollouts: int = 32
    c: float = 3.0
    sigma_eps: float = 1.0e-4
    weighting: str = "paper"
    chunk: int = 50


@dataclass
class NullspaceConfig:
    kind: str = "constant"
    num_basis: int = 5
    gain: float = 1.0


@dataclass
class CostConfig:
    gamma: List[float] = field(default_factory=lambda: [0.01, 0.1, 1.0])
    d_floor: float = 0.01
    # GMM states of both probabilistic DMPs: auto (chosen from the demos by held-out-demo likelihood) or an
    # integer; the paper's experiment (COMAN handshake/striking) uses the paper's 4 under auto
    num_components: Any = "auto"
    # the choice under auto (jaxhybrid.primitives.selection.ComponentSelection): K = 1..gmm_max_components, the
    # regularisers gmm_regs, the one-standard-error rule (or "best"); gmm_k_offset shifts the chosen K (sensitivity)
    gmm_max_components: int = 6
    gmm_regs: List[float] = field(default_factory=lambda: [1e-4, 1e-3, 1e-2])
    gmm_rule: str = "one_se"
    gmm_k_offset: int = 0
    # EM of both probabilistic DMPs (every entry point: the Python API, run, evaluate, sweep)
    em_max_iter: int = 1000
    em_tol: float = 1e-6  # on the mean log-likelihood, or float32's resolution of it
    cost_feedback: bool = False
    exact_endpoint: bool = True


@dataclass
class IKConfig:
    feedback: bool = True
    # methods that execute the IK pass (theta0, joint_prior, hybrid_residual) keep the joints within limits;
    # null (default): on, except in the paper's experiment, whose baseline is eq. 6 as published
    enforce_limits: Optional[bool] = None


@dataclass
class GradientConfig:
    enabled: bool = False  # opt-in: or name it in methods=[...]
    learning_rate: float = 0.01
    num_steps: int = 250


@dataclass
class CmaesConfig:
    enabled: bool = False  # opt-in: or name it in methods=[...]
    sigma0: float = 0.01
    population: int = 32


@dataclass
class PriorConfig:
    kind: str = "pdmp"  # joint_prior reference: pdmp | demos
    gain: float = 1.0
    branches: bool = True  # fusion and hybrid_residual try each demonstration's elbow branch (false: the mean's only)


@dataclass
class EvaluateConfig:
    methods: List[str] = field(default_factory=lambda: ["fusion", "hybrid", "theta0", "joint_prior", "joint_dmp0"])
    num_seeds: int = 5
    # full-pose tasks: fraction of samples whose hand axis ``cone_axis`` (0 x, 1 y, 2 z) lies within
    # ``cone_deg`` of the reference orientation's (the mean of the demos' first samples); null: not scored
    cone_deg: Optional[float] = None
    cone_axis: int = 2


@dataclass
class RunConfig:
    robot: RobotConfig = field(default_factory=RobotConfig)
    demos: DemosConfig = field(default_factory=DemosConfig)
    task: TaskConfig = field(default_factory=TaskConfig)
    optimizer: OptimizerConfig = field(default_factory=OptimizerConfig)
    nullspace: NullspaceConfig = field(default_factory=NullspaceConfig)
    cost: CostConfig = field(default_factory=CostConfig)
    ik: IKConfig = field(default_factory=IKConfig)
    gradient: GradientConfig = field(default_factory=GradientConfig)
    cmaes: CmaesConfig = field(default_factory=CmaesConfig)
    prior: PriorConfig = field(default_factory=PriorConfig)
    evaluate: EvaluateConfig = field(default_factory=EvaluateConfig)
    # the paper's hybrid and theta = 0, and the recommended method (fusion); add gradient/cmaes to run them
    methods: List[str] = field(default_factory=lambda: ["hybrid", "theta0", "fusion"])
    kinematics: str = "chain"
    seed: int = 0
    figures: bool = True
    media: bool = True  # the run's video (MP4/GIF, when offscreen GL works) and 3-D hand-path figure
    num_goals: int = 100  # random-goals only
    goal_seed: int = 0  # random-goals only
    quiet: bool = False  # no progress bars, and only warnings on the console (the run log keeps everything)
    compile_cache: Optional[str] = None  # JAX's compilation cache: a folder, "off", or null ($JAXHYBRID_CACHE_DIR, else ~/.cache/jaxhybrid/jax)


def defaults() -> dict:
    """The schema's defaults as a plain nested dict (the paper's hand-shake experiment)."""
    return dataclasses.asdict(RunConfig())


def register() -> None:
    """Register the schema with hydra's ConfigStore (as ``run_schema``)."""
    from hydra.core.config_store import ConfigStore

    ConfigStore.instance().store(name="run_schema", node=RunConfig)
