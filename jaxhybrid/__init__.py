"""jaxhybrid: hybrid probabilistic trajectory optimisation with null-space exploration, in JAX.

Implements Huang, Silvério, Rozo and Caldwell, "Hybrid Probabilistic Trajectory Optimization Using
Null-Space Exploration", ICRA 2018, as pure, jit/vmap-friendly functions. One module per concept:
``gmm`` (EM), ``gmr``, ``dmp``, ``pdmp`` (probabilistic DMP), ``demos``, ``robot`` / ``kinematics`` /
``mjx_kinematics``, ``ik``, ``nullspace``, ``costs``, ``hybrid`` (Algorithm 1), ``search`` (eq. 15),
``gradient``, ``cmaes``, ``sharding``. The paper's application (COMAN, teacher, experiment, figures)
is the subpackage ``jaxhybrid.paper``.
"""

from jaxhybrid.costs import CostParts
from jaxhybrid import datasets, evaluate
from jaxhybrid.demos import DemoSource, Demonstrations, load_csv, load_demos, load_npz, make_demonstrations, save_hdf5, save_npz
from jaxhybrid.evaluate import leave_one_out
from jaxhybrid.dmp import (
    AffineRollout,
    DMPParams,
    affine_rollout,
    apply_affine,
    endpoint_goal,
    extract_forcing,
    make_dmp_params,
    phase,
    rollout,
)
from jaxhybrid.errors import (EmptyComponentWarning, GoalNotReachedWarning, InvalidInputError, JaxHybridError, ModelError,
                              UnknownNameError)
from jaxhybrid.gmm import GMM, EMConfig, EMInfo, fit_gmm, fit_gmm_checked, init_kbins, init_kmeans_pp, log_likelihood
from jaxhybrid.gmr import GMRResult, condition  # the function gmr stays in jaxhybrid.gmr (same name as the module)
from jaxhybrid.gradient import run_gradient
from jaxhybrid.hybrid import (
    HybridConfig,
    HybridModel,
    HybridParams,
    HybridProblem,
    RolloutResult,
    batch_cost,
    baseline,
    evaluate_rollout,
    fit_model,
    make_hybrid_params,
    make_problem,
)
from jaxhybrid.ik import IKParams, IKResult, damped_pinv, ik_increment, ik_pass, ik_pass_batch, make_ik_params, nullspace_projector
from jaxhybrid.nullspace import ConstantVelocity, PostureAttractor, RBFVelocity
from jaxhybrid.methods import AdaptResult, MethodContext, MethodSettings, get_method, register_method, registered_methods
from jaxhybrid.pdmp import ProbDMP, fit_prob_dmp
from jaxhybrid.policy import DataWarning, HybridPolicy, make_kinematics, make_nullspace
from jaxhybrid import axis_cone  # noqa: E402,F401
from jaxhybrid.axis_cone import AxisCone
from jaxhybrid import variants  # noqa: E402,F401  (registers hybrid_residual, issue 9)
from jaxhybrid.robot import Robot, load_robot, planar_arm
from jaxhybrid.search import SearchConfig, SearchParams, make_search_params, reward_weights, run_search
from jaxhybrid.tracking import ReferenceTracking
from jaxhybrid.sharding import batch_mesh, shard_batched
from jaxhybrid.paper.coman import COMAN_GOALS, COMAN_Q_START, coman
from jaxhybrid.paper.teacher import Teacher, coman_teacher

__version__ = "0.1.0"

__all__ = [
    "DemoSource", "datasets", "evaluate", "leave_one_out", "load_demos", "save_hdf5",
    "AdaptResult", "AxisCone", "axis_cone", "DataWarning", "EmptyComponentWarning", "GoalNotReachedWarning", "HybridPolicy", "MethodContext", "MethodSettings", "get_method", "make_kinematics",
    "make_nullspace", "register_method", "registered_methods", "ReferenceTracking",
    "COMAN_GOALS", "COMAN_Q_START", "AffineRollout", "ConstantVelocity", "CostParts", "DMPParams", "Demonstrations", "EMConfig",
    "EMInfo", "GMM", "GMRResult", "HybridConfig", "HybridModel", "HybridParams", "HybridProblem", "IKParams",
    "IKResult", "InvalidInputError", "JaxHybridError", "ModelError", "PostureAttractor", "ProbDMP", "RBFVelocity",
    "Robot", "RolloutResult", "SearchConfig", "SearchParams", "Teacher", "UnknownNameError", "affine_rollout",
    "apply_affine", "baseline", "batch_cost", "batch_mesh", "coman", "coman_teacher", "condition", "damped_pinv",
    "endpoint_goal", "evaluate_rollout", "extract_forcing", "fit_gmm", "fit_gmm_checked", "fit_model",
    "fit_prob_dmp", "ik_increment", "ik_pass", "ik_pass_batch", "init_kbins", "init_kmeans_pp",
    "load_csv", "load_npz", "load_robot", "log_likelihood", "make_demonstrations", "make_dmp_params",
    "make_hybrid_params", "make_ik_params", "make_problem", "make_search_params", "nullspace_projector", "phase",
    "planar_arm", "reward_weights", "rollout", "run_gradient", "run_search", "save_npz", "shard_batched",
]
