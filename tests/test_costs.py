"""Cost parts of eq. 11-14 against plain NumPy."""

import jax
import jax.numpy as jnp
import numpy as np

from jaxhybrid.methods import costs


def _spd(rng, n, d):
    a = rng.standard_normal((n, d, d))
    return a @ np.swapaxes(a, 1, 2) + 0.1 * np.eye(d)


def test_step_precisions_match_numpy_and_stay_finite_at_zero_phase():
    rng = np.random.default_rng(0)
    n, d, tau, dt, rho = 6, 3, 7.0, 0.01, 1e-2
    cov = _spd(rng, n, d)
    phase = np.array([1.0, 0.6, 0.3, 0.1, 1e-4, 0.0])
    got = np.asarray(costs.step_precisions(jnp.asarray(cov), jnp.asarray(phase), tau, dt, rho))
    step = (dt**2 / tau**2) ** 2 * phase[:, None, None] ** 2 * cov
    floor = rho * max(np.linalg.eigvalsh(c)[-1] for c in step)
    want = np.stack([np.linalg.inv(c + floor * np.eye(d)) for c in step])
    np.testing.assert_allclose(got, want, rtol=2e-3)
    assert np.all(np.isfinite(got))
    # the precision at s = 0 is bounded by 1 / floor
    assert np.max(np.linalg.eigvalsh(got[-1])) <= 1.0001 / floor


def test_mismatch_limits_smoothness_match_numpy():
    rng = np.random.default_rng(1)
    t, d = 9, 4
    a, b = rng.standard_normal((t, d)), rng.standard_normal((t, d))
    prec = _spd(rng, t, d)
    want = sum((a[i] - b[i]) @ prec[i] @ (a[i] - b[i]) for i in range(t))
    np.testing.assert_allclose(costs.mismatch_cost(jnp.asarray(a), jnp.asarray(b), jnp.asarray(prec)), want, rtol=1e-5)

    q = rng.standard_normal((t, d))
    lower = np.array([-1.0, -2.0, -np.inf, 0.0])
    upper = np.array([1.0, 0.5, np.inf, 3.0])
    want_l = sum(((q[i, j] - (lower[j] + upper[j]) / 2) / (upper[j] - lower[j])) ** 2 for i in range(t) for j in (0, 1, 3))
    np.testing.assert_allclose(costs.joint_limit_cost(jnp.asarray(q), jnp.asarray(lower), jnp.asarray(upper)), want_l, rtol=1e-5)
    want_s = sum(np.sum((q[i] - q[i - 1]) ** 2) for i in range(1, t))
    np.testing.assert_allclose(costs.smoothness_cost(jnp.asarray(q)), want_s, rtol=1e-5)


def test_hybrid_cost_is_weighted_sum_and_jits():
    gamma = jnp.array([0.01, 0.1, 1.0])
    parts = jax.jit(costs.hybrid_cost)(gamma, 100.0, 10.0, 1.0)
    np.testing.assert_allclose(parts.total, 3.0, rtol=1e-6)
    np.testing.assert_allclose(parts.mismatch, 100.0)
