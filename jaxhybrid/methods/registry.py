"""Methods as a registry: every way of turning a fitted model and a new goal into a joint trajectory.

A method is one registered function ``fn(ctx, model, problem, key) -> AdaptResult`` for a single
problem; the caller jits it and vmaps it over seeds, goals and folds (all leading axes of
``model``/``problem``/``key``). Every method returns the same :class:`AdaptResult`, so every method
is scored the same way. Built in:

* ``hybrid`` -- the paper (Algorithm 1, eq. 15): reward-weighted search over theta; the executed
  trajectory is the joint DMP rolled out towards g_q*(theta*).
* ``theta0`` -- the paper's baseline: IK along the adapted Cartesian DMP with no null-space motion
  (theta = 0); the IK pass is executed.
* ``joint_prior`` -- closed-loop IK along the same path with the null-space velocity
  ``q_ref'(t) + k (q_ref(t) - q)`` (:mod:`jaxhybrid.methods.tracking`); ``q_ref`` is the joint probabilistic
  DMP's mean rollout from the start posture towards the mean demonstrated final posture
  (``prior="pdmp"``) or the mean of the demonstrations (``prior="demos"``); no search.
* ``joint_dmp0`` -- the joint DMP towards g_q*(0), i.e. the hybrid before any update.
* ``gradient`` -- Adam (optax) through the IK pass on the same cost.
* ``cmaes`` -- CMA-ES (evosax) on the same cost.

Register a new one with :func:`register_method`. Static settings of all methods are one frozen
:class:`MethodSettings`; unknown names raise an error listing the registered methods.
"""

from __future__ import annotations

import dataclasses
from typing import Any, Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import optax

from jaxhybrid.methods import hybrid
from jaxhybrid.methods.costs import CostParts
from jaxhybrid.errors import InvalidInputError, UnknownNameError
from jaxhybrid.methods.gradient import run_gradient
from jaxhybrid.methods.search import SearchConfig, SearchParams, run_search
from jaxhybrid.methods.tracking import ReferenceTracking

_PRIORS = ("pdmp", "demos")


@dataclasses.dataclass(frozen=True)
class MethodSettings:
    """Static settings of the registered methods (hashable; one object serves all of them).

    Attributes:
        num_updates: search updates / gradient steps / CMA-ES generations (paper: 250).
        num_rollouts: H rollouts per update (and the CMA-ES population).
        c: temperature of eq. 15 (paper: 3).
        sigma_eps: exploration variance Sigma_eps = sigma_eps I (paper: 1e-4).
        weighting: ``"paper"`` (eq. 15) or ``"pibb"``.
        prior: reference of ``joint_prior``: ``"pdmp"`` or ``"demos"``.
        prior_gain: its tracking gain k (1/s), >= 0.
        learning_rate: Adam step of ``gradient``.
        cmaes_sigma0: initial step size of ``cmaes`` (default sqrt(1e-4)).
        branches: ``fusion`` and ``hybrid_residual`` try every demonstrated final posture's branch and keep
            the most likely one (``False``: only their mean; ``hybrid_residual`` then starts from ``joint_prior``).
    """

    num_updates: int = 250
    num_rollouts: int = 32
    c: float = 3.0
    sigma_eps: float = 1e-4
    weighting: str = "paper"
    prior: str = "pdmp"
    prior_gain: float = 1.0
    learning_rate: float = 0.01
    cmaes_sigma0: float = 0.01
    branches: bool = True

    def __post_init__(self):
        for name in ("num_updates", "num_rollouts"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 1:
                raise InvalidInputError(f"method.{name}", f"must be a positive integer, got {v!r}")
        for name, allow_zero in (("c", False), ("sigma_eps", False), ("prior_gain", True), ("learning_rate", False),
                                 ("cmaes_sigma0", False)):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float, np.floating, np.integer)) or not np.isfinite(v) \
                    or v < 0 or (v == 0 and not allow_zero) or v > float(np.finfo(np.float32).max):  # traced as float32
                raise InvalidInputError(f"method.{name}", f"must be a {'non-negative' if allow_zero else 'positive'} number "
                                                          f"within float32 (<= 3.4e38), got {v!r}")
        if not isinstance(self.branches, (bool, np.bool_)):
            raise InvalidInputError("method.branches", f"must be true or false, got {self.branches!r}")
        if self.weighting not in ("paper", "pibb"):
            raise InvalidInputError("method.weighting", f"must be 'paper' or 'pibb', got {self.weighting!r}")
        if self.prior not in _PRIORS:
            raise InvalidInputError("method.prior", f"must be one of {_PRIORS}, got {self.prior!r}")


