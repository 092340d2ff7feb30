r"""``fusion``: the two probabilistic DMPs fused by their uncertainty, joint limits enforced.

At every step the executed posture is the most probable one under the joint model given the
Cartesian model, through the kinematics linearised at the previous posture (a product of Gaussians,
derived in ``docs/fusion.md``):

.. math::
    q_t = \mu_q(t) + \Sigma_q J^\top \left(J \Sigma_q J^\top + \Sigma_x\right)^{-1}
          \left(\mu_x(t) - x(q_{t-1}) - J\,(\mu_q(t) - q_{t-1})\right),

with :math:`J = J(q_{t-1})`. :math:`\mu_x` is the adapted Cartesian DMP (the problem's path),
:math:`\mu_q` the joint probabilistic DMP's mean rollout from the start posture towards a joint goal
:math:`g` that reaches the Cartesian goal. :math:`\Sigma_q(t)`, :math:`\Sigma_x(t)` are the
demonstrations' spread around each probabilistic DMP's mean rollout between their own start and end
(the DMPs' uncertainty given both ends: zero at the ends, largest mid-way), each with a floor. With a
tight :math:`\Sigma_x` the step is the :math:`\Sigma_q^{-1}`-weighted pseudo-inverse with the joint
prior in the null space; where the demonstrators' hand paths varied more than their postures, the
posture follows the joint prior and the hand leaves the adapted path.

**The joint goal.** :math:`g` is the posture closest to a demonstrated final posture in the metric
of the final postures' spread :math:`\Sigma_g` that puts the hand on the goal (the Cartesian goal is
a hard constraint): weighted Gauss-Newton steps
:math:`g \leftarrow \mu + \Sigma_g J^\top (J\Sigma_g J^\top)^{-1}(x^* - x(g) - J(\mu - g))`.

**Branch-aware starts.** The redundant arm reaches the goal on several elbow branches. Every
training demonstration's final posture (and their mean) is tried as :math:`\mu`, each candidate
executed, and the most probable one kept: each demonstration is one component of a kernel density
over (start, final) postures, and candidate b scores

.. math::
    (q_0 - q^b_0)^\top \Sigma_0^{-1} (q_0 - q^b_0) + (g_b - q^b_T)^\top \Sigma_g^{-1} (g_b - q^b_T),

the Mahalanobis distances of the problem's start posture to that demonstration's start and of the
adapted joint goal to that demonstration's end (:math:`\Sigma_0`, :math:`\Sigma_g`: the spread of
the demonstrated start and final postures; the mean candidate uses the mean start): the branch of
the demonstrations that started where the robot starts, and ended nearest the goal's posture, wins.
A candidate that misses the goal loses against one that does not. All candidates run in one
vmapped call.

**Joint limits** are enforced, not only reported: a joint that a step would take beyond its limit
is held at the limit and the task is re-solved with the others (saturation in the null space,
Flacco, De Luca and Khatib, ICRA 2012, here on the weighted step). A goal that cannot be reached
within the limits is flagged (``reached = False``).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from jaxhybrid.errors import InvalidInputError
from jaxhybrid.methods import hybrid
from jaxhybrid.kinematics.pose import PoseKinematics

#: Floors of the covariances, relative to their mean trace per dimension over the trajectory, so
#: that they are scale-free (radians or metres, any demonstration spread).
COV_FLOOR = 0.1
#: Absolute floors: (1 mm)^2 for the hand, (0.01 rad)^2 for a joint, in case the demonstrations agree exactly.
X_FLOOR_ABS = 1e-6
Q_FLOOR_ABS = 1e-4
#: Passes of the clamp-and-resolve limit handling per step, and Gauss-Newton steps of the joint goal.
LIMIT_PASSES = 3
GOAL_STEPS = 60
#: Largest change of any joint per Gauss-Newton step of the joint goal (rad).
MAX_GOAL_STEP = 0.2
#: Relative damping of the 3x3 solve (a hand direction no joint moves, e.g. a planar arm's normal).
DAMPING = 1e-6
FINAL_STEPS = 5


def _position_kin(kin):
    return kin.chain if isinstance(kin, PoseKinematics) else kin


def floored(cov, rel=COV_FLOOR, absolute=0.0):
    """(N, K, K) ``cov`` + (rel * mean per-dimension variance over the trajectory + absolute) I."""
    k = cov.shape[-1]
    scale = jnp.mean(jnp.trace(cov, axis1=-2, axis2=-1)) / k
    eye = jnp.eye(k, dtype=cov.dtype).reshape((1,) * (cov.ndim - 2) + (k, k))
    return cov + (rel * scale + absolute) * eye


def fusion_step(sigma_q, jac, sigma_x, mu_q, q_prev, x_prev, mu_x, lower, upper, passes: int = LIMIT_PASSES):
    """One fused posture: the mean of N(mu_q, Sigma_q) given N(mu_x, Sigma_x) through the kinematics
    linearised at ``q_prev`` (``jac`` (3, D) there, ``x_prev`` = x(q_prev)); joints the step would take
    beyond [lower, upper] are held at the limit and the task re-solved with the others.

    Returns ``(q, free)``: (D,) the posture and (D,) the mask of joints left free.
    """
    d = mu_q.shape[0]
    eye3 = jnp.eye(3, dtype=mu_q.dtype)

    def one_pass(_, carry):
        free, target, _q = carry
        m = free.astype(mu_q.dtype)
        s = sigma_q * m[:, None] * m[None, :]  # the held joints do not move for the task
        r = mu_x - x_prev - jac @ (target - q_prev)
        a = jac @ s @ jac.T + sigma_x
        a = a + (DAMPING * jnp.trace(a) / 3 + jnp.finfo(a.dtype).tiny) * eye3  # a rank-deficient J stays finite
        q = target + s @ jac.T @ jnp.linalg.solve(a, r)
        free = free & ~((q < lower) | (q > upper))
        return free, jnp.where(free, target, jnp.clip(q, lower, upper)), q

    free, _, q = jax.lax.fori_loop(0, passes, one_pass, (jnp.ones((d,), bool), mu_q, mu_q))
    return jnp.clip(q, lower, upper), free


def fused_goal(kin, mu, sigma_g, goal, lower, upper, steps: int = GOAL_STEPS):
    """(D,) the posture nearest ``mu`` in the metric Sigma_g^-1 whose hand is at ``goal``, within the limits
    (weighted Gauss-Newton from ``mu``, limits held as in :func:`fusion_step`)."""
    pk = _position_kin(kin)

    def body(_, g):
        x, jac = pk.fk_and_jacobian(g)
        zero = jnp.zeros((3, 3), g.dtype)
        q, _ = fusion_step(sigma_g, jac, zero, mu, g, x, goal, lower, upper)
        step = q - g  # a trust region: far from the goal the linearisation is poor
        return g + step * jnp.minimum(1.0, MAX_GOAL_STEP / (jnp.max(jnp.abs(step)) + 1e-12))

    return jax.lax.fori_loop(0, steps, body, jnp.clip(mu, lower, upper))


def fusion_pass(kin, mu_q, sigma_q, path, sigma_x, q_start, lower, upper):
    """(N, D) the executed trajectory: :func:`fusion_step` along the adapted path from ``q_start``, then
    :data:`FINAL_STEPS` hard Gauss-Newton steps of the last posture onto the path's end (the goal)."""
    pk = _position_kin(kin)

    def step(q_prev, xs):
        mu, s_q, mu_x, s_x = xs
        x, jac = pk.fk_and_jacobian(q_prev)
        q, _ = fusion_step(s_q, jac, s_x, mu, q_prev, x, mu_x, lower, upper)
        return q, q

    q0 = jnp.clip(q_start, lower, upper)
    _, qs = jax.lax.scan(step, q0, (mu_q[1:], sigma_q[1:], path[1:], sigma_x[1:]))

    def final(_, q):
        x, jac = pk.fk_and_jacobian(q)
        out, _ = fusion_step(sigma_q[-1], jac, jnp.zeros((3, 3), q.dtype), q, q, x, path[-1], lower, upper)
        return out

    last = jax.lax.fori_loop(0, FINAL_STEPS, final, qs[-1])
    return jnp.concatenate([q0[None], qs[:-1], last[None]], axis=0)


