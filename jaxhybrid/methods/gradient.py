"""Gradient-based variant: the same hybrid cost differentiated through the IK pass (beyond the paper).

``jax.value_and_grad`` of the single-rollout cost (the IK ``lax.scan`` included) drives an optax
optimiser (Adam by default). The whole run is one ``lax.scan``; the caller jits it.
"""

from __future__ import annotations

from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp
import optax


class GradientTrace(NamedTuple):
    """Per-step diagnostics (leading axis: step)."""

    cost: jax.Array  # (U,) cost at theta before the step
    grad_norm: jax.Array  # (U,)
    theta: jax.Array  # (U, P)


def run_gradient(
    cost_fn: Callable[[jax.Array], jax.Array],
    theta0: jax.Array,
    optimizer: optax.GradientTransformation,
    num_steps: int,
) -> tuple[jax.Array, GradientTrace]:
    """Minimise ``cost_fn`` (theta (P,) -> ()) from ``theta0`` with ``optimizer`` for ``num_steps``.

    Non-finite gradients (an IK pass through a singularity) are zeroed, so one bad step cannot
    poison the run; the cost trace keeps the evidence.
    """
    value_and_grad = jax.value_and_grad(cost_fn)

    def step(carry, _):
        theta, opt_state = carry
        cost, grad = value_and_grad(theta)
        grad = jnp.where(jnp.isfinite(grad), grad, 0.0)
        updates, opt_state = optimizer.update(grad, opt_state, theta)
        new_theta = optax.apply_updates(theta, updates)
        return (new_theta, opt_state), GradientTrace(cost=cost, grad_norm=jnp.linalg.norm(grad), theta=theta)

    (theta, _), trace = jax.lax.scan(step, (theta0, optimizer.init(theta0)), None, length=num_steps)
    return theta, trace