#: The numeric settings a jitted method receives as traced arguments (never baked into the program).
TRACED_SETTINGS = ("c", "sigma_eps", "prior_gain", "learning_rate")


def program_settings(settings: MethodSettings) -> MethodSettings:
    """``settings`` with its :data:`TRACED_SETTINGS` replaced by placeholders: the part of the settings
    that decides the compiled program (two settings that differ only in c or sigma_eps share it)."""
    return dataclasses.replace(settings, **{k: 1.0 for k in TRACED_SETTINGS})


@dataclasses.dataclass(frozen=True, eq=False)
class MethodContext:
    """What a method needs besides the model and the problem.

    A pytree: passed through ``jax.jit`` as an argument, the kinematics constants, the cost
    parameters and the numeric settings (:data:`TRACED_SETTINGS`) are traced inputs, so another
    robot of the same joint layout, another gamma or another c runs the same compiled program. The
    null-space class, the :class:`~jaxhybrid.methods.hybrid.HybridConfig` and the rest of the settings are
    static. Methods read the numbers with :meth:`number`.
    """

    kin: object
    nullspace: object
    params: hybrid.HybridParams
    config: hybrid.HybridConfig
    settings: MethodSettings
    numbers: Any = None  # traced copies of TRACED_SETTINGS (set when the context is a jit argument)

    def number(self, name: str):
        """The numeric setting ``name`` (traced inside a jit that took this context as an argument)."""
        if self.numbers is not None:
            return self.numbers[name]
        return getattr(self.settings, name)


def _flatten_context(ctx: MethodContext):
    numbers = ctx.numbers
    if numbers is None:
        numbers = {k: np.asarray(float(getattr(ctx.settings, k)), np.float32) for k in TRACED_SETTINGS}
    return (ctx.kin, ctx.params, numbers), (ctx.nullspace, ctx.config, program_settings(ctx.settings))


def _unflatten_context(aux, children):
    kin, params, numbers = children
    nullspace, config, settings = aux
    return MethodContext(kin, nullspace, params, config, settings, numbers)


jax.tree_util.register_pytree_node(MethodContext, _flatten_context, _unflatten_context)


