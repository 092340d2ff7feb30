"""jaxhybrid: hybrid probabilistic trajectory optimisation with null-space exploration, in JAX.

Implements Huang, Silvério, Rozo and Caldwell, "Hybrid Probabilistic Trajectory Optimization Using
Null-Space Exploration", ICRA 2018, as pure, jit/vmap-friendly functions. The subpackages are the
layers, each importing only those below it:

* ``jaxhybrid.primitives``: GMM (EM), GMR, DMP, probabilistic DMP, quaternion DMP; no robot, no method.
* ``jaxhybrid.kinematics``: robots from MuJoCo models, FK/Jacobian backends (chain, MJX, Pallas),
  null-space IK (eq. 6) and its parameterisations.
* ``jaxhybrid.demos``: the demonstration type, its readers and the shipped data sets.
* ``jaxhybrid.methods``: Algorithm 1 (``hybrid``), its cost, the optimisers and the method registry.
* ``jaxhybrid.app``: ``HybridPolicy``, leave-one-out evaluation, sweeps, checkpoints, rendering.
* ``jaxhybrid.paper``: the paper's application (COMAN, its teacher, the staged experiment, figures).
* ``jaxhybrid.cli``: the ``jaxhybrid`` command.

Everything a user needs is re-exported here (``import jaxhybrid as jh``).
"""

from jaxhybrid.methods.costs import CostParts
from jaxhybrid.demos import datasets
from jaxhybrid.app import evaluate
from jaxhybrid.demos.demonstrations import Demonstrations, make_demonstrations
from jaxhybrid.demos.loading import DemoSource, load_csv, load_demos, load_npz, save_hdf5, save_npz
from jaxhybrid.app.evaluate import leave_one_out
from jaxhybrid.primitives.dmp import (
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
from jaxhybrid.primitives.gmm import GMM, EMConfig, EMInfo, fit_gmm, fit_gmm_checked, init_kbins, init_kmeans_pp, log_likelihood
from jaxhybrid.primitives.gmr import GMRResult, condition  # the function gmr stays in jaxhybrid.primitives.gmr (same name as the module)
from jaxhybrid.methods.gradient import run_gradient
from jaxhybrid.methods.hybrid import (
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
from jaxhybrid.kinematics.ik import IKParams, IKResult, damped_pinv, ik_increment, ik_pass, ik_pass_batch, make_ik_params, nullspace_projector
from jaxhybrid.kinematics.nullspace import ConstantVelocity, PostureAttractor, RBFVelocity
from jaxhybrid.methods.registry import AdaptResult, MethodContext, MethodSettings, get_method, register_method, registered_methods
from jaxhybrid.primitives.pdmp import ProbDMP, fit_prob_dmp
from jaxhybrid.app.policy import DataWarning, HybridPolicy, make_kinematics, make_nullspace
from jaxhybrid.methods import axis_cone  # noqa: E402,F401
from jaxhybrid.methods.axis_cone import AxisCone
from jaxhybrid.methods import variants  # noqa: E402,F401  (registers hybrid_residual, issue 9)
from jaxhybrid.kinematics.robot import Robot, load_robot, planar_arm
from jaxhybrid.methods.search import SearchConfig, SearchParams, make_search_params, reward_weights, run_search
from jaxhybrid.methods.tracking import ReferenceTracking
from jaxhybrid.app.sharding import batch_mesh, shard_batched
from jaxhybrid.paper.coman import COMAN_GOALS, COMAN_Q_START, coman
from jaxhybrid.paper.teacher import Teacher, coman_teacher



def _version() -> str:
    """The installed distribution's version (pyproject.toml is the one place it is written)."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("jaxhybrid")
    except PackageNotFoundError:  # a source tree on sys.path, never installed: read pyproject.toml itself
        import tomllib
        from pathlib import Path

        pyproject = Path(__file__).resolve().parents[1] / "pyproject.toml"
        try:
            return str(tomllib.loads(pyproject.read_text())["project"]["version"])
        except (OSError, KeyError, tomllib.TOMLDecodeError):
            return "0+unknown"


__version__ = _version()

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
