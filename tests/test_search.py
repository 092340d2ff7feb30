"""Reward-weighted search (eq. 15), the gradient variant and the CMA-ES baseline."""

import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest

from jaxhybrid.errors import InvalidInputError
from jaxhybrid.methods.gradient import run_gradient
from jaxhybrid.methods.search import SearchConfig, make_search_params, reward_weights, run_search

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
    from jaxhybrid.methods.cmaes import run_cmaes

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


# ------------------------------------------------------------------ the parts of J per update


def quad_parts(thetas):
    """A toy cost in parts: J = 2 a + 0.5 b + c with a, b, c quadratics in theta."""
    from jaxhybrid.methods.costs import CostParts

    a = quad(thetas)
    b = jnp.sum(thetas**2, axis=-1)
    c = jnp.abs(thetas[:, 0])
    return CostParts(total=2 * a + 0.5 * b + c, mismatch=a, limits=b, smoothness=c)


def test_parts_of_a_toy_cost_are_traced_and_the_search_is_unchanged():
    params = make_search_params(3, c=30.0, sigma_eps=1e-2)
    config = SearchConfig(num_rollouts=8, num_updates=5)
    run = jax.jit(run_search, static_argnums=(1, 4))
    theta, trace = run(jax.random.key(2), quad_parts, jnp.zeros(3), params, config)
    theta_tot, trace_tot = run(jax.random.key(2), lambda th: quad_parts(th).total, jnp.zeros(3), params, config)
    np.testing.assert_array_equal(theta, theta_tot)  # the parts do not change the weighting
    np.testing.assert_array_equal(trace.cost, trace_tot.cost)
    assert trace_tot.parts is None and trace.parts.shape == (5, 3)
    th = np.asarray(trace.theta, float)  # NumPy reference at the traced mean thetas
    want = np.stack([np.sum((th - np.asarray(TARGET)) ** 2, -1), np.sum(th**2, -1), np.abs(th[:, 0])], -1)
    np.testing.assert_allclose(trace.parts, want, rtol=1e-5, atol=1e-7)
    np.testing.assert_allclose(np.asarray(trace.parts) @ [2.0, 0.5, 1.0], trace.cost, rtol=1e-5)
    # vmapped over seeds equals one seed at a time
    keys = jax.random.split(jax.random.key(5), 3)
    _, vtrace = jax.jit(jax.vmap(lambda k: run_search(k, quad_parts, jnp.zeros(3), params, config)))(keys)
    for i in range(3):
        np.testing.assert_allclose(vtrace.parts[i], run(keys[i], quad_parts, jnp.zeros(3), params, config)[1].parts,
                                   rtol=1e-6, atol=1e-8)


def test_parts_of_a_wrong_shape_name_the_part():
    from jaxhybrid.methods.costs import CostParts

    params = make_search_params(3, sigma_eps=1e-2)
    bad = lambda th: CostParts(*(jnp.sum(th, -1),) * 3, jnp.zeros(2))  # noqa: E731
    with pytest.raises(InvalidInputError, match="smoothness"):
        run_search(jax.random.key(0), bad, jnp.zeros(3), params, SearchConfig(num_rollouts=4, num_updates=2))


def test_hybrid_parts_sum_to_the_trace_cost_and_equal_evaluate_rollout():
    """On a planar arm: ``batch_cost_parts`` in the search; its traced parts, weighted by gamma, give
    the traced cost, and equal an independent ``evaluate_rollout`` at every traced mean theta."""
    import jaxhybrid as jh
    from jaxhybrid.methods import hybrid
    from tests.test_policy import _planar_demos

    robot = jh.planar_arm(3)
    demos = _planar_demos(robot, num=3)
    policy = jh.HybridPolicy.fit(demos, robot, num_components=2)
    kin, model, ns, hp, hc = policy.kin, policy.model, policy.nullspace, policy.params, policy.config
    hp = hp._replace(gamma=jnp.asarray([0.3, 2.0, 5.0], hp.gamma.dtype))  # every part visible in the total
    problem = policy.problem(np.asarray(demos.cartesian[0, -1]) + [0.02, 0.0, 0.0])
    params = make_search_params(ns.num_params, c=3.0, sigma_eps=1e-2)
    config = SearchConfig(num_rollouts=6, num_updates=4)

    def search(key, parts: bool):
        fn = hybrid.batch_cost_parts if parts else hybrid.batch_cost
        return run_search(key, lambda th: fn(kin, model, problem, th, ns, hp, hc), jnp.zeros(ns.num_params), params, config)

    theta, trace = jax.jit(search, static_argnums=1)(jax.random.key(1), True)
    theta_tot, trace_tot = jax.jit(search, static_argnums=1)(jax.random.key(1), False)
    np.testing.assert_allclose(theta, theta_tot, rtol=1e-6, atol=1e-9)
    np.testing.assert_allclose(trace.cost, trace_tot.cost, rtol=1e-6)
    assert trace.parts.shape == (4, 3) and np.all(np.asarray(trace.parts) > 0)
    np.testing.assert_allclose(np.asarray(trace.parts, float) @ np.asarray(hp.gamma, float), trace.cost, rtol=1e-5)
    rollout_cost = jax.jit(lambda th: hybrid.evaluate_rollout(kin, model, problem, th, ns, hp, hc).cost)  # one compile
    for u in range(4):
        ref = rollout_cost(trace.theta[u])
        np.testing.assert_allclose(trace.parts[u], [ref.mismatch, ref.limits, ref.smoothness], rtol=1e-5, err_msg=f"update {u}")
        np.testing.assert_allclose(trace.cost[u], ref.total, rtol=1e-5)
    assert np.ptp(np.asarray(trace.parts)[:, 0]) > 0  # the search moves theta, so the parts change
