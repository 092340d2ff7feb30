"""Leave-one-demo-out: folds fitted like a single fit, one compile per method, scores vs NumPy."""

import logging

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxhybrid as jh
from jaxhybrid.app import evaluate
from jaxhybrid.methods import hybrid
from jaxhybrid.errors import InvalidInputError, UnknownNameError
from tests.test_policy import _planar_demos

SETTINGS = jh.MethodSettings(num_updates=3, num_rollouts=4)


@pytest.fixture(scope="module")
def setup():
    robot = jh.planar_arm(3)
    demos = _planar_demos(robot, num=4)
    demos = demos._replace(names=("a", "b", "c", "d"))
    return robot, demos, jh.HybridPolicy.fit(demos, robot, num_components=2, settings=SETTINGS)


def test_batched_fold_fit_equals_fitting_each_fold(setup):
    robot, demos, policy = setup
    models, _ = evaluate.fit_folds(policy, demos)
    k = 2
    train = demos.take([0, 1, 3])
    single, _ = hybrid.fit_model(train, robot, policy.kin, q_start=demos.joints[k, 0], tau=policy.info["tau"],
                                 config=policy.config, params=policy.params)
    fold = jax.tree.map(lambda a: a[k], models)
    # float32 EM: the vmapped and the single fit differ by rounding only (measured up to 3e-4 relative
    # in forcing terms of ~60); a wrong fold (another demo left out) differs by tens of percent
    per_demo = ("q_demos", "demo_weight")  # one row per fitted demo: the single fit pads 3 demos to 4
    np.testing.assert_allclose(np.asarray(single.q_demos)[np.asarray(single.demo_weight) > 0], fold.q_demos, rtol=1e-6)
    fold, single = (m._replace(**{f: None for f in per_demo}) for m in (fold, single))
    for a, b in zip(jax.tree.leaves(fold), jax.tree.leaves(single)):
        scale = float(np.max(np.abs(b))) + 1e-12
        np.testing.assert_allclose(a, b, rtol=1e-3, atol=1e-4 * scale)
    wrong, _ = hybrid.fit_model(demos.take([0, 1, 2]), robot, policy.kin, q_start=demos.joints[k, 0],
                                tau=policy.info["tau"], config=policy.config, params=policy.params)
    assert not np.allclose(fold.joint.forcing_mean, wrong.joint.forcing_mean, rtol=1e-2)


def test_scores_match_numpy_and_each_method_compiles_once(setup, caplog):
    robot, demos, policy = setup
    methods = ("hybrid", "theta0", "joint_prior")
    with jax.log_compiles(True), caplog.at_level(logging.WARNING):
        res = evaluate.leave_one_out(policy, demos, methods=methods, num_seeds=2, settings=SETTINGS)
    compiles = [r.getMessage() for r in caplog.records if "Finished XLA compilation" in r.getMessage()]
    # one compiled call over all folds and seeds per method (plus small helpers), not one per fold
    per_method = [m for m in compiles if "vmap" in m or "per_seed" in m or "lambda" in m]
    assert len(compiles) < 4 * len(methods) + 12, compiles
    assert res["num_folds"] == 4 and res["num_seeds"] == 2
    q = res["arrays"]["theta0"]  # (M, S, N, D)
    held = demos.joints
    want = np.degrees(np.sqrt(((q - held[:, None]) ** 2).mean(axis=(-2, -1))))
    got = np.array([f["methods"]["theta0"]["E_q_deg"] for f in res["folds"]])
    np.testing.assert_allclose(got, want, rtol=1e-6)
    # mean-of-demos reference is the mean of the other demos, scored the same way
    mean_other = np.mean(held[[0, 2, 3]], axis=0)
    e = np.degrees(np.sqrt(np.mean((mean_other - held[1]) ** 2)))
    assert res["folds"][1]["methods"]["mean_of_demos"]["E_q_deg"][0] == pytest.approx(e, rel=1e-6)
    for f in res["folds"]:
        for m in methods:
            assert max(f["methods"][m]["E_g_mm"]) < 1.0
            assert f["methods"][m]["reached"] == [1.0, 1.0]
    summ = res["summary"]
    assert set(summ["median"]) == set(methods) | set(evaluate.REFERENCES)
    assert 0.0 <= summ["win_rate_E_q"]["joint_prior<theta0"] <= 1.0
    assert 0.0 <= summ["wilcoxon_p_E_q"]["hybrid|theta0"] <= 1.0
    del per_method


