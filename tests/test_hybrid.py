"""The hybrid problem (Algorithm 1): rollout cost vs an independent NumPy/MuJoCo-C reference,
batching, bad input, on COMAN (the short optimisation on this model: the README quick start, test_readme)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxhybrid.methods import costs
from jaxhybrid.methods import hybrid
from jaxhybrid.kinematics import nullspace
from jaxhybrid.demos.demonstrations import make_demonstrations
from jaxhybrid.errors import InvalidInputError
from jaxhybrid.paper.coman import coman
from jaxhybrid.paper.teacher import coman_teacher

NUM_STEPS = 200
GOAL = np.array([0.3, -0.2, 0.18])


@pytest.fixture(scope="module")
def setup():
    robot = coman()
    kin = robot.chain()
    teacher = coman_teacher(robot, num_steps=NUM_STEPS)
    t, x, q, _ = teacher.demonstrations([0.25, -0.2, 0.15])
    demos = make_demonstrations(list(t), list(x), list(q))
    params = hybrid.make_hybrid_params()
    model, info = hybrid.fit_model(demos, robot, kin, params=params)
    ns = nullspace.ConstantVelocity(robot.num_dofs)
    problem = hybrid.make_problem(model, jnp.asarray(GOAL, jnp.float32))
    return robot, kin, teacher, demos, params, model, ns, problem


@pytest.fixture(scope="module")
def rollout(setup):
    """One rollout, ``rollout(problem, theta)``, compiled once for the module: the problem (goal, path,
    start) is an argument, so every goal and theta of these tests runs the same program (called
    eagerly, the 200-step scan and the ops around it compile again per call)."""
    _, kin, _, _, params, model, ns, _ = setup
    return jax.jit(lambda p, th: hybrid.evaluate_rollout(kin, model, p, th, ns, params))


def _numpy_cost(robot, model, problem, theta, params, q):
    """Eq. 8-14 with MuJoCo C Jacobians and a NumPy pseudo-inverse, step by step, along the rollout's joints ``q``."""
    q = np.asarray(q, float)
    xi = np.asarray(problem.path, float)
    dt = float(model.joint.params.dt)
    prec = np.asarray(model.precisions, float)
    je = 0.0
    for n in range(1, q.shape[0]):
        _, jac = robot.reference_fk_and_jacobian(q[n - 1])
        pinv = np.linalg.pinv(jac)
        dq_ik = pinv @ (xi[n] - xi[n - 1]) + (np.eye(robot.num_dofs) - pinv @ jac) @ theta * dt
        e = (q[n] - q[n - 1]) - dq_ik
        je += e @ prec[n] @ e
    mid, span = (robot.lower + robot.upper) / 2, robot.upper - robot.lower
    jl = np.sum(((q - mid) / span) ** 2)
    js = np.sum(np.diff(q, axis=0) ** 2)
    g = np.asarray(params.gamma, float)
    return g[0] * je + g[1] * jl + g[2] * js, (je, jl, js), q


def test_rollout_cost_matches_numpy_mujoco_reference(setup, rollout):
    robot, kin, _, _, params, model, ns, problem = setup
    theta = np.linspace(-0.02, 0.03, robot.num_dofs)
    res = rollout(problem, jnp.asarray(theta, jnp.float32))
    total, (je, jl, js), q = _numpy_cost(robot, model, problem, theta, params, res.q)
    np.testing.assert_allclose(float(res.cost.mismatch), je, rtol=2e-2)
    np.testing.assert_allclose(float(res.cost.limits), jl, rtol=1e-4)
    np.testing.assert_allclose(float(res.cost.smoothness), js, rtol=1e-3)
    np.testing.assert_allclose(float(res.cost.total), total, rtol=2e-2)
    # the executed hand path is MuJoCo's FK of the joint trajectory
    ee = np.stack([robot.reference_fk_and_jacobian(qi)[0] for qi in q])
    np.testing.assert_allclose(np.asarray(res.ee), ee, atol=5e-4)


def test_jit_vmap_and_batch_cost_agree(setup, rollout):
    _, kin, _, _, params, model, ns, problem = setup
    thetas = jax.random.normal(jax.random.key(0), (3, ns.num_params)) * 0.02
    # plain = one theta at a time, no vmap (the module's compiled rollout: op-by-op eager dispatch of the scan only adds minutes)
    single = jnp.stack([rollout(problem, th).cost.total for th in thetas])
    jitted = jax.jit(jax.vmap(lambda th: hybrid.evaluate_rollout(kin, model, problem, th, ns, params).cost.total))(thetas)
    batch = jax.jit(lambda th: hybrid.batch_cost(kin, model, problem, th, ns, params))(thetas)
    np.testing.assert_allclose(jitted, single, rtol=1e-4)
    np.testing.assert_allclose(batch, single, rtol=1e-3)


def test_cost_is_finite_where_the_phase_vanishes(setup, rollout):
    _, kin, _, _, params, model, ns, problem = setup
    assert float(model.joint.phase[-1]) < 0.2
    res = rollout(problem, jnp.full(ns.num_params, 0.05, jnp.float32))
    assert all(np.isfinite(float(v)) for v in res.cost)
    assert np.all(np.isfinite(np.asarray(model.precisions)))