class AdaptResult(NamedTuple):
    """One adapted trajectory, the same for every method (leading axes added by vmap).

    Attributes:
        q: (N, D) executed joint trajectory.
        ee: (N, 3) its hand path (fk).
        path: (N, 3) the adapted Cartesian DMP the method was asked to follow.
        ik_q: (N, D) the IK pass at the method's theta (for IK-executed methods, = q).
        theta: (P,) null-space parameters found (zeros for methods without search).
        goal_error: () |ee[-1] - goal| (m).
        path_rms: () RMS distance between ee and path (m).
        limit_violation: () largest distance beyond a joint limit (rad) over the executed trajectory.
        num_beyond_limits: () samples of q with some joint beyond its limits.
        cost: hybrid cost parts at theta (eq. 14), with the method's null-space motion.
        initial_cost: () J at theta = 0.
        trace: (U,) cost of the current theta per update (methods without search: (1,)).
        min_sigma: () smallest singular value of the task Jacobian met.
        reached: () bool, ``goal_error <= config.goal_tolerance`` (:class:`~jaxhybrid.methods.hybrid.HybridConfig`,
            default 1 mm). An unreachable goal gives a finite result with ``reached = False``;
            :meth:`~jaxhybrid.app.policy.HybridPolicy.adapt` then warns (``GoalNotReachedWarning``). ``None``
            from a method that does not set it (``adapt`` fills it in from ``goal_error``). Full-pose
            tasks also need the final orientation within ``config.goal_angle_tolerance_deg``.
        ee_quat: (N, 4) executed hand orientations, wxyz (full-pose tasks; else ``None``).
        goal_angle_error: () angle (rad) between the final hand orientation and the goal's.
        path_angle_rms: () RMS angle (rad) between the executed and the adapted path orientations.
        goal_quat: (4,) the goal orientation used (wxyz).
        trace_parts: (U, 3) the unweighted J_e, J_l, J_s of the current theta per update (``hybrid``;
            ``None`` for methods that do not record them).
    """

    q: jax.Array
    ee: jax.Array
    path: jax.Array
    ik_q: jax.Array
    theta: jax.Array
    goal_error: jax.Array
    path_rms: jax.Array
    limit_violation: jax.Array
    num_beyond_limits: jax.Array
    cost: CostParts
    initial_cost: jax.Array
    trace: jax.Array
    min_sigma: jax.Array
    reached: Any = None
    ee_quat: Any = None
    goal_angle_error: Any = None
    path_angle_rms: Any = None
    goal_quat: Any = None
    trace_parts: Any = None


MethodFn = Callable[[MethodContext, hybrid.HybridModel, hybrid.HybridProblem, jax.Array], AdaptResult]
_REGISTRY: dict[str, MethodFn] = {}


def register_method(name: str, fn: MethodFn | None = None):
    """Register ``fn`` under ``name`` (usable as a decorator). Re-registering a name replaces it."""
    if not isinstance(name, str) or not name.isidentifier():
        raise InvalidInputError("name", f"a method name must be an identifier, got {name!r}")

    def deco(f):
        _REGISTRY[name] = f
        return f

    return deco(fn) if fn is not None else deco


def registered_methods() -> tuple[str, ...]:
    """Names of the registered methods, in registration order."""
    return tuple(_REGISTRY)


def get_method(name: str) -> MethodFn:
    """The method registered as ``name``; an unknown name lists the registered ones."""
    if name not in _REGISTRY:
        raise UnknownNameError("method", name, registered_methods())
    return _REGISTRY[name]


# ------------------------------------------------------------------ helpers shared by the methods


def _from_rollout(res: hybrid.RolloutResult, problem, theta, initial_cost, trace) -> AdaptResult:
    """A method that executes the joint DMP towards g_q*(theta)."""
    ik_q = res.ik_q if res.ik_q is not None else jnp.zeros_like(res.q)
    return AdaptResult(q=res.q, ee=res.ee, path=problem.path, ik_q=ik_q, theta=theta, goal_error=res.goal_error,
                       path_rms=res.cartesian_rms, limit_violation=res.limit_violation,
                       num_beyond_limits=res.num_beyond_limits, cost=res.cost, initial_cost=initial_cost,
                       trace=trace, min_sigma=res.min_sigma, reached=res.reached, ee_quat=res.ee_quat,
                       goal_angle_error=res.angle_error, path_angle_rms=res.path_angle_rms,
                       goal_quat=problem.goal_quat)


def _from_ik(base: hybrid.BaselineResult, problem, theta) -> AdaptResult:
    """A method that executes the IK pass itself."""
    return AdaptResult(q=base.q, ee=base.ee, path=problem.path, ik_q=base.q, theta=theta, goal_error=base.goal_error,
                       path_rms=base.cartesian_rms, limit_violation=base.limit_violation,
                       num_beyond_limits=base.num_beyond_limits, cost=base.cost, initial_cost=base.cost.total,
                       trace=base.cost.total[None], min_sigma=base.min_sigma, reached=base.reached,
                       ee_quat=base.ee_quat, goal_angle_error=base.angle_error, path_angle_rms=base.path_angle_rms,
                       goal_quat=problem.goal_quat)


