"""Reward-weighted policy search over the null-space parameters (paper eq. 15, Algorithm 1).

Every update draws ``H`` perturbations ``eps_h ~ N(0, Sigma_eps)``, evaluates all ``H`` rollouts in
one vmapped call of the batched cost, and moves

.. math:: \\theta \\leftarrow \\theta + \\frac{\\sum_h \\epsilon_h e^{-c J(\\theta+\\epsilon_h)}}
          {\\sum_h e^{-c J(\\theta+\\epsilon_h)}}.

The whole run of updates is one ``lax.scan``, so one outer ``jit`` compiles a run. Two weightings:

* ``"paper"`` (the reproduction default): ``exp(-c (J_h - min J))`` -- exactly eq. 15 (subtracting
  the minimum cancels in the ratio) computed without overflow;
* ``"pibb"``: PI^BB's ``exp(-h (J_h - min J) / (max J - min J))``, invariant to the scale of ``J``.

The paper uses raw costs with ``c = 3``, so the default keeps that; PI^BB's normalisation is the
better choice when ``J``'s scale is unknown (it never collapses onto a single rollout).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxhybrid.errors import InvalidInputError

WEIGHTINGS = ("paper", "pibb")


@dataclass(frozen=True)
class SearchConfig:
    """Static settings of the policy search.

    ``num_rollouts`` (H) is not given in the paper; 32 is our default: about 3 samples per
    null-space parameter for the 10-DoF COMAN chain, enough for a low-variance weighted mean, and a
    population that still fills a CPU core's vector lanes without slowing a 250-update run.
    """

    num_rollouts: int = 32
    num_updates: int = 250
    weighting: str = "paper"

    def __post_init__(self):
        if int(self.num_rollouts) < 1:
            raise InvalidInputError("num_rollouts", f"must be >= 1, got {self.num_rollouts}")
        if int(self.num_updates) < 1:
            raise InvalidInputError("num_updates", f"must be >= 1, got {self.num_updates}")
        if self.weighting not in WEIGHTINGS:
            raise InvalidInputError("weighting", f"must be one of {WEIGHTINGS}, got {self.weighting!r}")


class SearchParams(NamedTuple):
    """Traced hyper-parameters (a sweep over them can be one vmap)."""

    c: jax.Array  # () temperature of eq. 15 (or PI^BB's h)
    noise_chol: jax.Array  # (P, P) Cholesky factor of Sigma_eps


def make_search_params(num_params: int, *, c: float = 3.0, sigma_eps=1e-4) -> SearchParams:
    """Validated search hyper-parameters; ``sigma_eps`` is a scalar (times I), a (P,) diagonal or (P,P)."""
    c_arr = np.asarray(c, dtype=float)
    if c_arr.shape != () or not np.isfinite(c_arr) or c_arr <= 0:
        raise InvalidInputError("c", f"must be a positive finite scalar, got {c}")
    sig = np.asarray(sigma_eps, dtype=float)
    if sig.ndim == 0:
        sig = sig * np.eye(num_params)
    elif sig.ndim == 1:
        sig = np.diag(sig)
    if sig.shape != (num_params, num_params):
        raise InvalidInputError("sigma_eps", f"expected a scalar, ({num_params},) or ({num_params}, {num_params}), got {sig.shape}")
    if not np.all(np.isfinite(sig)) or not np.allclose(sig, sig.T):
        raise InvalidInputError("sigma_eps", "must be finite and symmetric")
    if np.linalg.eigvalsh(sig)[0] <= 0:
        raise InvalidInputError("sigma_eps", "must be positive definite")
    return SearchParams(c=jnp.asarray(c_arr, jnp.float32), noise_chol=jnp.asarray(np.linalg.cholesky(sig), jnp.float32))


class SearchTrace(NamedTuple):
    """Per-update diagnostics of one run (leading axis: update)."""

    cost: jax.Array  # (U,) cost of the current mean theta, before the update
    rollout_cost: jax.Array  # (U,) mean cost of the H exploratory rollouts
    theta: jax.Array  # (U, P) mean theta before each update


def reward_weights(costs: jax.Array, c, weighting: str = "paper") -> jax.Array:
    """Normalised weights of eq. 15 (or PI^BB), stable for any cost scale; non-finite costs get 0."""
    finite = jnp.isfinite(costs)
    safe = jnp.where(finite, costs, jnp.inf)
    lo = jnp.min(safe)
    shifted = jnp.where(finite, safe - lo, 0.0)
    if weighting == "pibb":
        hi = jnp.max(jnp.where(finite, safe, lo))
        shifted = shifted / jnp.maximum(hi - lo, jnp.finfo(costs.dtype).tiny)
    logits = jnp.where(finite, -c * shifted, -jnp.inf)
    return jax.nn.softmax(logits)


def run_search(
    key: jax.Array,
    batch_cost_fn: Callable[[jax.Array], jax.Array],
    theta0: jax.Array,
    params: SearchParams,
    config: SearchConfig,
) -> tuple[jax.Array, SearchTrace]:
    """Run ``config.num_updates`` reward-weighted updates as one ``lax.scan``.

    Args:
        key: PRNG key.
        batch_cost_fn: maps thetas (B, P) to costs (B,) -- all rollouts of an update in one call.
            Each update calls it once with ``B = H + 1`` (the H perturbed thetas and the mean).
        theta0: (P,) initial parameters (the paper: zeros).
        params: traced hyper-parameters; config: static settings.

    Returns:
        The final theta (P,) and the per-update trace.
    """
    num_params = theta0.shape[-1]

    def update(theta, key_u):
        eps = jax.random.normal(key_u, (config.num_rollouts, num_params), theta0.dtype) @ params.noise_chol.T
        thetas = jnp.concatenate([theta[None] + eps, theta[None]], axis=0)
        costs = batch_cost_fn(thetas)
        weights = reward_weights(costs[:-1], params.c, config.weighting)
        new_theta = theta + weights @ eps
        return new_theta, SearchTrace(cost=costs[-1], rollout_cost=jnp.mean(costs[:-1]), theta=theta)

    keys = jax.random.split(key, config.num_updates)
    return jax.lax.scan(update, theta0, keys)
