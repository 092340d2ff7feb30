"""Reward-weighted search (eq. 15), the gradient variant and the CMA-ES baseline."""

import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest

from jaxhybrid.errors import InvalidInputError
from jaxhybrid.gradient import run_gradient
from jaxhybrid.search import SearchConfig, make_search_params, reward_weights, run_search

TARGET = jnp.array([0.3, -0.2, 0.1])


def quad(thetas):
    return jnp.sum((thetas - jnp.broadcast_to(TARGET, thetas.shape)) ** 2, axis=-1)


def test_weights_equal_eq15_and_are_stable():
    costs = np.array([1.0, 1.5, 0.2, 3.0])
    want = np.exp(-3 * costs) / np.exp(-3 * costs).sum()
    np.testing.assert_allclose(reward_weights(jnp.asarray(costs), 3.0), want, rtol=1e-5)
    # raw exp(-c J) underflows for J ~ 1e4; ours does not, and matches the shifted formula
    big = jnp.asarray(costs + 1e4)
    w = reward_weights(big, 3.0)
    np.testing.assert_allclose(w, want, rtol=1e-3)
    # non-finite costs get no weight
    w = reward_weights(jnp.array([1.0, jnp.nan, jnp.inf, 2.0]), 3.0)
    assert np.all(np.isfinite(w)) and w[1] == 0 and w[2] == 0
    np.testing.assert_allclose(w.sum(), 1.0, rtol=1e-6)


def test_pibb_weights_are_scale_invariant():
    costs = jnp.array([1.0, 2.0, 4.0, 3.0])
    np.testing.assert_allclose(reward_weights(costs, 10.0, "pibb"), reward_weights(1e3 * costs, 10.0, "pibb"), rtol=1e-5)
    np.testing.assert_allclose(reward_weights(costs, 10.0, "pibb")[0] / reward_weights(costs, 10.0, "pibb")[2], np.exp(10.0), rtol=1e-4)


def test_one_update_matches_a_numpy_update():
    params = make_search_params(3, c=3.0, sigma_eps=1e-2)
    config = SearchConfig(num_rollouts=5, num_updates=1)
    key = jax.random.key(3)
    theta, trace = run_search(key, quad, jnp.zeros(3), params, config)
    ukey = jax.random.split(key, 1)[0]
    eps = np.asarray(jax.random.normal(ukey, (5, 3))) @ np.asarray(params.noise_chol).T
    j = np.sum((eps - np.asarray(TARGET)) ** 2, axis=-1)
    w = np.exp(-3 * (j - j.min()))
    np.testing.assert_allclose(theta, (w[:, None] * eps).sum(0) / w.sum(), rtol=1e-4, atol=1e-7)
    np.testing.assert_allclose(trace.cost[0], float(quad(jnp.zeros(3))), rtol=1e-6)


@pytest.mark.parametrize("weighting,c", [("paper", 300.0), ("pibb", 10.0)])
def test_search_reaches_the_optimum_of_a_toy_problem_and_jit_matches(weighting, c):
    params = make_search_params(3, c=c, sigma_eps=1e-2)
    config = SearchConfig(num_rollouts=16, num_updates=150, weighting=weighting)
    run = jax.jit(run_search, static_argnums=(1, 4))
    theta, trace = run(jax.random.key(0), quad, jnp.zeros(3), params, config)
    assert float(quad(theta)) < 0.05 * float(trace.cost[0])
    theta_eager, _ = run_search(jax.random.key(0), quad, jnp.zeros(3), params, config)
    np.testing.assert_allclose(theta, theta_eager, rtol=1e-4, atol=1e-6)


def test_gradient_variant_reaches_optimum():
    theta, trace = jax.jit(run_gradient, static_argnums=(0, 2, 3))(quad, jnp.zeros(3), optax.adam(0.05), 200)
    assert float(quad(theta)) < 1e-6
    assert trace.cost.shape == (200,)


def test_cmaes_baseline_reaches_optimum():
    pytest.importorskip("evosax")
    from jaxhybrid.cmaes import run_cmaes

    theta, trace = jax.jit(lambda k: run_cmaes(k, quad, jnp.zeros(3), sigma0=0.1, population_size=12, num_generations=80))(jax.random.key(1))
    assert float(quad(theta)) < 1e-4


@pytest.mark.parametrize(
    "kwargs,field",
    [({"c": 0.0}, "c"), ({"c": -1.0}, "c"), ({"sigma_eps": -1e-4}, "sigma_eps"),
     ({"sigma_eps": np.array([[1.0, 2.0], [2.0, 1.0]])}, "sigma_eps"), ({"sigma_eps": np.ones(3)}, "sigma_eps")],
)
def test_bad_search_params_name_the_field(kwargs, field):
    with pytest.raises(InvalidInputError, match=field):
        make_search_params(2, **kwargs)


@pytest.mark.parametrize("kwargs,field", [({"num_rollouts": 0}, "num_rollouts"), ({"num_updates": 0}, "num_updates"), ({"weighting": "x"}, "weighting")])
def test_bad_search_config_names_the_field(kwargs, field):
    with pytest.raises(InvalidInputError, match=field):
        SearchConfig(**kwargs)
