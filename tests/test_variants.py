"""hybrid_residual (jaxhybrid.methods.variants): settings validated naming the field, theta = 0 is
joint_prior, the search never ends above joint_prior's cost, the goal is reached, ablation names."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxhybrid.methods import hybrid, variants
from jaxhybrid.demos.demonstrations import make_demonstrations
from jaxhybrid.errors import InvalidInputError
from jaxhybrid.methods.registry import MethodSettings, get_method, registered_methods
from jaxhybrid.paper.coman import coman
from jaxhybrid.paper.teacher import teacher_family
from jaxhybrid.app.policy import HybridPolicy

GOAL = np.array([0.3, -0.18, 0.17])


@pytest.fixture(scope="module")
def policy():
    robot = coman()
    teacher = teacher_family(robot, "posture", num_steps=50)
    t, x, q, _ = teacher.demonstrations([0.25, -0.2, 0.15], 4, seed=0)
    # a fixed number of states: the automatic choice (test_model_selection's) adds its compiles to the fit
    return HybridPolicy.fit(make_demonstrations(list(t), list(x), list(q)), robot, num_components=4,
                            settings=MethodSettings(num_updates=5, num_rollouts=8))


@pytest.mark.parametrize("field,value", [("sigma", -0.1), ("sigma", 0.0), ("temperature", 0.0),
                                         ("temperature", -1.0), ("limit_gain", -2.0), ("w_smooth", -1.0),
                                         ("w_limits", float("nan")), ("limit_margin", 0.0), ("sigma_decay", 1.5),
                                         ("num_updates", 0), ("num_basis", 2.5), ("weighting", "softmax"),
                                         ("mismatch", "velocity"), ("reference", "demo"), ("limits", "clip"),
                                         ("residual", 1)])
def test_out_of_range_settings_name_the_field(field, value):
    with pytest.raises(InvalidInputError, match=f"variant.{field}"):
        variants.ResidualSettings(**{field: value})


def test_registered_and_bad_settings_object():
    assert "hybrid_residual" in registered_methods()
    assert get_method("hybrid_residual").settings == variants.DEFAULT_SETTINGS
    with pytest.raises(InvalidInputError, match="settings"):
        variants.make_residual_method({"sigma": 0.1})


def test_theta_zero_without_guard_is_joint_prior(policy):
    variants.register_variant("_t_plain", variants.ResidualSettings(residual=False, limit_gain=0.0))
    a = policy.adapt(GOAL, method="_t_plain", settings=dataclasses.replace(policy.settings, branches=False))
    b = policy.adapt(GOAL, method="joint_prior")
    np.testing.assert_allclose(a.q, b.q, atol=1e-5)
    assert float(a.goal_error) < 1e-3


def test_branch_aware_start_keeps_the_most_likely_candidate(policy):
    """With branches (the default) theta = 0 tracks the kept candidate's reference: the joint pDMP's mean
    rollout towards that candidate's goal-reaching posture. Against every candidate run on its own: the
    kept one is the lowest score among those that reach the goal, and its pass is the result."""
    from jaxhybrid.methods import fusion
    from jaxhybrid.methods.registry import tracking_nullspace

    res = policy.adapt(GOAL, method="_t_plain")
    ctx, model, prob = policy.context(), policy.model, policy.problem(GOAL)
    goals, nll, valid = jax.jit(lambda p: fusion.branch_goals(ctx.kin, model, p))(prob)
    assert goals.shape == (1 + model.q_demos.shape[0], 10)

    @jax.jit
    def candidate(g):  # joint_prior's tracking, of the reference towards g, executed at theta = 0
        q_ref = hybrid._towards(model.joint_affine, prob.q_start, g, ctx.config.exact_endpoint)
        ns = tracking_nullspace(ctx, model, prob)
        ns = dataclasses.replace(ns, q_ref=q_ref, phase=jnp.linspace(0.0, 1.0, q_ref.shape[0]))
        ik = hybrid.task_ik_pass(ctx.kin, model, prob, jnp.zeros((ns.num_params,)), ns, ctx.params, ctx.config,
                                 store_trajectory=True, executed=True)
        return ik.q, ik.final_error

    runs = [candidate(g) for g in goals]
    ok = [float(err) <= policy.config.goal_tolerance for _, err in runs]
    assert any(ok)
    scores = [float(n) if r else np.inf for n, r in zip(nll, ok)]
    best = int(np.argmin(scores))
    np.testing.assert_allclose(res.q, runs[best][0], atol=1e-5)
    assert float(res.goal_error) < 1e-3 and int(res.num_beyond_limits) == 0


def test_search_reaches_goal_and_never_ends_above_joint_prior_cost(policy):
    s = variants.ResidualSettings(num_updates=6, num_rollouts=8, sigma=0.1)
    ctx = policy.context()
    prob = policy.problem(GOAL)
    res, ess = jax.jit(lambda p, k: variants.run_residual(ctx, policy.model, p, k, s))(prob, jax.random.key(1))
    assert ess.shape == (6,) and np.all(np.asarray(ess) >= 1.0 - 1e-4) and np.all(np.asarray(ess) <= 8 + 1e-4)
    assert float(res.cost.total) <= float(res.initial_cost) + 1e-6  # elitist: never above theta = 0
    assert float(res.goal_error) < 1e-3
    assert res.q.shape == (50, 10) and np.all(np.isfinite(res.q))
    # the trace is the cost of the mean per update and starts at theta = 0
    np.testing.assert_allclose(res.trace[0], res.initial_cost, rtol=1e-5)
    # the search moved the mean (it explores), whether or not a move was kept
    assert float(np.ptp(np.asarray(res.trace))) > 0


def test_pibb_keeps_more_effective_samples_than_eq15_on_large_costs():
    from jaxhybrid.methods.search import effective_sample_size, reward_weights

    costs = jnp.linspace(1e4, 1.2e4, 32)
    ess_pibb = effective_sample_size(reward_weights(costs, 10.0, "pibb"))
    ess_paper = effective_sample_size(reward_weights(costs, 3.0, "paper"))
    assert float(ess_paper) < 1.01 and float(ess_pibb) > 4.0


def test_ablation_settings_build():
    import importlib.util
    import pathlib

    path = pathlib.Path(__file__).resolve().parents[1] / "experiments" / "variants_eval.py"
    spec = importlib.util.spec_from_file_location("variants_eval", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    abl = mod.ablations(variants.DEFAULT_SETTINGS, 3)
    assert abl["abl_no_search"].residual is False and abl["abl_limits_penalty"].limits == "penalty"
    assert all(s.num_updates == 3 for s in abl.values())
    assert len({dataclasses.astuple(s) for s in abl.values()}) == len(abl)
