"""The ``fusion`` method: its step against a NumPy product of Gaussians, its joint goal, limits, branches."""


import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxhybrid as jh
from jaxhybrid.methods import fusion


def _planar_demos(robot, num=5, n=50, duration=2.0):
    """Demos of a planar arm of any number of joints, each a little different (as tests/test_policy's)."""
    d = robot.num_dofs
    ts, xs, qs = [], [], []
    for k in range(num):
        t = np.linspace(0.0, duration, n)
        u = np.sin(0.5 * np.pi * t / t[-1])
        q = robot.q_start + np.outer(u, 0.3 * np.cos(np.arange(d) + 0.4 * k) + 0.05 * k)
        xs.append(np.stack([robot.reference_fk_and_jacobian(qi)[0] for qi in q]))
        ts.append(t), qs.append(q)
    return jh.make_demonstrations(ts, xs, qs)


def _spd(rng, d, scale):
    a = rng.normal(size=(d, d))
    return scale * (a @ a.T / d + 0.1 * np.eye(d))


def _information_form(sigma_q, jac, sigma_x, mu_q, q_prev, x_prev, mu_x):
    """The same posture as a product of Gaussians in information form (no limits active):
    argmax N(q; mu_q, Sigma_q) N(x_prev + J (q - q_prev); mu_x, Sigma_x)."""
    lq, lx = np.linalg.inv(sigma_q), np.linalg.inv(sigma_x)
    lam = lq + jac.T @ lx @ jac
    return np.linalg.solve(lam, lq @ mu_q + jac.T @ lx @ (mu_x - x_prev + jac @ q_prev))


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_step_is_the_product_of_gaussians(seed):
    rng = np.random.default_rng(seed)
    d = 7
    sigma_q, sigma_x = _spd(rng, d, 0.05), _spd(rng, 3, 1e-3)
    jac, mu_q, q_prev = rng.normal(size=(3, d)), rng.normal(size=d) * 0.3, rng.normal(size=d) * 0.3
    x_prev, mu_x = rng.normal(size=3), rng.normal(size=3)
    inf = np.full(d, np.inf)
    with jax.enable_x64(True):
        got, free = fusion.fusion_step(*(jnp.asarray(a) for a in (sigma_q, jac, sigma_x, mu_q, q_prev, x_prev, mu_x)),
                                       jnp.asarray(-inf), jnp.asarray(inf))
        # the step's 3x3 system carries a relative damping delta I (documented); it is a Sigma_x + delta I
        delta = fusion.DAMPING * np.trace(jac @ sigma_q @ jac.T + sigma_x) / 3
        want = _information_form(sigma_q, jac, sigma_x + delta * np.eye(3), mu_q, q_prev, x_prev, mu_x)
        np.testing.assert_allclose(np.asarray(got), want, rtol=1e-9, atol=1e-10)
        assert bool(np.all(free))
        # a tight Sigma_x: the Sigma_q^-1-weighted pseudo-inverse with the prior in the null space
        tight, _ = fusion.fusion_step(jnp.asarray(sigma_q), jnp.asarray(jac), jnp.zeros((3, 3)), jnp.asarray(mu_q),
                                      jnp.asarray(q_prev), jnp.asarray(x_prev), jnp.asarray(mu_x),
                                      jnp.asarray(-inf), jnp.asarray(inf))
        w = np.linalg.inv(sigma_q)
        a = jac @ np.linalg.inv(w) @ jac.T
        w_pinv = np.linalg.inv(w) @ jac.T @ np.linalg.inv(a + fusion.DAMPING * np.trace(a) / 3 * np.eye(3))
        r = mu_x - x_prev - jac @ (mu_q - q_prev)
        np.testing.assert_allclose(np.asarray(tight), mu_q + w_pinv @ r, rtol=1e-8, atol=1e-9)
        np.testing.assert_allclose(x_prev + jac @ (np.asarray(tight) - q_prev), mu_x, atol=1e-4)  # the task is met (up to the damping)


def test_a_joint_beyond_its_limit_is_held_and_the_others_solve_the_task():
    rng = np.random.default_rng(3)
    d = 6
    sigma_q, jac = _spd(rng, d, 0.05), rng.normal(size=(3, d))
    mu_q, q_prev, x_prev = np.zeros(d), np.zeros(d), np.zeros(3)
    mu_x = jac @ np.array([0.8, 0.0, 0.0, 0.0, 0.0, 0.0])  # asks a lot of joint 0
    lower, upper = np.full(d, -0.2), np.full(d, 0.2)
    with jax.enable_x64(True):
        q, free = fusion.fusion_step(*(jnp.asarray(a) for a in (sigma_q, jac, np.zeros((3, 3)), mu_q, q_prev, x_prev,
                                                                  mu_x, lower, upper)))
    q = np.asarray(q)
    assert np.all(q >= lower - 1e-12) and np.all(q <= upper + 1e-12)
    held = ~np.asarray(free)
    assert held.any()
    # NumPy reference: the held joints at their limits, the free ones the weighted least-norm solution
    if np.all(np.abs(jac @ q - mu_x) < 1e-8):  # the task was still reachable with the others
        f = ~held
        b = np.clip(q, lower, upper) * held
        s = sigma_q[np.ix_(f, f)]
        jf = jac[:, f]
        want = s @ jf.T @ np.linalg.solve(jf @ s @ jf.T, mu_x - jac @ b)
        np.testing.assert_allclose(q[f], want, atol=1e-8)


