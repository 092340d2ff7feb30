"""Improved hybrid variants beside the paper-faithful ``hybrid``.

``hybrid_residual`` -- reward-weighted search over a *residual* null-space motion on top of the
``joint_prior`` reference tracking, scored on the trajectory that is actually executed:

* **Residual parameterisation.** The null-space velocity of step n is
  ``q_ref'(t_n) + k (q_ref(t_{n-1}) - q) + R(theta, t_n) + L(q)``: the ``joint_prior`` tracking of
  the joint pDMP's mean rollout (:mod:`jaxhybrid.methods.tracking`), a residual ``R`` = normalised radial
  basis functions over *normalised time* (``num_basis`` per joint, so the residual acts evenly over
  the movement, unlike the DMP phase which crowds the end), and the limit guard ``L``. With
  ``theta = 0``, ``limit_gain = 0`` and ``branches`` off the IK pass is exactly ``joint_prior``'s.
* **Executed-pass cost.** The IK pass at theta is executed (the hand then reaches the goal with the
  closed-loop IK's accuracy), and it is what the cost scores:
  ``J = J_e / J_e(0) + w_l J_l / J_l(0) + w_s J_s / J_s(0)``. ``J_e`` compares the executed pass
  with a joint reference: ``mismatch="position"`` (default) the squared distance of the postures,
  ``mismatch="steps"`` the covariance-weighted mismatch of the joint steps (eq. 11 on the executed
  steps, with the joint DMP's precisions). The reference is the joint pDMP's mean rollout towards
  the mean demonstrated final posture (``reference="prior"``, default, the one ``joint_prior``
  tracks) or towards the IK pass's own final posture (``"endpoint"``, the paper's g_q*).
  ``J_l`` is eq. 12 and ``J_s`` eq. 13 on the executed pass. Each part is divided by its value at
  ``theta = 0``, so the parts are balanced and the cost is unit-free.
* **Scale-free weighting.** PI^BB (``weighting="pibb"``): ``w_h ~ exp(-h (J_h - min J) / (max J -
  min J))`` with ``h = temperature``, so the effective sample size does not depend on the cost's
  units (eq. 15, ``weighting="paper"``, is kept for the ablation). Exploration ``sigma`` (rad/s
  of residual velocity) decays by ``sigma_decay`` per update.
* **Joint limits enforced.** Rollouts with any sample beyond a limit are infeasible (weight 0;
  ``limits="penalty"`` only penalises them through ``J_l``), and the limit guard ``L`` -- a
  null-space velocity ``limit_gain * (margin - distance to the limit)`` inside a ``margin`` of
  a limit, pointing away from it -- keeps the IK pass out of them in the first place.
* **Elitism.** The returned theta is the best *mean* met over the updates (``theta = 0`` is the
  first one), so the variant's cost never exceeds that of its own ``theta = 0`` pass
  (``elitist=False``: the last mean).
* **Branch-aware start** (``method.branches``, default on, position tasks). The tracked reference is
  not only ``joint_prior``'s (towards the mean demonstrated final posture): every training
  demonstration's final posture, moved onto the goal, gives a candidate reference, each candidate's
  ``theta = 0`` pass is executed in one vmapped call, and the most likely one that reaches the goal
  is kept (the score of ``fusion``'s branches, :func:`jaxhybrid.methods.fusion.pick_branch`); the
  search then runs around it. ``method.branches=false``: ``theta = 0`` is exactly ``joint_prior``.

Register other settings with :func:`register_variant` (ablations do so under their own names).
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxhybrid.methods import costs as _costs
from jaxhybrid.methods import fusion as _fusion
from jaxhybrid.methods import hybrid
from jaxhybrid.errors import InvalidInputError
from jaxhybrid.methods.registry import AdaptResult, joint_reference, register_method
from jaxhybrid.kinematics.nullspace import RBFVelocity
from jaxhybrid.methods.search import effective_sample_size, reward_weights
from jaxhybrid.methods.tracking import ReferenceTracking

WEIGHTINGS = ("pibb", "paper")
REFERENCES = ("endpoint", "prior")
MISMATCHES = ("position", "steps")
LIMITS = ("enforce", "penalty")


@dataclasses.dataclass(frozen=True)
class ResidualSettings:
    """Settings of ``hybrid_residual`` (hashable, validated; errors name the field).

    Attributes:
        num_updates, num_rollouts: search updates and rollouts H per update.
        sigma: exploration standard deviation of the residual weights (rad/s), > 0.
        sigma_decay: factor on sigma per update, in (0, 1].
        temperature: h of PI^BB (or c of eq. 15 with ``weighting="paper"``), > 0.
        num_basis: residual basis functions per joint (>= 1), over normalised time.
        limit_gain: gain of the limit guard (1/s), >= 0; limit_margin: its margin (rad), > 0.
        w_limits, w_smooth: weights of the normalised J_l and J_s (>= 0); J_e's is 1.
        weighting: ``"pibb"`` | ``"paper"``; reference: ``"endpoint"`` | ``"prior"``;
        limits: ``"enforce"`` | ``"penalty"``; residual: search at all (False: theta = 0 only);
        elitist: return the best mean met.
    """

    num_updates: int = 250
    num_rollouts: int = 32
    sigma: float = 0.05
    sigma_decay: float = 0.99
    temperature: float = 10.0
    num_basis: int = 5
    limit_gain: float = 2.0
    limit_margin: float = 0.05
    w_limits: float = 0.1
    w_smooth: float = 0.1
    weighting: str = "pibb"
    reference: str = "prior"
    mismatch: str = "position"
    limits: str = "enforce"
    residual: bool = True
    elitist: bool = True

    def __post_init__(self):
        for name in ("num_updates", "num_rollouts", "num_basis"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 1:
                raise InvalidInputError(f"variant.{name}", f"must be a positive integer, got {v!r}")
        for name, allow_zero in (("sigma", False), ("temperature", False), ("limit_margin", False),
                                 ("limit_gain", True), ("w_limits", True), ("w_smooth", True)):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float, np.floating, np.integer)) or not np.isfinite(v) \
                    or v < 0 or (v == 0 and not allow_zero):
                kind = "non-negative" if allow_zero else "positive"
                raise InvalidInputError(f"variant.{name}", f"must be a finite {kind} number, got {v!r}")
        v = self.sigma_decay
        if isinstance(v, bool) or not isinstance(v, (int, float, np.floating)) or not (0 < v <= 1):
            raise InvalidInputError("variant.sigma_decay", f"must be in (0, 1], got {v!r}")
        for name, allowed in (("weighting", WEIGHTINGS), ("reference", REFERENCES), ("mismatch", MISMATCHES),
                              ("limits", LIMITS)):
            if getattr(self, name) not in allowed:
                raise InvalidInputError(f"variant.{name}", f"must be one of {allowed}, got {getattr(self, name)!r}")
        for name in ("residual", "elitist"):
            if not isinstance(getattr(self, name), bool):
                raise InvalidInputError(f"variant.{name}", f"must be True or False, got {getattr(self, name)!r}")


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class LimitGuard:
    """A null-space motion plus a push away from the joint limits inside ``margin`` of them."""

    base: ReferenceTracking
    lower: jax.Array
    upper: jax.Array
    gain: jax.Array
    margin: jax.Array

    indexed = True

    @property
    def num_dofs(self) -> int:
        return self.base.num_dofs

    @property
    def num_params(self) -> int:
        return self.base.num_params

    def velocity(self, theta, n, q):
        v = self.base.velocity(theta, n, q)
        push = jnp.maximum(self.lower + self.margin - q, 0.0) - jnp.maximum(q - (self.upper - self.margin), 0.0)
        return (v + self.gain * push).astype(q.dtype)


def residual_nullspace(ctx, model, problem, s: ResidualSettings, q_ref=None):
    """The variant's null-space motion (a :class:`LimitGuard` around reference tracking + residual);
    ``q_ref`` (N, D): the tracked reference (default: ``joint_prior``'s)."""
    dtype = model.q_start.dtype
    num = model.joint.phase.shape[0]
    inner = RBFVelocity(int(model.q_start.shape[-1]), s.num_basis)
    if q_ref is None:
        q_ref = joint_reference(model, problem, ctx.settings.prior, ctx.config)
    track = ReferenceTracking(q_ref=q_ref,
                              phase=jnp.linspace(0.0, 1.0, num, dtype=dtype),
                              gain=jnp.asarray(ctx.number("prior_gain"), dtype), dt=model.joint.params.dt, inner=inner)
    if s.limit_gain == 0:
        return track
    return LimitGuard(track, model.lower, model.upper, jnp.asarray(s.limit_gain, dtype),
                      jnp.asarray(s.limit_margin, dtype))


class _Pass(NamedTuple):
    q: jax.Array
    final_error: jax.Array
    min_sigma: jax.Array
    parts: jax.Array  # (3,) J_e, J_l, J_s
    beyond: jax.Array  # () samples beyond limits


def _executed_pass(ctx, model, problem, ns, theta, s: ResidualSettings, q_prior) -> _Pass:
    ik = hybrid.task_ik_pass(ctx.kin, model, problem, theta, ns, ctx.params, ctx.config, store_trajectory=True,
                             executed=True)
    q = ik.q
    if s.reference == "endpoint":
        q_ref = hybrid._towards(model.joint_affine, problem.q_start, q[-1], ctx.config.exact_endpoint)
    else:
        q_ref = q_prior
    if s.mismatch == "steps":
        j_e = _costs.mismatch_cost(jnp.diff(q_ref, axis=0), jnp.diff(q, axis=0), model.precisions[1:])
    else:
        j_e = jnp.sum((q - q_ref) ** 2)
    j_l = _costs.joint_limit_cost(q, model.lower, model.upper)
    j_s = _costs.smoothness_cost(q)
    beyond = jnp.sum(jnp.any((q < model.lower[None]) | (q > model.upper[None]), axis=-1))
    return _Pass(q, ik.final_error, ik.min_sigma, jnp.stack([j_e, j_l, j_s]), beyond)


def uses_branches(ctx, model, problem) -> bool:
    """Whether ``hybrid_residual`` starts from the most likely branch (static): ``method.branches`` on, the
    pDMP reference, a position task and a model with the demonstrations' spread."""
    return bool(ctx.settings.branches) and ctx.settings.prior == "pdmp" and not hybrid.is_pose(problem) \
        and model.q_cond_cov is not None


def _branch_start(ctx, model, problem, s: ResidualSettings):
    """The branch-aware start: every candidate joint goal of :func:`jaxhybrid.methods.fusion.branch_goals`
    (the mean and each training demonstration's final posture moved onto the goal), the joint pDMP's mean
    rollout towards each one tracked by the executed IK pass at theta = 0 -- all in one vmapped call --
    and the most likely candidate that reaches the goal kept (:func:`jaxhybrid.methods.fusion.pick_branch`).

    Returns ``(q_prior (N, D), nullspace, pass at theta = 0)`` of the kept candidate.
    """
    goals, nll, valid = _fusion.branch_goals(ctx.kin, model, problem)
    refs = jax.vmap(lambda g: hybrid._towards(model.joint_affine, problem.q_start, g, ctx.config.exact_endpoint))(goals)

    def at_zero(q_ref):
        ns = residual_nullspace(ctx, model, problem, s, q_ref=q_ref)
        return _executed_pass(ctx, model, problem, ns, jnp.zeros((ns.num_params,), q_ref.dtype), s, q_ref)

    passes = jax.vmap(at_zero)(refs)
    _, best = _fusion.pick_branch(nll, passes.final_error, valid, ctx.config.goal_tolerance)
    q_ref = refs[best]
    return q_ref, residual_nullspace(ctx, model, problem, s, q_ref=q_ref), jax.tree.map(lambda a: a[best], passes)


def run_residual(ctx, model, problem, key, s: ResidualSettings) -> tuple[AdaptResult, jax.Array]:
    """One ``hybrid_residual`` run: the :class:`AdaptResult` and the ESS of the weights per update."""
    dtype = model.q_start.dtype
    if uses_branches(ctx, model, problem):
        q_prior, ns, first = _branch_start(ctx, model, problem, s)  # its theta = 0 pass is already run
    else:
        ns = residual_nullspace(ctx, model, problem, s)
        q_prior = joint_reference(model, problem, "pdmp", ctx.config)
        first = _executed_pass(ctx, model, problem, ns, jnp.zeros((ns.num_params,), dtype), s, q_prior)
    num_params = ns.num_params
    theta0 = jnp.zeros((num_params,), dtype)
    one = lambda th: _executed_pass(ctx, model, problem, ns, th, s, q_prior)  # noqa: E731
    scale = jnp.maximum(first.parts, jnp.finfo(dtype).tiny)
    w = jnp.asarray([1.0, s.w_limits, s.w_smooth], dtype)

    def total(p: _Pass):
        j = jnp.sum(p.parts * (w / scale), axis=-1, keepdims=False) if p.parts.ndim == 1 else p.parts @ (w / scale)
        if s.limits == "enforce":
            j = jnp.where(p.beyond > 0, jnp.inf, j)
        return jnp.where(jnp.isfinite(j), j, jnp.inf)

    j0 = total(first)

    def update(carry, key_u):
        theta, sigma, best_theta, best_j = carry
        eps = sigma * jax.random.normal(key_u, (s.num_rollouts, num_params), dtype)
        thetas = jnp.concatenate([theta[None] + eps, theta[None]], axis=0)
        costs = total(jax.vmap(one)(thetas))
        weights = reward_weights(costs[:-1], jnp.asarray(s.temperature, dtype), s.weighting)
        better = costs[-1] < best_j
        best_theta = jnp.where(better, theta, best_theta)
        best_j = jnp.where(better, costs[-1], best_j)
        new_theta = theta + (weights @ eps).astype(dtype)
        return (new_theta, sigma * s.sigma_decay, best_theta, best_j), (costs[-1], effective_sample_size(weights))

    if s.residual:
        init = (theta0, jnp.asarray(s.sigma, dtype), theta0, j0)
        (theta, _, best_theta, best_j), (trace, ess) = jax.lax.scan(update, init, jax.random.split(key, s.num_updates))
        last = one(theta)
        if s.elitist:
            j_last = total(last)
            use_last = j_last < best_j
            theta = jnp.where(use_last, theta, best_theta)
            final = jax.tree.map(lambda a, b: jnp.where(use_last, a, b), last, one(best_theta))
        else:
            final = last
    else:
        theta, final, trace, ess = theta0, first, j0[None], jnp.zeros((1,), dtype)
    q = final.q
    hand = hybrid.hand_scores(ctx.kin, problem, q, ctx.config)
    viol = jnp.max(jnp.maximum(jnp.maximum(model.lower[None] - q, q - model.upper[None]), 0.0))
    parts = final.parts
    cost = _costs.CostParts(total=total(final), mismatch=parts[0], limits=parts[1], smoothness=parts[2])
    res = AdaptResult(q=q, ee=hand.ee, path=problem.path, ik_q=q, theta=theta, goal_error=hand.goal_error,
                      path_rms=hand.cartesian_rms, limit_violation=viol, num_beyond_limits=final.beyond, cost=cost,
                      initial_cost=j0, trace=trace, min_sigma=final.min_sigma, reached=hand.reached,
                      ee_quat=hand.ee_quat, goal_angle_error=hand.angle_error, path_angle_rms=hand.path_angle_rms,
                      goal_quat=problem.goal_quat)
    return res, ess


def make_residual_method(s: ResidualSettings):
    """The method function ``fn(ctx, model, problem, key) -> AdaptResult`` of these settings."""
    if not isinstance(s, ResidualSettings):
        raise InvalidInputError("settings", f"must be a ResidualSettings, got {type(s).__name__}")

    def method(ctx, model, problem, key) -> AdaptResult:
        return run_residual(ctx, model, problem, key, s)[0]

    method.settings = s
    return method


def register_variant(name: str, settings: ResidualSettings = ResidualSettings()):
    """Register ``hybrid_residual`` with other settings under ``name`` (e.g. an ablation)."""
    return register_method(name, make_residual_method(settings))


#: the recommended setting (one for every teacher family and the Sawyer set)
DEFAULT_SETTINGS = ResidualSettings()
register_variant("hybrid_residual", DEFAULT_SETTINGS)