def search_params(ctx: MethodContext, dtype) -> SearchParams:
    """The eq.-15 :class:`~jaxhybrid.methods.search.SearchParams` of ``ctx`` (c and Sigma_eps = sigma_eps I, traced
    when ``ctx`` is a jit argument; :class:`MethodSettings` validated them when it was built)."""
    num = ctx.nullspace.num_params
    c, sig = ctx.number("c"), ctx.number("sigma_eps")
    return SearchParams(c=jnp.asarray(c, dtype), noise_chol=jnp.sqrt(jnp.asarray(sig, dtype)) * jnp.eye(num, dtype=dtype))


def _zeros(ctx: MethodContext, model) -> jax.Array:
    return jnp.zeros((ctx.nullspace.num_params,), model.q_start.dtype)


def _rollout(ctx, model, problem, theta, store_ik=True):
    return hybrid.evaluate_rollout(ctx.kin, model, problem, theta, ctx.nullspace, ctx.params, ctx.config, store_ik=store_ik)


def joint_reference(model: hybrid.HybridModel, problem: hybrid.HybridProblem, prior: str,
                    config: hybrid.HybridConfig = hybrid.HybridConfig()) -> jax.Array:
    """(N, D) the ``joint_prior`` reference: the joint pDMP's mean rollout from the problem's start
    towards the mean demonstrated final posture (``"pdmp"``), or the demos' mean (``"demos"``)."""
    if prior == "demos":
        return model.q_demo_mean
    return hybrid._towards(model.joint_affine, problem.q_start, model.q_final_mean, config.exact_endpoint)


def tracking_nullspace(ctx: MethodContext, model, problem, inner=None) -> ReferenceTracking:
    """The reference-tracking null-space motion of ``joint_prior`` (``inner``: a residual on top)."""
    dtype = model.q_start.dtype
    return ReferenceTracking(q_ref=joint_reference(model, problem, ctx.settings.prior, ctx.config),
                             phase=model.joint.phase, gain=jnp.asarray(ctx.number("prior_gain"), dtype),
                             dt=model.joint.params.dt, inner=inner)


# ------------------------------------------------------------------ the built-in methods


@register_method("hybrid")
def hybrid_search(ctx: MethodContext, model, problem, key) -> AdaptResult:
    """The paper: eq.-15 reward-weighted search from theta = 0, all H rollouts of an update in one call."""
    s = ctx.settings
    theta0 = _zeros(ctx, model)
    sparams = search_params(ctx, theta0.dtype)
    cost = lambda th: hybrid.batch_cost_parts(ctx.kin, model, problem, th, ctx.nullspace, ctx.params, ctx.config)  # noqa: E731
    theta, trace = run_search(key, cost, theta0, sparams, SearchConfig(s.num_rollouts, s.num_updates, s.weighting))
    res = _from_rollout(_rollout(ctx, model, problem, theta), problem, theta, trace.cost[0], trace.cost)
    return res._replace(trace_parts=trace.parts)


@register_method("theta0")
def theta_zero(ctx: MethodContext, model, problem, key) -> AdaptResult:
    """The paper's baseline: Cartesian-only imitation, the IK pass with theta = 0 executed."""
    del key
    base = hybrid.baseline(ctx.kin, model, problem, ctx.nullspace, ctx.params, ctx.config)
    return _from_ik(base, problem, _zeros(ctx, model))


@register_method("joint_prior")
def joint_prior(ctx: MethodContext, model, problem, key) -> AdaptResult:
    """Closed-loop IK along the adapted path, null-space tracking of the joint reference; no search."""
    del key
    ns = tracking_nullspace(ctx, model, problem)
    theta = jnp.zeros((0,), model.q_start.dtype)
    base = hybrid.baseline(ctx.kin, model, problem, ns, ctx.params, ctx.config, theta=theta)
    return _from_ik(base, problem, _zeros(ctx, model))


