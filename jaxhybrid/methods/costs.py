"""The hybrid cost of one rollout (paper eq. 8-14).

For a joint-DMP trajectory ``q`` (the one executed) and the IK increments taken from its own states
(Algorithm 1, line 20), the cost is

.. math:: J = \\gamma_1 J_e + \\gamma_2 J_l + \\gamma_3 J_s

* ``J_e`` (eq. 11): the mismatch ``e_n`` between the joint-DMP step and the IK step (eq. 8-10),
  weighted by the inverse of the joint-DMP step covariance ``D_n`` (regularised, see
  :func:`step_precisions`);
* ``J_l`` (eq. 12): squared distance of every joint from the middle of its range, normalised by the
  range, summed over time;
* ``J_s`` (eq. 13): squared joint increments summed over time (smoothness).

All functions here are single-rollout and pure; callers ``vmap`` over rollouts.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp


class CostParts(NamedTuple):
    """One rollout's cost and its parts (all scalars)."""

    total: jax.Array
    mismatch: jax.Array  # J_e, eq. 11
    limits: jax.Array  # J_l, eq. 12
    smoothness: jax.Array  # J_s, eq. 13


def step_covariances(forcing_cov: jax.Array, phase: jax.Array, tau, dt) -> jax.Array:
    """Covariance ``D_n`` of the joint-DMP position step of eq. 10, before regularisation.

    The step is ``dq_n = qd_{n-1} dt + qdd_n dt^2`` with ``qdd_n = (... + s_n f_n) / tau^2`` and
    ``f_n ~ N(mu_f(s_n), Sigma_f(s_n))`` from GMR, so ``D_n = dt^4 s_n^2 Sigma_f(s_n) / tau^4``.

    Args:
        forcing_cov: (N, D, D) GMR covariance of the forcing term at every step.
        phase: (N,) phase ``s_n``.
        tau, dt: scalars.

    Returns:
        (N, D, D) step covariances (row 0 belongs to no step and is returned for alignment).
    """
    scale = (dt * dt / (tau * tau)) ** 2 * phase**2
    return scale[:, None, None] * forcing_cov


def step_precisions(forcing_cov: jax.Array, phase: jax.Array, tau, dt, rel_floor) -> jax.Array:
    """Regularised inverse step covariances used by ``J_e`` (eq. 11).

    ``D_n`` shrinks with ``s_n^2`` and is singular as ``s -> 0`` at the end of the movement. We add an
    isotropic floor proportional to the largest step variance met over the whole movement,

    .. math:: \\tilde D_n = D_n + \\rho \\, \\max_m \\lambda_{max}(D_m) \\, I,

    which is invariant to the units of the joints and of time, bounds the precision of every step by
    ``1 / (rho max lambda)`` (so ``J_e`` stays finite and the last steps cannot dominate), and leaves
    the steps where the demonstrations vary a lot essentially untouched. ``rho`` (``rel_floor``) is a
    traced hyper-parameter; the default 1e-2 is documented in :class:`jaxhybrid.methods.hybrid.HybridParams`.

    Returns:
        (N, D, D) precision matrices.
    """
    cov = step_covariances(forcing_cov, phase, tau, dt)
    dim = cov.shape[-1]
    top = jnp.max(jnp.linalg.eigvalsh(cov)[..., -1])
    floor = rel_floor * jnp.maximum(top, jnp.finfo(cov.dtype).tiny)
    reg = cov + floor * jnp.eye(dim, dtype=cov.dtype)[None]
    chol = jnp.linalg.cholesky(reg)
    eye = jnp.broadcast_to(jnp.eye(dim, dtype=cov.dtype), reg.shape)
    inv_chol = jax.scipy.linalg.solve_triangular(chol, eye, lower=True)
    return jnp.swapaxes(inv_chol, -1, -2) @ inv_chol


def mismatch_cost(dq_dmp: jax.Array, dq_ik: jax.Array, precisions: jax.Array) -> jax.Array:
    """``J_e = sum_n e_n^T D_n^{-1} e_n`` with ``e_n = dq_dmp_n - dq_ik_n`` (eq. 11).

    Args:
        dq_dmp, dq_ik: (T, D) per-step joint increments of the joint DMP and of the IK.
        precisions: (T, D, D) matching precision matrices.
    """
    err = dq_dmp - dq_ik
    return jnp.sum(err * jnp.einsum("tij,tj->ti", precisions, err))


def joint_limit_cost(q: jax.Array, lower: jax.Array, upper: jax.Array) -> jax.Array:
    """``J_l = sum_n sum_d ((q_nd - mid_d) / (upper_d - lower_d))^2`` (eq. 12).

    Joints without finite limits contribute nothing.
    """
    finite = jnp.isfinite(lower) & jnp.isfinite(upper)
    mid = jnp.where(finite, 0.5 * (lower + upper), 0.0)
    span = jnp.where(finite, upper - lower, 1.0)
    return jnp.sum(jnp.where(finite[None], ((q - mid[None]) / span[None]) ** 2, 0.0))


def smoothness_cost(q: jax.Array) -> jax.Array:
    """``J_s = sum_n ||q_n - q_{n-1}||^2`` (eq. 13)."""
    return jnp.sum(jnp.diff(q, axis=0) ** 2)


def hybrid_cost(gamma: jax.Array, mismatch, limits, smoothness) -> CostParts:
    """Eq. 14: the weighted sum of the three parts; ``gamma`` is (3,)."""
    total = gamma[0] * mismatch + gamma[1] * limits + gamma[2] * smoothness
    return CostParts(total=total, mismatch=mismatch, limits=limits, smoothness=smoothness)
