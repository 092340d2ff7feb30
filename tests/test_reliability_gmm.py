"""Reliability of the GMM/EM fit and the DMP builder (issue 10): flags instead of NaN, warnings, clear errors."""

import warnings

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxhybrid.primitives.dmp import make_dmp_params
from jaxhybrid.errors import ConvergenceWarning, InvalidInputError
from jaxhybrid.primitives.gmm import GMM, EMConfig, EMInfo, fit_gmm, fit_gmm_checked, init_kbins, init_kmeans_pp, warn_if_degenerate

fit_jit = jax.jit(fit_gmm, static_argnames="config")


def _clusters(n_per=40, seed=0):
    rng = np.random.default_rng(seed)
    centres = np.array([[0.0, 0.0], [5.0, 5.0], [10.0, 0.0]])
    return np.concatenate([c + rng.normal(scale=0.5, size=(n_per, 2)) for c in centres]).astype(np.float32)


def _finite(tree):
    return all(bool(np.all(np.isfinite(np.asarray(leaf)))) for leaf in jax.tree.leaves(tree))


def test_jitted_fit_with_reg0_on_degenerate_data_is_flagged_not_nan():
    x = np.c_[_clusters(), np.ones(120, np.float32)]  # a constant column: every covariance is singular
    xj = jnp.asarray(x)
    gmm, info = fit_jit(xj, init_kbins(xj, 3, 0.0), config=EMConfig(), reg=0.0)
    assert bool(info.singular) and not bool(info.converged)
    assert _finite(gmm)  # the last regular mixture, not NaN
    # the same data with a regulariser fits cleanly
    gmm, info = fit_jit(xj, init_kbins(xj, 3, 1e-3), config=EMConfig(), reg=1e-3)
    assert not bool(info.singular) and bool(info.converged) and _finite(gmm)


def test_singular_initial_mixture_is_flagged_with_nan_likelihood():
    xj = jnp.asarray(_clusters())
    init = init_kbins(xj, 3, 1e-3)
    init = init._replace(covariances=init.covariances.at[1].set(jnp.zeros((2, 2))))
    gmm, info = fit_jit(xj, init, config=EMConfig(), reg=1e-3)
    assert bool(info.singular) and int(info.num_iter) == 0 and np.isnan(float(info.log_likelihood))


def test_flags_survive_vmap():
    xs = jnp.stack([jnp.asarray(_clusters(seed=s)) for s in range(2)])
    xs = xs.at[1, :, 1].set(0.0)  # the second problem is degenerate
    inits = jax.vmap(lambda x: init_kbins(x, 3, 0.0))(xs)
    _, info = jax.jit(jax.vmap(lambda x, g: fit_gmm(x, g, EMConfig(), 0.0)))(xs, inits)
    np.testing.assert_array_equal(info.singular, [False, True])


def test_checked_fit_warns_when_unconverged():
    with pytest.warns(ConvergenceWarning, match="did not converge in max_iter=2"):
        blob = np.random.default_rng(1).normal(size=(200, 2))  # one blob, three components: EM is slow
        _, info = fit_gmm_checked(blob, 3, config=EMConfig(max_iter=2))
    assert not bool(info.converged)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        _, info = fit_gmm_checked(_clusters(), 3)  # a converged fit is silent
    assert bool(info.converged)


def test_checked_fit_warns_about_empty_components():
    x = _clusters()
    far = GMM(jnp.array([0.5, 0.25, 0.25]), jnp.array([[5.0, 2.0], [1e3, 1e3], [-1e3, 1e3]]), jnp.tile(jnp.eye(2), (3, 1, 1)))
    with pytest.warns(ConvergenceWarning, match=r"2 component\(s\) ended with weight ~0"):
        _, info = fit_gmm_checked(x, 3, init=far)
    assert int(info.num_empty) == 2


def test_warn_if_degenerate_reports_singular():
    info = EMInfo(jnp.nan, jnp.int32(4), jnp.bool_(False), jnp.bool_(True), jnp.int32(0))
    with pytest.warns(ConvergenceWarning, match="joint GMM.*singular after 4|joint GMM.*after 4 iterations.*singular"):
        warn_if_degenerate(info, EMConfig(), "joint GMM")


def test_too_many_components_and_one_sample_fits_are_refused():
    x = np.random.default_rng(0).normal(size=(90, 2))
    with pytest.raises(InvalidInputError, match="x: has 90 samples, fewer than num_components=100"):
        fit_gmm_checked(x, 100)
    with pytest.raises(InvalidInputError, match="x: has 1 sample"):
        fit_gmm_checked(x[:1], 1)
    # the pure initialisations check the static sizes too, also under jit
    with pytest.raises(InvalidInputError, match="num_components: is 100, more than the 90 samples"):
        jax.jit(lambda x: init_kbins(x, 100))(jnp.asarray(x))
    with pytest.raises(InvalidInputError, match="num_components: is 100"):
        init_kmeans_pp(jax.random.key(0), jnp.asarray(x), 100)
    with pytest.raises(InvalidInputError, match="x: has 1 sample"):
        init_kbins(jnp.asarray(x[:1]), 1)
    with pytest.raises(InvalidInputError, match="num_components: must be an integer"):
        fit_gmm_checked(x, 2.5)


def test_gmm_init_errors_name_the_component():
    x = _clusters()
    gmm, _ = fit_gmm_checked(x, 3)
    cov = np.array(gmm.covariances)
    cov[2] = -cov[2]
    with pytest.raises(InvalidInputError, match=r"init.covariances\[2\]: must be positive-definite \(component 2"):
        fit_gmm_checked(x, 3, init=gmm._replace(covariances=cov))
    cov = np.array(gmm.covariances)
    cov[1, 0, 1] += 1.0
    with pytest.raises(InvalidInputError, match=r"init.covariances\[1\]: must be symmetric"):
        fit_gmm_checked(x, 3, init=gmm._replace(covariances=cov))
    with pytest.raises(InvalidInputError, match=r"init.weights\[0\]: must be positive"):
        fit_gmm_checked(x, 3, init=gmm._replace(weights=np.array([-0.2, 0.6, 0.6])))
    with pytest.raises(InvalidInputError, match=r"init.means: expected shape \(3, 2\), got \(2, 2\)"):
        fit_gmm_checked(x, 3, init=gmm._replace(means=gmm.means[:2]))


@pytest.mark.parametrize("kwargs,field,text", [
    ({"tau": 1.0, "dt": 2.0}, "dt", "longer than the movement duration tau"),
    ({"tau": 1.0, "dt": 0.2, "kp": 1e4}, "dt", "unstable for dimension 0"),
    ({"tau": 1.0, "dt": 0.01, "kp": [400.0, 4e5]}, "dt", "unstable for dimension 1"),
    ({"tau": -1.0, "dt": 0.01}, "tau", "positive"),
    ({"tau": [1.0, 2.0], "dt": 0.01}, "tau", "dimensions"),
    ({"tau": True, "dt": 0.01}, "tau", "number"),
    ({"tau": 1.0, "dt": 0.01, "alpha": 100.0}, "alpha", "overflows float32"),
])
def test_dmp_params_name_the_field(kwargs, field, text):
    with pytest.raises(InvalidInputError, match=text) as exc:
        make_dmp_params(2, **kwargs)
    assert exc.value.field == field


def test_dmp_dim_is_an_integer():
    with pytest.raises(InvalidInputError, match="dim: must be an integer"):
        make_dmp_params(2.0, dt=0.01)
    make_dmp_params(2, tau=7.0, dt=7.0 / 99)  # the paper's setting passes
