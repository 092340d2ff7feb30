"""Choosing the GMM states and regulariser from the demonstrations (jaxhybrid.primitives.selection)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.stats import multivariate_normal

from jaxhybrid.errors import InvalidInputError
from jaxhybrid.primitives.dmp import make_dmp_params
from jaxhybrid.primitives.gmm import EMConfig
from jaxhybrid.primitives.gmr import gmr
from jaxhybrid.primitives.pdmp import fit_forcing_gmm, fit_prob_dmp, forcing_dataset
from jaxhybrid.primitives.selection import ComponentSelection, select_components


def _demos(m=5, n=40, seed=0):
    rng = np.random.default_rng(seed)
    t = np.linspace(0.0, 1.0, n)
    out = []
    for _ in range(m):
        a, b, c = rng.normal(1.0, 0.15, 3)
        out.append(np.stack([np.sin(3 * t * a) * b, np.cos(2 * t) * c + t ** 2, t ** 3 * a - 0.2 * t], -1))
    return jnp.asarray(np.stack(out)), make_dmp_params(3, tau=1.0, dt=float(t[1] - t[0]))


def test_switched_off_slots_fit_as_the_smaller_mixture():
    """k active of 5 slots equals the plain K = k fit (float64, EM to tight tolerance), weights of the rest 0."""
    with jax.enable_x64(True):
        demos, p = _demos()
        demos = demos.astype(jnp.float64)
        p = jax.tree.map(lambda x: jnp.asarray(x, jnp.float64) if isinstance(x, jax.Array) else x, p)
        em = EMConfig(max_iter=2000, tol=1e-12)
        w = jnp.array([1.0, 1.0, 0.0, 1.0, 1.0])
        fit = jax.jit(fit_prob_dmp, static_argnames=("num_components", "em_config"))
        for k in (1, 3):
            plain, _ = fit(p, demos, num_components=k, em_config=em, demo_weights=w)
            slots, info = fit(p, demos, num_components=5, em_config=em, demo_weights=w, num_active=k)
            np.testing.assert_array_equal(np.asarray(slots.gmm.weights[k:]), 0.0)
            np.testing.assert_allclose(slots.gmm.weights[:k], plain.gmm.weights, rtol=1e-6, atol=1e-9)
            np.testing.assert_allclose(slots.forcing_mean, plain.forcing_mean, rtol=1e-6, atol=1e-8)
            np.testing.assert_allclose(slots.forcing_cov, plain.forcing_cov, rtol=1e-6, atol=1e-10)
            assert int(info.num_empty) == 0


def _reference_scores(p, demos, sel: ComponentSelection, em: EMConfig):
    """The held-out scores by a plain loop: one static-K fit per candidate and fold, SciPy densities."""
    m, n = demos.shape[:2]
    data = np.asarray(forcing_dataset(p, demos)).reshape(m, n, -1)
    stride = max(1, -(-n // sel.rows_per_demo))
    data = data[:, ::stride]
    rows = data.shape[1]
    nf = min(sel.max_folds, m)
    fold_of = np.arange(m) % nf
    ks, regs = sel.candidates()
    scores = np.zeros((len(ks), nf))
    fit = jax.jit(fit_forcing_gmm, static_argnums=(2, 3))  # one compile per K
    for c, (k, reg) in enumerate(zip(ks, regs)):
        for f in range(nf):
            train = np.repeat((fold_of != f).astype(np.float32), rows)
            gmm, _ = fit(jnp.asarray(data.reshape(m * rows, -1)), jnp.asarray(train), int(k), em, np.float32(reg))
            held = data[fold_of == f].reshape(-1, data.shape[-1])
            mean, cov = gmr(gmm, jnp.asarray(held[:, :1]), (0,))
            logp = [multivariate_normal(np.asarray(mu, float), np.asarray(cv, float)).logpdf(x)
                    for x, mu, cv in zip(held[:, 1:], mean, cov)]
            scores[c, f] = np.mean(logp)
    return scores


def test_scores_and_the_one_se_rule_match_a_plain_loop():
    demos, p = _demos(m=5)
    em = EMConfig()
    sel = ComponentSelection(max_components=3, regs=(1e-4, 1e-2), max_folds=3, rows_per_demo=30)
    out = jax.jit(select_components, static_argnames=("selection", "em_config"))(p, demos, None, sel, em)
    ref = _reference_scores(p, demos, sel, em)
    mean = ref.mean(axis=1)
    np.testing.assert_allclose(out.scores, mean, rtol=2e-3, atol=2e-3)
    best = int(np.argmax(mean))
    diff = ref - ref[best][None]
    se = diff.std(axis=1, ddof=1) / np.sqrt(ref.shape[1])
    ok = mean >= mean[best] - se
    ks, regs = sel.candidates()
    choice = int(np.argmax(ok))
    assert int(out.num_components) == ks[choice] and float(out.reg) == pytest.approx(regs[choice])
    assert int(out.num_folds) == 3
    best_rule = select_components(p, demos, None, ComponentSelection(max_components=3, regs=(1e-4, 1e-2), max_folds=3,
                                                                      rows_per_demo=30, rule="best"), em)
    assert int(best_rule.num_components) == ks[best]


def test_weight_zero_demos_are_neither_fitted_nor_scored():
    """A padded copy (weight 0) holding garbage changes nothing; one real demo falls back to the default.

    In float64: in float32 the two sums' different rounding can end EM one iteration apart on these
    small folds (two or three demos), which moves a score by ~0.5 %."""
    demos, p = _demos(m=4)
    sel = ComponentSelection(max_components=3, regs=(1e-3,), max_folds=3, rows_per_demo=30)
    with jax.enable_x64(True):
        d64 = demos.astype(jnp.float64)
        a = select_components(p, d64, None, sel)
        padded = jnp.concatenate([d64, 50.0 * d64[:1] + 3.0])
        b = select_components(p, padded, jnp.array([1.0, 1.0, 1.0, 1.0, 0.0]), sel)
    np.testing.assert_allclose(a.scores, b.scores, rtol=1e-6, atol=1e-6)
    assert int(a.num_components) == int(b.num_components)
    one = select_components(p, demos, jnp.array([1.0, 0.0, 0.0, 0.0]), sel)
    assert int(one.num_folds) == 0 and int(one.num_components) == sel.fallback_components


def test_settings_are_checked_by_name():
    for kw, field in ((dict(max_components=0), "selection.max_components"), (dict(regs=()), "selection.regs"),
                      (dict(regs=(-1.0,)), "selection.regs"), (dict(rule="aic"), "selection.rule"),
                      (dict(max_folds=1), "selection.max_folds")):
        with pytest.raises(InvalidInputError) as e:
            ComponentSelection(**kw)
        assert e.value.field == field
    from jaxhybrid.methods.hybrid import HybridConfig

    for bad in ("four", 0, 2.5, True):
        with pytest.raises(InvalidInputError) as e:
            HybridConfig(num_components=bad)
        assert e.value.field == "num_components"
    assert HybridConfig(num_components="AUTO").num_components == "auto"
    from jaxhybrid.cli import _num_components

    assert _num_components("3") == 3 and _num_components("auto") == "auto"
    with pytest.raises(InvalidInputError) as e:
        _num_components("0")
    assert e.value.field == "cost.num_components"


def _toy_policy_inputs():
    from jaxhybrid.demos.demonstrations import make_demonstrations
    from jaxhybrid.kinematics.robot import load_robot

    xml = """<mujoco><compiler angle="radian"/><worldbody><body name="b1"><joint name="j1" type="hinge" axis="0 0 1" range="-2 2"/>
      <geom type="capsule" fromto="0 0 0 0.3 0 0" size="0.02"/><body name="b2" pos="0.3 0 0">
      <joint name="j2" type="hinge" axis="0 1 0" range="-2 2"/><geom type="capsule" fromto="0 0 0 0.3 0 0" size="0.02"/>
      <body name="b3" pos="0.3 0 0"><joint name="j3" type="hinge" axis="0 1 0" range="-2 2"/>
      <geom type="capsule" fromto="0 0 0 0.2 0 0" size="0.02"/><site name="hand" pos="0.2 0 0"/></body></body></body>
      </worldbody></mujoco>"""
    robot = load_robot(xml, ee="hand")
    kin = robot.chain()
    t = np.linspace(0.0, 2.0, 40)
    rng = np.random.default_rng(3)
    ts, xs, qs = [], [], []
    for _ in range(5):
        a = rng.normal(0.0, 0.1, 3)
        q = np.stack([0.4 * np.sin(t + a[0]), 0.5 + 0.3 * t / 2 + a[1], -0.6 + 0.2 * np.sin(2 * t) + a[2]], -1)
        ts.append(t)
        qs.append(q)
        xs.append(np.asarray(jax.vmap(kin.fk)(jnp.asarray(q, jnp.float32))))
    return robot, make_demonstrations(ts, xs, qs)


def test_policy_and_leave_one_out_choose_from_their_own_demos(tmp_path):
    from jaxhybrid.app.evaluate import fit_folds
    from jaxhybrid.app.policy import HybridPolicy
    from jaxhybrid.methods.hybrid import HybridConfig

    robot, demos = _toy_policy_inputs()
    sel = ComponentSelection(max_components=3, regs=(1e-4, 1e-2), max_folds=3, rows_per_demo=20)
    policy = HybridPolicy.fit(demos, robot, config=HybridConfig(selection=sel))
    choice = np.asarray(policy.model.gmm_choice)
    gi = policy.info["gmm"]
    assert gi["num_components"] == "auto"
    assert (gi["cartesian"]["num_components"], gi["joint"]["num_components"]) == (int(choice[0]), int(choice[2]))
    assert policy.model.joint.gmm.weights.shape == (3,)
    assert np.sum(np.asarray(policy.model.joint.gmm.weights) > 0) == int(choice[2])
    # the joint choice equals select_components on the same (padded) demos
    p_joint = policy.model.joint.params
    w = policy.model.demo_weight
    direct = select_components(p_joint, policy.model.q_demos, w, sel, policy.config.em)
    assert int(direct.num_components) == int(choice[2]) and float(direct.reg) == pytest.approx(choice[3], rel=1e-6)
    # each leave-one-out fold chooses from its own training demos only
    models, _ = fit_folds(policy, demos)
    q = np.asarray(demos.joints, np.float32)
    for k in range(q.shape[0]):
        train = jnp.asarray(np.delete(q, k, axis=0))
        pk = jax.tree.map(lambda a: a[k], models.joint.params)
        ref = select_components(pk, train, None, sel, policy.config.em)
        assert int(models.gmm_choice[k, 2]) == int(ref.num_components)
        assert float(models.gmm_choice[k, 3]) == pytest.approx(float(ref.reg), rel=1e-6)
    # saved and loaded with the choice and the settings
    path = tmp_path / "p.npz"
    policy.save(path)
    back = HybridPolicy.load(path, robot)
    assert back.config == policy.config
    np.testing.assert_array_equal(np.asarray(back.model.gmm_choice), choice)
    fixed = HybridPolicy.fit(demos, robot, num_components=2)
    assert fixed.model.gmm_choice is None and fixed.model.joint.gmm.weights.shape == (2,)
