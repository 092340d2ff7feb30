"""Null-space motion that follows a time-indexed joint reference (the ``joint_prior`` comparator).

The null-space velocity at step n (moving q_{n-1} to q_n) is

.. math::
    v_n = \\frac{q^{ref}_n - q^{ref}_{n-1}}{\\delta_t} + k\\,(q^{ref}_{n-1} - q_{n-1}) + N(\\theta)_n,

a feed-forward velocity along the reference plus a proportional pull towards it, projected into the
null space of the task by the IK (eq. 6), so the hand still follows the Cartesian path. ``N(theta)``
is an optional inner parameterisation (:mod:`jaxhybrid.kinematics.nullspace`) evaluated at the step's DMP
phase: with the inner motion as a *residual*, theta = 0 reproduces pure reference tracking.

This is the approach of the paper's refs. [5]/[6] (Cartesian tracking with a joint-space prior in
the null space), with the reference the joint probabilistic DMP's mean rollout or the mean of the
demonstrations. Unlike the phase-driven parameterisations, the IK pass hands this one the step
index (``indexed = True``; see :func:`jaxhybrid.methods.hybrid.nullspace_inputs`).
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class ReferenceTracking:
    """Track ``q_ref`` (N, D) in the null space, plus an optional residual ``inner`` motion.

    Attributes:
        q_ref: (N, D) joint reference, one row per step.
        phase: (N,) DMP phase per step (what ``inner`` is evaluated at).
        gain: () tracking gain k (1/s), >= 0.
        dt: () step length (s).
        inner: static inner parameterisation (its ``num_params`` are this one's), or ``None`` (P = 0).
    """

    q_ref: jax.Array
    phase: jax.Array
    gain: jax.Array
    dt: jax.Array
    inner: object = dataclasses.field(default=None, metadata=dict(static=True))

    indexed = True  # the IK pass hands ``velocity`` the step index, not the phase

    @property
    def num_dofs(self) -> int:
        return self.q_ref.shape[-1]

    @property
    def num_params(self) -> int:
        return 0 if self.inner is None else self.inner.num_params

    def velocity(self, theta: jax.Array, n: jax.Array, q: jax.Array) -> jax.Array:
        """(D,) null-space velocity for the step that ends at index ``n`` (1..N-1), from state ``q``."""
        i = jnp.clip(jnp.asarray(n).astype(jnp.int32), 1, self.q_ref.shape[0] - 1)
        ref, ref_prev = self.q_ref[i], self.q_ref[i - 1]
        v = (ref - ref_prev) / self.dt + self.gain * (ref_prev - q)
        if self.inner is not None:
            v = v + self.inner.velocity(theta, self.phase[i], q)
        return v.astype(q.dtype)