@register_method("joint_dmp0")
def joint_dmp_theta0(ctx: MethodContext, model, problem, key) -> AdaptResult:
    """The joint DMP rolled out towards g_q*(0): the hybrid before any search update."""
    del key
    theta = _zeros(ctx, model)
    res = _rollout(ctx, model, problem, theta)
    return _from_rollout(res, problem, theta, res.cost.total, res.cost.total[None])


@register_method("gradient")
def gradient(ctx: MethodContext, model, problem, key) -> AdaptResult:
    """Adam (optax) on J through the IK pass (differentiable with both kinematics backends)."""
    del key
    s = ctx.settings
    cost = lambda th: _rollout(ctx, model, problem, th, store_ik=False).cost.total  # noqa: E731
    theta, trace = run_gradient(cost, _zeros(ctx, model), optax.adam(ctx.number("learning_rate")), s.num_updates)
    return _from_rollout(_rollout(ctx, model, problem, theta), problem, theta, trace.cost[0], trace.cost)


@register_method("cmaes")
def cmaes(ctx: MethodContext, model, problem, key) -> AdaptResult:
    """CMA-ES (evosax) on J, the population evaluated in one batched call per generation."""
    from jaxhybrid.methods.cmaes import run_cmaes

    s = ctx.settings
    cost = lambda th: hybrid.batch_cost(ctx.kin, model, problem, th, ctx.nullspace, ctx.params, ctx.config)  # noqa: E731
    theta0 = _zeros(ctx, model)
    theta, trace = run_cmaes(key, cost, theta0, sigma0=s.cmaes_sigma0, population_size=s.num_rollouts,
                             num_generations=s.num_updates)
    theta = theta.astype(theta0.dtype)
    return _from_rollout(_rollout(ctx, model, problem, theta), problem, theta, trace.cost[0], trace.cost)


@register_method("fusion")
def fusion(ctx: MethodContext, model, problem, key) -> AdaptResult:
    """Both probabilistic DMPs fused by their uncertainty, branch-aware joint goals, limits enforced
    (:mod:`jaxhybrid.methods.fusion`); no search."""
    from jaxhybrid.methods import costs as _costs
    from jaxhybrid.methods import fusion as _fusion

    del key
    q, goal, _, _ = _fusion.fuse(ctx.kin, model, problem, ctx.config, branches=ctx.settings.branches)
    hand = hybrid.hand_scores(ctx.kin, problem, q, ctx.config)
    viol, num_beyond = hybrid._limit_scores(q, model.lower, model.upper)
    mu_q = hybrid._towards(model.joint_affine, problem.q_start, goal, ctx.config.exact_endpoint)
    parts = _costs.hybrid_cost(ctx.params.gamma, _costs.mismatch_cost(jnp.diff(mu_q, axis=0), jnp.diff(q, axis=0),
                                                                      model.precisions[1:]),
                               _costs.joint_limit_cost(q, model.lower, model.upper), _costs.smoothness_cost(q))
    jac = jax.vmap(_fusion._position_kin(ctx.kin).jacobian)(q)
    min_sigma = jnp.sqrt(jnp.maximum(jnp.min(jnp.linalg.eigvalsh(jac @ jnp.swapaxes(jac, -1, -2))), 0.0))
    finite = jnp.all(jnp.isfinite(q)) & jnp.all(jnp.isfinite(problem.goal))
    return AdaptResult(q=q, ee=hand.ee, path=problem.path, ik_q=q, theta=_zeros(ctx, model), goal_error=hand.goal_error,
                       path_rms=hand.cartesian_rms, limit_violation=viol, num_beyond_limits=num_beyond, cost=parts,
                       initial_cost=parts.total, trace=parts.total[None], min_sigma=min_sigma,
                       reached=hand.reached & finite, ee_quat=hand.ee_quat, goal_angle_error=hand.angle_error,
                       path_angle_rms=hand.path_angle_rms, goal_quat=problem.goal_quat)
