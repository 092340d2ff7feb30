"""Tests of jaxhybrid.primitives.gmm against scikit-learn and SciPy."""

import warnings

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.stats import multivariate_normal
from sklearn.mixture import GaussianMixture

from jaxhybrid.errors import InvalidInputError
from jaxhybrid.primitives.gmm import (
    GMM, EMConfig, component_log_densities, em_step, fit_gmm, fit_gmm_checked, init_kbins, init_kmeans_pp,
    log_likelihood,
)

fit_jit = jax.jit(fit_gmm, static_argnames="config")


def _data(seed=0, n_per=150, dim=3):
    rng = np.random.default_rng(seed)
    centers = np.array([[0.0] * dim, [4.0] + [1.0] * (dim - 1), [8.0] + [-2.0] * (dim - 1)])
    blocks = []
    for c in centers:
        a = rng.normal(size=(dim, dim)) * 0.5
        blocks.append(c + rng.normal(size=(n_per, dim)) @ a.T + 0.1 * rng.normal(size=(n_per, dim)))
    return np.concatenate(blocks)


def _sklearn_fit(x, init, max_iter, tol, reg):
    prec = np.linalg.inv(np.asarray(init.covariances, np.float64))
    w = np.asarray(init.weights, np.float64)
    gm = GaussianMixture(
        len(init.weights), covariance_type="full", tol=tol, max_iter=max_iter, reg_covar=reg,
        weights_init=w / w.sum(), means_init=np.asarray(init.means, np.float64),
        precisions_init=0.5 * (prec + np.swapaxes(prec, -1, -2)), init_params="random_from_data",
    )
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        gm.fit(np.asarray(x, np.float64))
    return gm


def test_log_densities_vs_scipy():
    x = _data()
    gmm = init_kbins(jnp.asarray(x, jnp.float32), 3)
    got = np.asarray(component_log_densities(gmm, jnp.asarray(x, jnp.float32)))
    want = np.stack([
        np.log(float(gmm.weights[k])) + multivariate_normal(np.asarray(gmm.means[k]), np.asarray(gmm.covariances[k])).logpdf(x)
        for k in range(3)
    ], axis=1)
    np.testing.assert_allclose(got, want, rtol=1e-4, atol=1e-3)
    np.testing.assert_allclose(np.asarray(log_likelihood(gmm, jnp.asarray(x, jnp.float32))),
                               np.logaddexp.reduce(want, axis=1), rtol=1e-4, atol=1e-3)


@pytest.mark.parametrize("tol,max_iter", [(0.0, 30), (1e-6, 200)])
def test_em_matches_sklearn_float32(tol, max_iter):
    x = _data()
    xj = jnp.asarray(x, jnp.float32)
    init = init_kbins(xj, 3)
    gmm, info = fit_jit(xj, init, config=EMConfig(max_iter=max_iter, tol=tol), reg=1e-6)
    gm = _sklearn_fit(x, init, max_iter, tol, 1e-6)
    np.testing.assert_allclose(float(info.log_likelihood), gm.lower_bound_, rtol=1e-4)
    if tol == 0.0:
        assert int(info.num_iter) == max_iter and not bool(info.converged)
    else:
        assert bool(info.converged) == gm.converged_
    np.testing.assert_allclose(np.asarray(gmm.weights), gm.weights_, atol=1e-4)
    np.testing.assert_allclose(np.asarray(gmm.means), gm.means_, atol=1e-3)
    np.testing.assert_allclose(np.asarray(gmm.covariances), gm.covariances_, atol=1e-3)
    # final score of our parameters equals sklearn's score of its parameters
    np.testing.assert_allclose(float(jnp.mean(log_likelihood(gmm, xj))), gm.score(x), rtol=1e-4)


def test_em_matches_sklearn_float64():
    x = _data(seed=1)
    with jax.enable_x64(True):
        xj = jnp.asarray(x, jnp.float64)
        init = init_kbins(xj, 3)
        gmm, info = fit_jit(xj, init, config=EMConfig(max_iter=25, tol=0.0), reg=1e-6)
        gm = _sklearn_fit(x, init, 25, 0.0, 1e-6)
        assert gmm.means.dtype == jnp.float64
        np.testing.assert_allclose(float(info.log_likelihood), gm.lower_bound_, rtol=1e-8)
        np.testing.assert_allclose(np.asarray(gmm.weights), gm.weights_, rtol=1e-8, atol=1e-10)
        np.testing.assert_allclose(np.asarray(gmm.means), gm.means_, rtol=1e-8, atol=1e-9)
        np.testing.assert_allclose(np.asarray(gmm.covariances), gm.covariances_, rtol=1e-8, atol=1e-9)


def test_em_step_log_likelihood_is_of_old_gmm():
    xj = jnp.asarray(_data(), jnp.float32)
    g0 = init_kbins(xj, 3)
    g1, ll = em_step(g0, xj, 1e-6)
    np.testing.assert_allclose(float(ll), float(jnp.mean(log_likelihood(g0, xj))), rtol=1e-6)
    assert float(jnp.mean(log_likelihood(g1, xj))) >= float(ll) - 1e-5  # EM never decreases the likelihood