def mahalanobis(d, cov):
    """() d^T cov^-1 d for d (K,), cov (K, K)."""
    return d @ jnp.linalg.solve(cov, d)


def candidates(model: hybrid.HybridModel):
    """The branches tried: (B, D) demonstrated start and (B, D) final postures (their means first, then
    every demonstration's own), and (B,) whether each is a real demonstration (padded copies are not)."""
    mean_start = hybrid._demo_mean(model.q_demos[:, 0], model.demo_weight)
    starts = jnp.concatenate([mean_start[None], model.q_demos[:, 0]], axis=0)
    finals = jnp.concatenate([model.q_final_mean[None], model.q_demos[:, -1]], axis=0)
    valid = jnp.concatenate([jnp.ones((1,), bool), model.demo_weight > 0])
    return starts, finals, valid


def branch_goals(kin, model: hybrid.HybridModel, problem: hybrid.HybridProblem, branches: bool = True):
    """The candidate joint goals of one problem and their scores before execution.

    Returns ``(goals (B, D), nll (B,), valid (B,))``: every candidate's goal-reaching posture nearest its
    demonstrated final posture (:func:`fused_goal`), the kernel-density score of the module docstring
    (the start's and the goal's Mahalanobis distances to that demonstration), and whether the candidate is
    a real demonstration. ``branches=False``: only the mean candidate.
    """
    dtype = model.q_start.dtype
    sigma_g = floored(model.q_demo_cov[-1:], absolute=Q_FLOOR_ABS)[0]
    sigma_0 = floored(model.q_demo_cov[:1], absolute=Q_FLOOR_ABS)[0]
    starts, finals, valid = candidates(model)
    if not branches:
        starts, finals, valid = starts[:1], finals[:1], valid[:1]

    def one(start, final):
        g = fused_goal(kin, final, sigma_g, problem.goal, model.lower, model.upper)
        return g, mahalanobis(problem.q_start - start, sigma_0) + mahalanobis(g - final, sigma_g)

    goals, nll = jax.vmap(one)(starts.astype(dtype), finals.astype(dtype))
    return goals, nll, valid