def test_many_goals_in_one_call_equal_the_loop(setup, rollout):
    _, kin, _, _, params, model, ns, _ = setup
    goals = jnp.asarray(GOAL + np.array([[0.0, 0, 0], [0.02, 0.01, -0.01], [-0.02, 0.0, 0.02]]), jnp.float32)
    theta = jnp.full(ns.num_params, 0.01, jnp.float32)
    f = lambda g: hybrid.evaluate_rollout(kin, model, hybrid.make_problem(model, g), theta, ns, params).cost.total  # noqa: E731
    # the loop: one goal per call, its problem built alone and run by the module's compiled rollout
    problem_of = jax.jit(lambda g: hybrid.make_problem(model, g))
    loop = jnp.stack([rollout(problem_of(g), theta).cost.total for g in goals])
    np.testing.assert_allclose(jax.jit(jax.vmap(f))(goals), loop, rtol=1e-4)


def test_gradient_matches_finite_differences(setup, rollout):
    _, kin, _, _, params, model, ns, problem = setup
    f = lambda th: rollout(problem, th).cost.total  # noqa: E731
    theta = jnp.full(ns.num_params, 0.02, jnp.float32)  # not weakly typed: the compiled rollout is reused
    direction = np.array(jax.random.normal(jax.random.key(1), theta.shape))
    direction /= np.linalg.norm(direction)
    assert np.all(direction != 0)  # so the derivative along it is finite iff every gradient entry is
    # the derivative along the direction in forward mode (jvp): the number the check compares, a 2x
    # smaller compile of the 200-step scan than jax.grad's (measured 60 s vs 120 s; reverse mode through
    # the rollout is checked on the planar arm: test_methods_mjx, and the gradient method in test_policy)
    _, deriv = jax.jit(lambda th, d: jax.jvp(lambda x: hybrid.evaluate_rollout(kin, model, problem, x, ns, params)
                                             .cost.total, (th,), (d,)))(theta, jnp.asarray(direction, jnp.float32))
    assert np.isfinite(float(deriv))
    h = 2e-3
    fd = (float(f(theta + h * direction)) - float(f(theta - h * direction))) / (2 * h)
    np.testing.assert_allclose(float(deriv), fd, rtol=5e-2, atol=1e-3 * abs(float(f(theta))))


def test_baseline_reaches_the_goal(setup):
    """The README quick start's goal (its search on this model, 32 rollouts x 100 updates, lowering J
    with the IK still at the goal: test_readme.test_quick_start_runs, which runs it as pasted)."""
    _, kin, _, _, params, model, ns, _ = setup
    problem = hybrid.make_problem(model, jnp.array([0.35, -0.2, 0.2]))
    base = jax.jit(lambda: hybrid.baseline(kin, model, problem, ns, params))()
    assert float(base.goal_error) < 1e-3


def test_unreachable_goal_runs_and_is_reported(setup, rollout):
    _, kin, _, _, params, model, ns, _ = setup
    far = hybrid.make_problem(model, jnp.array([1.5, -0.2, 0.2]))
    res = rollout(far, jnp.zeros(ns.num_params))
    assert np.isfinite(float(res.cost.total))
    assert float(res.ik_goal_error) > 0.5
    assert np.isfinite(float(res.min_sigma))


def test_bad_input_names_the_field(setup):
    robot, kin, _, demos, params, _, _, _ = setup
    with pytest.raises(InvalidInputError, match="goals"):
        hybrid.check_goals([0.1, 0.2])
    with pytest.raises(InvalidInputError, match="goals"):
        hybrid.check_goals([0.1, np.nan, 0.2])
    with pytest.raises(InvalidInputError, match="gamma"):
        hybrid.make_hybrid_params(gamma=(0.01, -0.1, 1.0))
    with pytest.raises(InvalidInputError, match="tau"):
        hybrid.fit_model(demos, robot, kin, tau=0.0)
    with pytest.raises(InvalidInputError, match="q_start"):
        hybrid.fit_model(demos, robot, kin, q_start=np.zeros(3))
    short = demos._replace(joints=demos.joints[:, :-1])
    with pytest.raises(InvalidInputError, match="demos.joints"):
        hybrid.fit_model(short, robot, kin)
    fewer = demos._replace(joints=demos.joints[:2])
    with pytest.raises(InvalidInputError, match="demos.joints"):
        hybrid.fit_model(fewer, robot, kin)


def test_step_precisions_are_the_documented_regularisation(setup):
    _, _, _, _, params, model, _, _ = setup
    pd = model.joint
    want = np.asarray(costs.step_precisions(pd.forcing_cov, pd.phase, pd.params.tau, pd.params.dt, params.d_floor))
    # the model computes them inside one jitted program (fused float32 inverses of ill-conditioned
    # covariances): equal to 1e-5 relative, entries far below the matrix scale to 1e-7 of it
    np.testing.assert_allclose(model.precisions, want, rtol=1e-5, atol=1e-7 * np.abs(want).max())


def test_non_finite_inputs_under_jit_come_back_flagged(setup):
    """A NaN goal (or theta) inside a user's own jitted evaluate_rollout: finite=False, reached=False."""
    _, kin, _, _, params, model, nspace, problem = setup
    fn = jax.jit(lambda p, th: hybrid.evaluate_rollout(kin, model, p, th, nspace, params))
    theta = jnp.zeros(nspace.num_params)
    ok = fn(problem, theta)
    assert bool(ok.finite) and bool(ok.reached)
    for bad_problem, bad_theta in ((problem._replace(goal=problem.goal.at[1].set(jnp.nan)), theta),
                                   (problem, theta.at[0].set(jnp.inf))):
        res = fn(bad_problem, bad_theta)
        assert not bool(res.finite) and not bool(res.reached)