@pytest.fixture(scope="module")
def planar():
    robot = jh.planar_arm(4)
    demos = _planar_demos(robot)
    return robot, demos, jh.HybridPolicy.fit(demos, robot, num_components=2)


def test_fused_goal_reaches_the_goal_near_its_prior(planar):
    robot, demos, policy = planar
    model = policy.model
    goal = jnp.asarray(demos.cartesian[2, -1] + np.array([0.01, -0.02, 0.0]))
    sigma_g = fusion.floored(model.q_demo_cov[-1:], absolute=fusion.Q_FLOOR_ABS)[0]
    g = fusion.fused_goal(policy.kin, model.q_final_mean, sigma_g, goal, model.lower, model.upper)
    np.testing.assert_allclose(np.asarray(policy.kin.fk(g)), np.asarray(goal), atol=1e-5)
    # no posture on the goal is nearer the prior in the Sigma_g metric: check against random goal postures
    # reached by NumPy Gauss-Newton from perturbed starts
    w = np.linalg.inv(np.asarray(sigma_g, float))
    dist = lambda q: float((q - model.q_final_mean) @ w @ (q - model.q_final_mean))  # noqa: E731
    rng = np.random.default_rng(0)
    for _ in range(5):
        q = np.asarray(g, float) + rng.normal(size=4) * 0.05
        for _ in range(30):
            x, jac = robot.reference_fk_and_jacobian(q)
            q = q + np.linalg.pinv(jac) @ (np.asarray(goal) - x)
        assert dist(q) >= dist(np.asarray(g, float)) - 1e-4


def test_the_method_reaches_the_goal_within_limits_and_branches_only_help(planar):
    robot, demos, policy = planar
    goal = demos.cartesian[1, -1] + np.array([0.015, -0.02, 0.0])
    one = policy.adapt(goal, method="fusion", settings=jh.MethodSettings(branches=False))
    many = policy.adapt(goal, method="fusion")
    for r in (one, many):
        assert bool(r.reached) and float(r.goal_error) < 1e-3
        assert int(r.num_beyond_limits) == 0
    # the kept branch is the most likely: its score is never worse than the mean's alone
    model = policy.model
    prob = policy.problem(np.asarray(goal))
    _, _, scores, best = jax.jit(lambda m, p: fusion.fuse(policy.kin, m, p, policy.config))(model, prob)
    assert float(scores[best]) <= float(scores[0]) + 1e-6
    # jit and vmap over goals equal the goal-by-goal result
    goals = np.stack([goal, goal + np.array([0.0, 0.01, 0.0])])
    batch = policy.adapt(goals, method="fusion")
    np.testing.assert_allclose(np.asarray(batch.q[0]), np.asarray(many.q), atol=1e-5)


def test_limits_are_enforced_where_the_path_asks_beyond_them():
    """Limits just around the demonstrations and a goal beyond them: the IK methods leave the limits,
    fusion holds them (and flags the goal when it cannot reach it within them)."""
    import dataclasses

    robot = jh.planar_arm(4)
    demos = _planar_demos(robot)
    lo = np.asarray(demos.joints).min(axis=(0, 1)) - 0.01
    hi = np.asarray(demos.joints).max(axis=(0, 1)) + 0.01
    tight = dataclasses.replace(robot, lower=lo, upper=hi)
    policy = jh.HybridPolicy.fit(demos, tight, num_components=2)
    goal = demos.cartesian[4, -1] + np.array([-0.1, 0.0, 0.0])  # reachable within the limits, not by the IK
    r = policy.adapt(goal, method="fusion")
    free = jh.HybridPolicy.fit(demos, tight, config=jh.HybridConfig(num_components=2, enforce_limits=False))
    theta0 = free.adapt(goal, method="theta0")
    assert int(theta0.num_beyond_limits) > 0, "the goal should ask the (eq.-6) IK beyond the limits"
    held = policy.adapt(goal, method="theta0")  # the executed IK keeps them by default (ik.limited_step)
    assert int(held.num_beyond_limits) == 0
    assert int(r.num_beyond_limits) == 0 and float(r.limit_violation) == 0.0
    assert bool(r.reached) and float(r.goal_error) < 1e-3
    # a goal only reachable beyond the limits: held within them and flagged, with a warning
    far = demos.cartesian[4, -1] + np.array([0.0, 0.1, 0.0])
    with pytest.warns(jh.GoalNotReachedWarning):
        flagged = policy.adapt(far, method="fusion")
    assert not bool(flagged.reached) and float(flagged.goal_error) > policy.config.goal_tolerance
    assert int(flagged.num_beyond_limits) == 0


def test_full_pose_runs_leave_fusion_out_by_name(caplog):
    """fusion fuses positions only: a full-pose evaluate/run drops it with a warning naming the key;
    a position policy keeps every method."""
    import logging
    from types import SimpleNamespace

    from jaxhybrid import cli

    with caplog.at_level(logging.WARNING, logger="jaxhybrid"):
        got = cli.position_only_methods(SimpleNamespace(orientation=True), ["fusion", "joint_prior"], "evaluate.methods")
    assert got == ("joint_prior",)
    assert "evaluate.methods" in caplog.text and "fusion" in caplog.text
    assert cli.position_only_methods(SimpleNamespace(orientation=False), ["fusion", "theta0"], "methods") == ("fusion", "theta0")
