"""Per-sample weights in EM, and demonstrations padded with weight-0 copies (one compile per bucket of M)."""

import numpy as np
import pytest
import jax
import jax.numpy as jnp

import jaxhybrid as jh
from jaxhybrid.methods import hybrid
from jaxhybrid.primitives import pdmp
from jaxhybrid.primitives.dmp import make_dmp_params
from jaxhybrid.errors import InvalidInputError
from jaxhybrid.primitives.gmm import GMM, EMConfig, em_step, fit_gmm, init_kbins, moments_from_responsibilities

TOL64 = 1e-7
fit_jit = jax.jit(fit_gmm, static_argnames="config")
pdmp_jit = jax.jit(pdmp.fit_prob_dmp, static_argnames=("num_components", "em_config"))


def _three_clusters(seed=0, n=60):
    rng = np.random.default_rng(seed)
    x = np.concatenate([rng.normal(c, s, size=(n, 2)) for c, s in ((0.0, 0.5), (4.0, 0.8), (8.0, 0.4))])
    return x[rng.permutation(len(x))]


def _close(a, b, rtol=1e-5, atol=1e-6):
    for u, v in zip(jax.tree.leaves(a), jax.tree.leaves(b)):
        np.testing.assert_allclose(np.asarray(u), np.asarray(v), rtol=rtol, atol=atol)


def test_unit_weights_match_unweighted():
    """weights=None is the old code path; all-one weights give the same numbers to float rounding."""
    x = jnp.asarray(_three_clusters(), jnp.float32)
    ones = jnp.ones(x.shape[0], jnp.float32)
    init0, init1 = init_kbins(x, 3, 1e-4), init_kbins(x, 3, 1e-4, weights=ones)
    _close(init1, init0)
    resp = jax.nn.softmax(jax.random.normal(jax.random.key(1), (x.shape[0], 3)), axis=-1)
    _close(moments_from_responsibilities(x, resp, 1e-4, ones), moments_from_responsibilities(x, resp, 1e-4))
    (g0, ll0), (g1, ll1) = em_step(init0, x, 1e-4), em_step(init0, x, 1e-4, ones)
    _close(g1, g0)
    np.testing.assert_allclose(ll1, ll0, rtol=1e-6)
    (a, ia), (b, ib) = fit_jit(x, init0, config=EMConfig(), reg=1e-4), fit_jit(x, init1, config=EMConfig(), reg=1e-4,
                                                                                  weights=ones)
    _close(b, a, rtol=1e-4, atol=1e-5)
    np.testing.assert_allclose(ib.log_likelihood, ia.log_likelihood, rtol=1e-5)
    assert int(ib.num_iter) == int(ia.num_iter) and int(ib.num_empty) == int(ia.num_empty) == 0


def test_zero_weight_samples_have_no_influence():
    """Rows of weight 0 -- far outliers, even NaN -- change nothing: init, EM, likelihood, diagnostics."""
    with jax.enable_x64(True):
        x = jnp.asarray(_three_clusters(2))
        junk = jnp.asarray(np.r_[np.full((5, 2), 1e3), np.full((3, 2), np.nan)])
        xp = jnp.concatenate([x[:70], junk, x[70:]])
        w = jnp.concatenate([jnp.ones(70), jnp.zeros(8), jnp.ones(x.shape[0] - 70)])
        ref_init = init_kbins(x, 3, 1e-6)
        init = init_kbins(xp, 3, 1e-6, weights=w)
        _close(init, ref_init, rtol=1e-10, atol=1e-12)
        ref, ref_info = fit_gmm(x, ref_init, EMConfig(), 1e-6)
        got, info = jax.jit(fit_gmm, static_argnames="config")(xp, init, EMConfig(), 1e-6, weights=w)
        _close(got, ref, rtol=1e-8, atol=1e-10)
        for name in ("log_likelihood", "num_iter", "converged", "singular", "num_empty"):
            np.testing.assert_allclose(getattr(info, name), getattr(ref_info, name), rtol=1e-10)


