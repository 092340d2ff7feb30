"""CMA-ES baseline on the hybrid cost through evosax (optional extra ``jaxhybrid[experiments]``).

We do not hand-write CMA-ES: evosax's implementation runs inside our ``lax.scan`` unchanged.
"""

from __future__ import annotations

from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp

from jaxhybrid.errors import JaxHybridError


class CMAESTrace(NamedTuple):
    """Per-generation diagnostics (leading axis: generation)."""

    cost: jax.Array  # (U,) cost at the distribution mean before the generation
    best_cost: jax.Array  # (U,) best cost in the population


def _cma_es():
    try:
        from evosax.algorithms import CMA_ES
    except ImportError as exc:  # pragma: no cover - depends on the installed extras
        raise JaxHybridError("the CMA-ES baseline needs evosax: pip install 'jaxhybrid[experiments]'") from exc
    return CMA_ES


def run_cmaes(
    key: jax.Array,
    batch_cost_fn: Callable[[jax.Array], jax.Array],
    theta0: jax.Array,
    *,
    sigma0: float,
    population_size: int,
    num_generations: int,
) -> tuple[jax.Array, CMAESTrace]:
    """Minimise ``batch_cost_fn`` (thetas (B, P) -> (B,)) with CMA-ES from mean ``theta0``.

    Each generation evaluates the population and the mean in one batched call (B = population + 1).
    """
    with jax.numpy_rank_promotion("allow"):  # evosax relies on implicit rank promotion
        return _run(key, batch_cost_fn, theta0, sigma0, population_size, num_generations)


def _run(key, batch_cost_fn, theta0, sigma0, population_size, num_generations):
    strategy = _cma_es()(population_size=population_size, solution=theta0)
    params = strategy.default_params.replace(std_init=sigma0)
    key, key_init = jax.random.split(key)
    state = strategy.init(key_init, theta0, params)

    def generation(state, key_g):
        key_ask, key_tell = jax.random.split(key_g)
        population, state = strategy.ask(key_ask, state, params)
        mean = strategy.get_mean(state)
        costs = batch_cost_fn(jnp.concatenate([population, mean[None]], axis=0))
        fitness = jnp.where(jnp.isfinite(costs[:-1]), costs[:-1], jnp.finfo(costs.dtype).max)
        state, _ = strategy.tell(key_tell, population, fitness, state, params)
        return state, CMAESTrace(cost=costs[-1], best_cost=jnp.min(fitness))

    state, trace = jax.lax.scan(generation, state, jax.random.split(key, num_generations))
    return strategy.get_mean(state), trace
