"""Reliability of the policy search (issue 10): non-finite populations, bad shapes and counts."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxhybrid.errors import InvalidInputError, NonFiniteError
from jaxhybrid.methods.search import (SearchConfig, check_trace, effective_sample_size, make_search_params, reward_weights,
                              run_search, run_search_checked)


def all_inf(thetas):
    return jnp.full(thetas.shape[0], jnp.inf)


def quad(thetas):
    return jnp.sum(jnp.square(thetas - 0.5), axis=-1)


def test_all_nonfinite_updates_keep_theta_and_are_counted_under_jit():
    params, config = make_search_params(10), SearchConfig(8, 3)
    theta, trace = jax.jit(lambda k: run_search(k, all_inf, jnp.ones(10), params, config))(jax.random.key(0))
    np.testing.assert_array_equal(theta, np.ones(10))
    np.testing.assert_array_equal(trace.num_nonfinite, [8, 8, 8])
    np.testing.assert_array_equal(trace.all_nonfinite, [True, True, True])
    np.testing.assert_array_equal(trace.ess, [0.0, 0.0, 0.0])


def test_eager_run_raises_after_the_limit():  # the reproduction, run eagerly
    with pytest.raises(NonFiniteError, match=r"3 of 3 updates.*max_nonfinite_updates=0"):
        run_search(jax.random.key(0), all_inf, jnp.ones(10), make_search_params(10), SearchConfig(8, 3))
    # a tolerant limit lets the same run through, with theta unchanged
    theta, trace = run_search(jax.random.key(0), all_inf, jnp.ones(10), make_search_params(10),
                              SearchConfig(8, 3, max_nonfinite_updates=3))
    np.testing.assert_array_equal(theta, np.ones(10))
    with pytest.raises(NonFiniteError, match="max_nonfinite_updates"):
        run_search_checked(jax.random.key(0), all_inf, jnp.ones(10), make_search_params(10), SearchConfig(8, 3))
    with pytest.raises(NonFiniteError, match="2 of 3"):
        check_trace(trace._replace(all_nonfinite=jnp.array([True, False, True])), 1)


def test_partly_nonfinite_population_counts_and_moves():
    def some_nan(thetas):  # rollouts with a negative first coordinate fail
        return jnp.where(thetas[:, 0] < 0, jnp.nan, quad(thetas))

    params, config = make_search_params(2, c=30.0, sigma_eps=1e-2), SearchConfig(16, 20)
    theta, trace = jax.jit(lambda k: run_search(k, some_nan, jnp.zeros(2), params, config))(jax.random.key(1))
    assert np.all(np.isfinite(theta))
    assert trace.num_nonfinite[0] > 0 and not np.any(trace.all_nonfinite)
    assert np.all(trace.num_nonfinite <= 16) and trace.num_nonfinite.dtype == jnp.int32
    assert float(quad(theta[None])[0]) < float(trace.cost[0])


def test_ess_matches_its_definition():
    costs = jnp.array([0.1, 0.4, 0.2, jnp.inf, 0.3])
    w = reward_weights(costs, 5.0)
    np.testing.assert_allclose(effective_sample_size(w), 1.0 / np.sum(np.asarray(w) ** 2), rtol=1e-6)
    np.testing.assert_allclose(effective_sample_size(jnp.full(4, 0.25)), 4.0, rtol=1e-6)
    _, trace = run_search(jax.random.key(2), quad, jnp.zeros(3), make_search_params(3, sigma_eps=1e-2), SearchConfig(6, 4))
    assert trace.ess.shape == (4,) and np.all((trace.ess >= 1.0 - 1e-5) & (trace.ess <= 6.0 + 1e-5))


def test_all_nonfinite_weights_are_zero_not_nan():
    w = reward_weights(jnp.array([jnp.nan, jnp.inf, -jnp.inf]), 3.0)
    np.testing.assert_array_equal(w, [0.0, 0.0, 0.0])
    w = reward_weights(jnp.array([jnp.nan, jnp.inf]), 3.0, "pibb")
    np.testing.assert_array_equal(w, [0.0, 0.0])


def test_theta0_of_the_wrong_size_names_theta0_eager_and_jit():
    params = make_search_params(10)
    with pytest.raises(InvalidInputError, match=r"theta0: expected shape \(10,\), got \(7,\)"):
        run_search(jax.random.key(0), quad, jnp.ones(7), params, SearchConfig(8, 3))
    with pytest.raises(InvalidInputError, match=r"theta0: expected shape \(10,\), got \(2, 10\)"):
        jax.jit(lambda t: run_search(jax.random.key(0), quad, t, params, SearchConfig(8, 3)))(jnp.ones((2, 10)))
    with pytest.raises(InvalidInputError, match="theta0.*NaN"):
        run_search_checked(jax.random.key(0), quad, np.full(10, np.nan), params, SearchConfig(8, 3))


def test_cost_fn_of_the_wrong_output_shape_is_named():
    with pytest.raises(InvalidInputError, match=r"batch_cost_fn output: expected shape \(9,\), got \(9, 10\)"):
        run_search(jax.random.key(0), lambda t: t, jnp.ones(10), make_search_params(10), SearchConfig(8, 3))


def test_sigma_eps_shape_error_reports_the_shape_given():
    with pytest.raises(InvalidInputError, match=r"sigma_eps.*P = 10, got shape \(3,\)"):
        make_search_params(10, sigma_eps=np.ones(3))
    with pytest.raises(InvalidInputError, match=r"sigma_eps.*got shape \(10, 3\)"):
        make_search_params(10, sigma_eps=np.ones((10, 3)))


@pytest.mark.parametrize("kwargs,field", [
    ({"num_rollouts": 2.5}, "num_rollouts"), ({"num_rollouts": 2.0}, "num_rollouts"), ({"num_rollouts": True}, "num_rollouts"),
    ({"num_updates": "3"}, "num_updates"), ({"max_nonfinite_updates": -1}, "max_nonfinite_updates"),
])
def test_search_config_integers_are_integers(kwargs, field):
    with pytest.raises(InvalidInputError, match=field):
        SearchConfig(**kwargs)
    assert type(SearchConfig(num_rollouts=np.int64(4)).num_rollouts) is int


def test_num_params_is_an_integer():
    with pytest.raises(InvalidInputError, match="num_params"):
        make_search_params(2.5)