@jax.enable_x64(True)
def test_jit_equals_eager_and_vmap_equals_loop():
    """In float64: 40 EM iterations amplify float32 rounding (a different operation order in the
    batched, single and eager programs) to ~1e-3 of the means, which would hide a real difference."""
    xs = jnp.stack([jnp.asarray(_data(seed=s), jnp.float64) for s in (2, 3)])
    inits = jax.vmap(lambda x: init_kbins(x, 3))(xs)
    cfg = EMConfig(max_iter=40, tol=1e-5)
    batched, binfo = jax.jit(jax.vmap(lambda x, g: fit_gmm(x, g, cfg)))(xs, inits)
    for i in range(2):
        init_i = GMM(*(a[i] for a in inits))
        single, sinfo = fit_jit(xs[i], init_i, config=cfg)
        eager, einfo = fit_gmm(xs[i], init_i, cfg)
        assert single.means.dtype == jnp.float64
        np.testing.assert_allclose(np.asarray(batched.means[i]), np.asarray(single.means), atol=1e-9)
        np.testing.assert_allclose(np.asarray(batched.covariances[i]), np.asarray(single.covariances), atol=1e-9)
        assert int(binfo.num_iter[i]) == int(sinfo.num_iter)
        np.testing.assert_allclose(np.asarray(eager.means), np.asarray(single.means), atol=1e-9)
        assert int(einfo.num_iter) == int(sinfo.num_iter)


def test_no_recompile_on_second_call():
    traces = []

    def counted(x, g):
        traces.append(1)
        return fit_gmm(x, g, EMConfig(max_iter=5))

    f = jax.jit(counted)
    xj = jnp.asarray(_data(), jnp.float32)
    g = init_kbins(xj, 3)
    f(xj, g)
    f(xj + 1.0, g)
    assert len(traces) == 1


def test_kbins_init_bins_by_first_column():
    rng = np.random.default_rng(0)
    t = rng.permutation(np.linspace(0, 1, 103))
    x = np.stack([t, np.sin(3 * t), t**2], axis=1)
    g = init_kbins(jnp.asarray(x, jnp.float32), 4)
    order = np.argsort(t)
    for k, idx in enumerate(np.array_split(order, 4)):
        np.testing.assert_allclose(np.asarray(g.means[k]), x[idx].mean(0), atol=1e-5)
        np.testing.assert_allclose(np.asarray(g.covariances[k]), np.cov(x[idx].T, bias=True) + 1e-6 * np.eye(3), atol=1e-5)
        np.testing.assert_allclose(float(g.weights[k]), len(idx) / 103, atol=1e-6)
    assert np.all(np.diff(np.asarray(g.means[:, 0])) > 0)


def test_kmeans_pp_init_finds_clusters():
    x = jnp.asarray(_data(), jnp.float32)
    g = init_kmeans_pp(jax.random.key(0), x, 3)
    assert np.all(np.isfinite(np.asarray(g.covariances)))
    np.testing.assert_allclose(np.sort(np.asarray(g.weights)), [1 / 3] * 3, atol=0.05)
    np.testing.assert_allclose(np.sort(np.asarray(g.means[:, 0])), [0.0, 4.0, 8.0], atol=0.5)
    np.testing.assert_allclose(float(jnp.sum(g.weights)), 1.0, atol=1e-5)


def test_collapsing_component_stays_finite():
    # Two identical points in their own component: covariance collapses to reg * I.
    x = np.concatenate([_data(n_per=50), np.full((2, 3), 30.0)])
    xj = jnp.asarray(x, jnp.float32)
    init = init_kmeans_pp(jax.random.key(1), xj, 5)
    gmm, info = fit_jit(xj, init, config=EMConfig(max_iter=50), reg=1e-6)
    for leaf in jax.tree.leaves((gmm, info)):
        assert np.all(np.isfinite(np.asarray(leaf)))


def test_checked_fit_and_errors():
    x = _data()
    gmm, info = fit_gmm_checked(x, 3)
    assert gmm.means.shape == (3, 3) and np.isfinite(float(info.log_likelihood))
    gmm2, _ = fit_gmm_checked(x, 3, init="kmeans++", key=jax.random.key(0))
    np.testing.assert_allclose(np.sort(np.asarray(gmm2.means[:, 0])), np.sort(np.asarray(gmm.means[:, 0])), atol=0.2)
    gmm3, _ = fit_gmm_checked(x, 3, init=gmm, config=EMConfig(max_iter=3))
    bad = x.copy()
    bad[3, 1] = np.nan
    cases = [
        (dict(x=bad, num_components=3), "x"),
        (dict(x=x[:2], num_components=3), "x"),
        (dict(x=x[:, 0], num_components=3), "x"),
        (dict(x=x, num_components=0), "num_components"),
        (dict(x=x, num_components=3, reg=0.0), "reg"),
        (dict(x=x, num_components=3, init="foo"), "init"),
        (dict(x=x, num_components=3, init="kmeans++"), "key"),
        (dict(x=x, num_components=3, config="fast"), "config"),
    ]
    for kwargs, field in cases:
        with pytest.raises(InvalidInputError) as exc:
            fit_gmm_checked(kwargs.pop("x"), kwargs.pop("num_components"), **kwargs)
        assert exc.value.field == field and str(exc.value).startswith(field)
    with pytest.raises(InvalidInputError, match="max_iter"):
        EMConfig(max_iter=0)
    with pytest.raises(InvalidInputError, match="tol"):
        EMConfig(tol=-1.0)
    with pytest.raises(InvalidInputError, match="init.covariances"):
        fit_gmm_checked(x, 3, init=gmm._replace(covariances=-gmm.covariances))