def pick_branch(nll, miss, valid, tolerance):
    """``(scores (B,), best ())``: a candidate whose executed trajectory reaches the goal (``miss`` <=
    ``tolerance``) beats one that does not; among equals the most likely (lowest ``nll``) wins."""
    dtype = nll.dtype
    big = jnp.asarray(jnp.finfo(dtype).max / 4, dtype)
    score = jnp.where(valid, jnp.where(miss <= tolerance, nll, big / 2 + miss), big)
    return score, jnp.argmin(score)


def _check_spread(problem, model):
    if hybrid.is_pose(problem):
        raise InvalidInputError("method", "fusion fuses hand positions only; for a full-pose task use joint_prior or "
                                          "hybrid_residual")
    if model.q_cond_cov is None:
        raise InvalidInputError("model", "has no demonstration spread (a model fitted by an older version: fit it again)")


def fuse(kin, model: hybrid.HybridModel, problem: hybrid.HybridProblem, config: hybrid.HybridConfig,
         branches: bool = True):
    """The fused trajectory of one problem: every candidate joint goal executed, the most likely kept.

    Returns ``(q (N, D), goal (D,), scores (B,), best ())``.
    """
    _check_spread(problem, model)
    sigma_q = floored(model.q_cond_cov, absolute=Q_FLOOR_ABS)
    sigma_x = floored(model.x_cond_cov, absolute=X_FLOOR_ABS)
    pk = _position_kin(kin)
    goals, nll, valid = branch_goals(kin, model, problem, branches)

    def one(g):
        mu_q = hybrid._towards(model.joint_affine, problem.q_start, g, config.exact_endpoint)
        q = fusion_pass(kin, mu_q, sigma_q, problem.path, sigma_x, problem.q_start, model.lower, model.upper)
        return q, jnp.linalg.norm(pk.fk(q[-1]) - problem.goal)

    qs, miss = jax.vmap(one)(goals)
    score, best = pick_branch(nll, miss, valid, config.goal_tolerance)
    return qs[best], goals[best], score, best
