"""Tests of jaxhybrid.primitives.gmr against a plain NumPy loop of paper eq. 3-5."""

import jax
import jax.numpy as jnp
import numpy as np
from scipy.stats import multivariate_normal

from jaxhybrid.primitives.gmm import GMM
from jaxhybrid.primitives.gmr import condition, gmr


def _random_gmm(seed, k=3, d=4):
    rng = np.random.default_rng(seed)
    a = rng.normal(size=(k, d, d))
    cov = a @ np.swapaxes(a, -1, -2) + 0.3 * np.eye(d)
    w = rng.uniform(0.5, 1.5, k)
    return GMM(w / w.sum(), rng.normal(size=(k, d)) * 2, cov)


def _numpy_gmr(gmm, x_in, in_dims):
    w, mu, cov = (np.asarray(a, np.float64) for a in gmm)
    i = list(in_dims)
    o = [d for d in range(mu.shape[1]) if d not in i]
    h, means, covs = [], [], []
    for k in range(len(w)):
        sii, soi, soo = cov[k][np.ix_(i, i)], cov[k][np.ix_(o, i)], cov[k][np.ix_(o, o)]
        h.append(w[k] * multivariate_normal(mu[k, i], sii).pdf(x_in))
        gain = soi @ np.linalg.inv(sii)
        means.append(mu[k, o] + gain @ (x_in - mu[k, i]))
        covs.append(soo - gain @ soi.T)
    h = np.array(h) / np.sum(h)
    mean = sum(h[k] * means[k] for k in range(len(w)))
    c = sum(h[k] * (covs[k] + np.outer(means[k], means[k])) for k in range(len(w))) - np.outer(mean, mean)
    return mean, c, h, np.array(means), np.array(covs)


def test_condition_matches_numpy_loop():
    gmm = _random_gmm(0)
    for in_dims, x_in in [((0,), np.array([0.3])), ((1, 3), np.array([-0.5, 1.0])), ((2,), np.array([2.5]))]:
        res = jax.jit(condition, static_argnums=2)(GMM(*(jnp.asarray(a, jnp.float32) for a in gmm)), jnp.asarray(x_in, jnp.float32), in_dims)
        mean, cov, h, cm, cc = _numpy_gmr(gmm, x_in, in_dims)
        np.testing.assert_allclose(np.asarray(res.mean), mean, rtol=1e-4, atol=1e-4)
        np.testing.assert_allclose(np.asarray(res.covariance), cov, rtol=1e-4, atol=1e-4)
        np.testing.assert_allclose(np.asarray(res.responsibilities), h, rtol=1e-4, atol=1e-6)
        np.testing.assert_allclose(np.asarray(res.component_means), cm, rtol=1e-4, atol=1e-4)
        np.testing.assert_allclose(np.asarray(res.component_covariances), cc, rtol=1e-4, atol=1e-4)


def test_condition_float64():
    gmm = _random_gmm(1)
    with jax.enable_x64(True):
        res = condition(GMM(*(jnp.asarray(a, jnp.float64) for a in gmm)), jnp.asarray([0.7], jnp.float64), (0,))
        mean, cov, *_ = _numpy_gmr(gmm, np.array([0.7]), (0,))
        np.testing.assert_allclose(np.asarray(res.mean), mean, rtol=1e-10)
        np.testing.assert_allclose(np.asarray(res.covariance), cov, rtol=1e-10, atol=1e-12)


def test_gmr_vmap_and_jit_equal_loop():
    gmm = _random_gmm(2)
    gj = GMM(*(jnp.asarray(a, jnp.float32) for a in gmm))
    q = np.linspace(-3, 3, 11)
    means, covs = jax.jit(gmr)(gj, jnp.asarray(q[:, None], jnp.float32))
    means_e, _ = gmr(gj, jnp.asarray(q, jnp.float32))
    assert means.shape == (11, 3) and covs.shape == (11, 3, 3)
    np.testing.assert_allclose(np.asarray(means_e), np.asarray(means), atol=1e-5)
    for j, x in enumerate(q):
        mean, cov, *_ = _numpy_gmr(gmm, np.array([x]), (0,))
        np.testing.assert_allclose(np.asarray(means[j]), mean, rtol=1e-4, atol=1e-4)
        np.testing.assert_allclose(np.asarray(covs[j]), cov, rtol=1e-4, atol=1e-4)
        assert np.all(np.linalg.eigvalsh(np.asarray(covs[j], np.float64)) > 0)


def test_far_query_is_finite():
    gmm = GMM(*(jnp.asarray(a, jnp.float32) for a in _random_gmm(3)))
    res = condition(gmm, jnp.asarray([1e4], jnp.float32), (0,))
    for leaf in res:
        assert np.all(np.isfinite(np.asarray(leaf)))


def test_gmr_equals_vmapped_condition():
    gj = GMM(*(jnp.asarray(a, jnp.float32) for a in _random_gmm(4, k=4, d=5)))
    q = jnp.asarray(np.random.default_rng(0).normal(size=(9, 2)), jnp.float32)
    means, covs = jax.jit(gmr, static_argnums=2)(gj, q, (1, 3))
    res = jax.vmap(condition, in_axes=(None, 0, None))(gj, q, (1, 3))
    np.testing.assert_allclose(np.asarray(means), np.asarray(res.mean), rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(np.asarray(covs), np.asarray(res.covariance), rtol=1e-5, atol=1e-5)