def test_integer_weights_equal_duplicated_samples_and_sklearn():
    """Weight 2 == the sample twice: against our own fit on duplicated rows and scikit-learn's EM."""
    sk = pytest.importorskip("sklearn.mixture")
    with jax.enable_x64(True):
        x = _three_clusters(3, n=40)
        w = np.random.default_rng(4).integers(0, 4, size=len(x))  # weights 0..3
        dup = np.repeat(x, w, axis=0)
        init_w = init_kbins(jnp.asarray(x), 3, 1e-6, weights=jnp.asarray(w, float))
        init_d = init_kbins(jnp.asarray(dup), 3, 1e-6)
        _close(init_w, init_d, rtol=1e-9, atol=1e-12)  # equal-mass bins == array_split of the duplicated data
        cfg = EMConfig(max_iter=50, tol=0.0)
        got, info = fit_gmm(jnp.asarray(x), init_w, cfg, 1e-6, weights=jnp.asarray(w, float))
        gm = sk.GaussianMixture(3, covariance_type="full", reg_covar=1e-6, max_iter=50, tol=0.0,
                                weights_init=np.asarray(init_d.weights), means_init=np.asarray(init_d.means),
                                precisions_init=np.linalg.inv(np.asarray(init_d.covariances)))
        with pytest.warns(Warning):  # tol=0: scikit-learn reports non-convergence
            gm.fit(dup)
        np.testing.assert_allclose(got.weights, gm.weights_, rtol=1e-7)
        np.testing.assert_allclose(got.means, gm.means_, rtol=1e-7, atol=1e-9)
        np.testing.assert_allclose(got.covariances, gm.covariances_, rtol=1e-7, atol=1e-9)
        np.testing.assert_allclose(info.log_likelihood, gm.lower_bound_, rtol=1e-9)
        assert int(info.num_iter) == gm.n_iter_ == 50


def test_num_empty_counts_weighted_mass():
    """A component holding only 0.5 samples' worth of weight is empty (mass = weights * sum(w), not N)."""
    x = jnp.asarray([[0.0, 0.0], [0.1, 0.0], [0.0, 0.1], [10.0, 10.0]], jnp.float32)
    init = GMM(jnp.asarray([0.5, 0.5]), jnp.asarray([[0.0, 0.0], [10.0, 10.0]]), jnp.stack([jnp.eye(2)] * 2))
    _, info_n = fit_gmm(x, init, EMConfig(max_iter=5), 1e-3)
    _, info_w = fit_gmm(x, init, EMConfig(max_iter=5), 1e-3, weights=jnp.asarray([1.0, 1.0, 1.0, 0.5]))
    assert int(info_n.num_empty) == 0 and int(info_w.num_empty) == 1


def test_weighted_fit_jit_and_vmap_match_plain():
    x = jnp.asarray(_three_clusters(5, n=30), jnp.float32)
    ws = jnp.asarray(np.random.default_rng(6).uniform(0.0, 2.0, size=(3, x.shape[0])), jnp.float32)
    inits = jax.vmap(lambda w: init_kbins(x, 3, 1e-4, weights=w))(ws)
    batched, binfo = jax.jit(jax.vmap(lambda i, w: fit_gmm(x, i, EMConfig(max_iter=20), 1e-4, weights=w)))(inits, ws)
    for b in range(3):
        init = jax.tree.map(lambda a: a[b], inits)
        plain, info = fit_gmm(x, init, EMConfig(max_iter=20), 1e-4, weights=ws[b])
        _close(jax.tree.map(lambda a: a[b], batched), plain, rtol=2e-4, atol=1e-5)
        np.testing.assert_allclose(binfo.log_likelihood[b], info.log_likelihood, rtol=1e-5)


def test_demo_bucket_and_pad_demos():
    assert [pdmp.demo_bucket(m) for m in (1, 2, 3, 4, 5, 8, 9)] == [1, 2, 4, 4, 8, 8, 16]
    a, b = np.arange(3 * 2 * 1).reshape(3, 2, 1), np.arange(3 * 2 * 2).reshape(3, 2, 2)
    (pa, pb), w = pdmp.pad_demos(a, b)
    assert pa.shape == (4, 2, 1) and pb.shape == (4, 2, 2)
    np.testing.assert_array_equal(w, [1, 1, 1, 0])
    np.testing.assert_array_equal(pa[3], a[0])
    (pa,), w = pdmp.pad_demos(a, size=7)
    assert pa.shape[0] == 7 and w.sum() == 3
    for bad, field in ((lambda: pdmp.demo_bucket(0), "num_demos"), (lambda: pdmp.pad_demos(a, size=2), "size"),
                       (lambda: pdmp.pad_demos(a, b[:2]), "arrays[1]")):
        with pytest.raises(InvalidInputError) as err:
            bad()
        assert err.value.field == field


@pytest.fixture(scope="module")
def coman_demos():
    from jaxhybrid.paper.coman import coman
    from jaxhybrid.paper.teacher import coman_teacher
    robot = coman()
    teacher = coman_teacher(robot, "handshake", duration=7.0, num_steps=120)
    t, x, q, _ = teacher.demonstrations([0.25, -0.2, 0.15], 4)
    return robot, np.asarray(t), np.asarray(x), np.asarray(q)