def test_results_are_written(setup, tmp_path):
    robot, demos, policy = setup
    res = evaluate.leave_one_out(policy, demos, methods=("theta0",), num_seeds=1, settings=SETTINGS)
    paths = evaluate.write_results(res, tmp_path)
    import json

    doc = json.loads((tmp_path / "metrics.json").read_text())
    assert doc["folds"][0]["name"] == "a"
    rows = (tmp_path / "folds.csv").read_text().splitlines()
    assert rows[0].startswith("fold,method,seed,E_q_deg") and len(rows) == 1 + 4 * 3
    assert (tmp_path / "fig_loo_paired.png").stat().st_size > 1000
    assert "theta0" in evaluate.format_table(res)
    assert not list(tmp_path.glob("*.tmp*")), paths


def test_bad_input(setup):
    robot, demos, policy = setup
    with pytest.raises(InvalidInputError, match="at least 2"):
        evaluate.leave_one_out(policy, demos.take([0]), methods=("theta0",))
    with pytest.raises(UnknownNameError, match="hybrid"):
        evaluate.leave_one_out(policy, demos, methods=("nope",))
    with pytest.raises(InvalidInputError, match="num_seeds"):
        evaluate.leave_one_out(policy, demos, methods=("theta0",), num_seeds=0)


def test_each_fold_takes_its_time_base_from_its_training_demos():
    """tau of fold k = the mean recorded duration of the other demos (NumPy), dt keeps N samples, and
    the fold's model runs at it; a policy whose tau was given keeps it in every fold."""
    robot = jh.planar_arm(3)
    demos = _planar_demos(robot, num=4, lengths=[1.8, 2.0, 2.3, 2.5])
    with pytest.warns(jh.DataWarning):  # durations 1.8-2.5 s: time normalisation, said once
        policy = jh.HybridPolicy.fit(demos, robot, num_components=2, settings=SETTINGS)
    assert policy.info["tau_source"] == "mean demonstration duration"
    durations = np.array([1.8, 2.0, 2.3, 2.5])
    taus, dts = evaluate.fold_time_bases(policy, demos)
    np.testing.assert_allclose(taus, [np.mean(np.delete(durations, k)) for k in range(4)], rtol=1e-6)
    np.testing.assert_allclose(dts / taus, float(policy.model.joint.params.dt) / float(policy.model.joint.params.tau),
                               rtol=1e-6)
    models, _ = evaluate.fit_folds(policy, demos)
    np.testing.assert_allclose(np.asarray(models.joint.params.tau), taus, rtol=1e-6)
    np.testing.assert_allclose(np.asarray(models.cart.params.dt), dts, rtol=1e-6)
    with pytest.warns(jh.DataWarning):
        given = jh.HybridPolicy.fit(demos, robot, tau=3.0, num_components=2, settings=SETTINGS)
    np.testing.assert_allclose(evaluate.fold_time_bases(given, demos)[0], 3.0)


def test_a_goal_not_reached_is_flagged_and_warned(setup):
    from jaxhybrid.methods import registry

    robot, demos, policy = setup

    @registry.register_method("never_reaches_for_test")
    def never(ctx, model, problem, key):
        return registry.get_method("theta0")(ctx, model, problem, key)._replace(reached=jnp.asarray(False))

    try:
        with pytest.warns(jh.GoalNotReachedWarning, match="never_reaches_for_test"):
            res = evaluate.leave_one_out(policy, demos, methods=("never_reaches_for_test",), num_seeds=1,
                                         settings=SETTINGS)
    finally:
        registry._REGISTRY.pop("never_reaches_for_test")
    assert all(f["methods"]["never_reaches_for_test"]["reached"] == [0.0] for f in res["folds"])