def test_padded_prob_dmp_equals_unpadded_coman(coman_demos):
    """3 COMAN demos padded to 4 with a weight-0 copy: same GMM and GMR as the 3 alone.

    In float64, to 1e-9 (float32: see the fit_model test below).
    """
    _, t, x, q = coman_demos
    dt = float(np.median(np.diff(t[:3], axis=-1)))
    for dim, demos in ((3, x[:3]), (10, q[:3])):
        p = make_dmp_params(dim, tau=7.0, dt=dt)
        (padded,), w = pdmp.pad_demos(demos)
        assert padded.shape[0] == 4
        with jax.enable_x64(True):
            ref, ref_info = pdmp_jit(p, jnp.asarray(demos), num_components=4, em_config=EMConfig())
            got, info = pdmp_jit(p, jnp.asarray(padded), num_components=4, em_config=EMConfig(),
                                 demo_weights=jnp.asarray(w))
            for a, b in ((got.gmm, ref.gmm), (got.forcing_mean, ref.forcing_mean), (got.forcing_cov, ref.forcing_cov)):
                for u, v in zip(jax.tree.leaves(a), jax.tree.leaves(b)):
                    np.testing.assert_allclose(u, v, rtol=1e-9, atol=1e-9 * float(np.abs(v).max()))
            assert int(info.num_iter) == int(ref_info.num_iter)


@jax.enable_x64(True)
def test_fit_model_three_and_four_demos_share_one_compile(coman_demos):
    """fit_model pads M=3 to 4: the jitted fit compiles once (per space) for both, and the padded
    model equals the unpadded one (pad_demos=False). In float64: in float32 the demos' order alone moves
    an EM result by up to ~1e-3 of its scale, depending on the compiler's operation order."""
    robot, t, x, q = coman_demos
    kin = robot.chain()
    # settings used by no other test: cold cache; a fixed number of states (the automatic choice, with its
    # padded demos, is test_model_selection's)
    config = hybrid.HybridConfig(num_components=4, em=EMConfig(max_iter=40, tol=1e-6))
    demos3 = jh.make_demonstrations(list(t[:3]), list(x[:3]), list(q[:3]))
    demos4 = jh.make_demonstrations(list(t), list(x), list(q))
    before = hybrid._fit_jit._cache_size()
    model3, infos3 = hybrid.fit_model(demos3, robot, kin, config=config)
    after3 = hybrid._fit_jit._cache_size()
    model4, _ = hybrid.fit_model(demos4, robot, kin, config=config)
    after4 = hybrid._fit_jit._cache_size()
    assert after3 - before == 2  # one compile per space (Cartesian, joint)
    assert after4 == after3  # 4 demos reuse the compile of 3 padded to 4
    plain3, plain_infos3 = hybrid.fit_model(demos3, robot, kin, config=config, pad_demos=False)
    assert hybrid._fit_jit._cache_size() == after4 + 2  # unpadded M=3 is a new shape
    assert model3.q_start.dtype == jnp.float64
    for got, ref in ((model3.cart, plain3.cart), (model3.joint, plain3.joint)):
        for a, b in ((got.gmm, ref.gmm), (got.forcing_mean, ref.forcing_mean), (got.forcing_cov, ref.forcing_cov)):
            for u, v in zip(jax.tree.leaves(a), jax.tree.leaves(b)):
                np.testing.assert_allclose(u, v, atol=TOL64 * float(np.abs(v).max()))
    per_demo = ("q_demos", "demo_weight")  # one row per fitted demo: the padded model has a weight-0 copy more
    for a, b in zip(jax.tree.leaves(model3._replace(**{f: None for f in per_demo})),
                    jax.tree.leaves(plain3._replace(**{f: None for f in per_demo}))):
        np.testing.assert_allclose(a, b, atol=TOL64 * max(float(np.abs(b).max()), 1e-6))
    w = np.asarray(model3.demo_weight)
    np.testing.assert_array_equal(w > 0, [True, True, True, False])
    np.testing.assert_allclose(np.asarray(model3.q_demos)[w > 0], np.asarray(plain3.q_demos), rtol=1e-6)
    np.testing.assert_allclose(model3.q_final_mean, np.mean(q[:3, -1], axis=0), rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(model3.x_demo_mean, np.mean(x[:3], axis=0), rtol=1e-5, atol=1e-6)
    for a, b in zip(infos3, plain_infos3):
        np.testing.assert_allclose(a.log_likelihood, b.log_likelihood, rtol=1e-4)


def test_fit_model_too_many_components_named_before_padding(coman_demos):
    """Padding adds rows, so fit_model checks num_components against the real samples itself."""
    robot, t, x, q = coman_demos
    demos = jh.make_demonstrations(list(t[:3, :3]), list(x[:3, :3]), list(q[:3, :3]))  # 3 demos of 3 samples
    with pytest.raises(InvalidInputError) as err:  # padded to 4 demos = 12 rows, but only 9 are real
        hybrid.fit_model(demos, robot, robot.chain(), config=hybrid.HybridConfig(num_components=10))
    assert err.value.field == "num_components" and "9 samples" in str(err.value)
