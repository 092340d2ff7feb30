"""Joint limits enforced in the executed IK pass (jaxhybrid.kinematics.ik.limited_step)."""

import warnings

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.optimize import lsq_linear

from jaxhybrid.errors import GoalNotReachedWarning
from jaxhybrid.kinematics.ik import _dls_step, ik_pass, make_ik_params, limited_step, straight_path
from jaxhybrid.kinematics.nullspace import ConstantVelocity
from jaxhybrid.kinematics.robot import load_robot

ARM = """<mujoco><compiler angle="radian"/><worldbody>
  <body name="b1"><joint name="j1" type="hinge" axis="0 0 1" range="-2 2"/>
   <geom type="capsule" fromto="0 0 0 0.3 0 0" size="0.02"/>
   <body name="b2" pos="0.3 0 0"><joint name="j2" type="hinge" axis="0 1 0" range="{lo2} {hi2}"/>
    <geom type="capsule" fromto="0 0 0 0.25 0 0" size="0.02"/>
    <body name="b3" pos="0.25 0 0"><joint name="j3" type="hinge" axis="0 1 0" range="-2.5 2.5"/>
     <geom type="capsule" fromto="0 0 0 0.2 0 0" size="0.02"/>
     <body name="b4" pos="0.2 0 0"><joint name="j4" type="hinge" axis="0 1 0" range="-2.5 2.5"/>
      <geom type="capsule" fromto="0 0 0 0.15 0 0" size="0.02"/><site name="hand" pos="0.15 0 0"/>
 </body></body></body></body></worldbody></mujoco>"""


def _arm(lo2=-2.5, hi2=2.5):
    return load_robot(ARM.format(lo2=lo2, hi2=hi2), ee="hand")


def test_one_step_equals_the_box_constrained_damped_least_squares():
    """Where one joint would cross its limit, the step is the box-constrained optimum of the damped LS
    objective ||J dq - r||^2 + lambda^2 ||dq - v dt||^2 (SciPy's lsq_linear as the reference)."""
    with jax.enable_x64(True):
        robot = _arm()
        kin = robot.chain()
        q = jnp.array([0.1, 0.4, -0.6, 0.5])
        _, jac = kin.fk_and_jacobian(q)
        r = jnp.array([0.02, -0.01, 0.03])
        v = jnp.array([0.0, 0.3, -0.2, 0.1])
        dt = 0.05
        params = make_ik_params(damping=0.05, singular_threshold=1e-3)  # away from singularities: lambda = 0
        dq0, sigma, lam2 = _dls_step(jac, r, v, dt, params)
        assert float(lam2) == 0.0
        lower = np.full(4, -2.5)
        upper = np.full(4, 2.5)
        upper[1] = float(q[1] + 0.5 * dq0[1]) if dq0[1] > 0 else 2.5
        lower[1] = float(q[1] + 0.5 * dq0[1]) if dq0[1] < 0 else -2.5
        dq, sigma_l, lam2_l = limited_step(jac, r, v, dt, params, q, lower, upper)
        dq = np.asarray(dq)
        assert float(sigma_l) == pytest.approx(float(sigma), rel=1e-12) and float(lam2_l) == float(lam2)  # unconstrained
        assert np.all(np.asarray(q) + dq <= upper + 1e-12) and np.all(np.asarray(q) + dq >= lower - 1e-12)
        assert abs(dq[1] - 0.5 * float(dq0[1])) < 1e-12  # stopped at the limit
        # the reference: task rows weighted 1e4 (an exact task where feasible), prior rows weight 1
        w = 1e4
        a = np.vstack([w * np.asarray(jac), np.eye(4)])
        b = np.concatenate([w * np.asarray(r), np.asarray(v) * dt])
        ref = lsq_linear(a, b, bounds=(lower - np.asarray(q), upper - np.asarray(q)), tol=1e-14, lsmr_tol=1e-14).x
        np.testing.assert_allclose(dq, ref, atol=1e-5)  # the reference's finite task weight: ~2e-6 off exact
        np.testing.assert_allclose(np.asarray(jac) @ dq, np.asarray(r), atol=1e-9)  # the task is still met
        # no joint at a limit: the unconstrained step unchanged
        same, _, _ = limited_step(jac, r, v, dt, params, q, np.full(4, -2.5), np.full(4, 2.5))
        np.testing.assert_allclose(np.asarray(same), np.asarray(dq0), rtol=1e-12, atol=1e-15)


def test_the_pass_stays_within_limits_and_reaches_the_goal_where_the_free_pass_crosses():
    tight = 0.55
    robot = _arm(lo2=-2.5, hi2=tight)
    kin = robot.chain()
    q0 = jnp.array([0.0, 0.3, 0.6, 0.4])
    x0 = np.asarray(kin.fk(q0))
    goal = np.asarray(kin.fk(jnp.array([0.3, 0.5, 0.2, 0.6])))  # reachable with joint 2 within its limit
    path = jnp.asarray(straight_path(x0, goal, 200), jnp.float32)
    phase = jnp.linspace(1.0, 0.0, 200)
    ns = ConstantVelocity(4)
    theta = jnp.array([0.0, 1.0, 0.0, 0.0])  # pushes joint 2 up, into its tight limit
    params = make_ik_params()
    free = ik_pass(kin, q0, path, theta, ns, phase, 0.02, params)
    held = ik_pass(kin, q0, path, theta, ns, phase, 0.02, params, enforce_limits=True)
    assert float(free.max_limit_violation) > 0.05  # the test means something
    assert float(held.max_limit_violation) == 0.0
    assert np.max(np.asarray(held.q)[:, 1]) <= tight + 1e-6
    assert float(held.final_error) < 1e-3  # the other joints kept the task
    # under jit and vmap the same
    jitted = jax.jit(lambda th: ik_pass(kin, q0, path, th, ns, phase, 0.02, params, enforce_limits=True))
    np.testing.assert_allclose(np.asarray(jitted(theta).q), np.asarray(held.q), atol=1e-5)
    batch = jax.vmap(lambda th: ik_pass(kin, q0, path, th, ns, phase, 0.02, params, enforce_limits=True).q_final)(
        jnp.stack([theta, 0.5 * theta]))
    np.testing.assert_allclose(np.asarray(batch[0]), np.asarray(held.q_final), atol=1e-5)


def test_methods_that_execute_the_ik_keep_the_limits_by_default():
    from jaxhybrid.app.policy import HybridPolicy
    from jaxhybrid.demos.demonstrations import make_demonstrations
    from jaxhybrid.methods.hybrid import HybridConfig

    tight = 0.46  # the demos' joint 2 ends at ~0.457
    robot = _arm(lo2=-2.5, hi2=tight)
    kin = robot.chain()
    t = np.linspace(0.0, 2.0, 60)
    rng = np.random.default_rng(0)
    ts, xs, qs = [], [], []
    for _ in range(4):
        a = rng.normal(0.0, 0.02, 4)
        q = np.stack([0.3 * t / 2 + a[0], 0.2 + 0.25 * t / 2 + a[1], 0.5 - 0.3 * t / 2 + a[2], 0.3 + a[3] + 0 * t], -1)
        ts.append(t)
        qs.append(q)
        xs.append(np.asarray(jax.vmap(kin.fk)(jnp.asarray(q, jnp.float32))))
    demos = make_demonstrations(ts, xs, qs)
    # a goal whose posture has joint 2 at 0.58, past its limit: theta0's free pass follows it there
    goal = np.asarray(kin.fk(jnp.asarray(qs[0][-1] + np.array([0.0, 0.12, -0.1, 0.2]), jnp.float32)))
    out = {}
    for enforce in (False, True):
        pol = HybridPolicy.fit(demos, robot, config=HybridConfig(num_components=2, enforce_limits=enforce))
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            r = pol.adapt(goal, method="theta0")
        q = np.asarray(r.q)
        flagged = any(issubclass(w.category, GoalNotReachedWarning) for w in caught)
        out[enforce] = (int(np.sum(q[:, 1] > tight + 1e-6)), float(r.goal_error), bool(r.reached), flagged)
    assert out[False][0] > 0 and out[False][2], out  # without enforcement the executed pass crosses the limit
    n_beyond, err, reached, flagged = out[True]
    assert n_beyond == 0, out
    # reached within the tolerance, or flagged (reached False and a warning): never silently missed
    assert reached == (err <= 1e-3), out
    assert reached or flagged, out


def test_six_d_step_equals_the_box_constrained_damped_least_squares():
    """The full-pose step (pose_ik.limited_pose_step) on COMAN's 10 joints: where two joints would cross
    their limits, the box-constrained optimum of ||J_W dq - W r||^2 + lambda^2 ||dq - v dt||^2 (SciPy);
    with wide limits, exactly the unconstrained pose_dls_step."""
    from jaxhybrid.kinematics import pose_ik
    from jaxhybrid.kinematics.pose import pose_kinematics
    from jaxhybrid.paper.coman import coman

    with jax.enable_x64(True):
        robot = coman()
        pkin = pose_kinematics(robot)
        q = jnp.asarray(robot.random_q(np.random.default_rng(5), 1)[0])
        _, _, jac = pkin.fk_pose_and_jacobian(q)
        rows = jac * jnp.array([1.0, 1.0, 1.0, 0.5, 0.5, 0.5])[:, None]
        r = jnp.array([0.02, -0.01, 0.015, 0.01, 0.02, -0.01])
        v = jnp.linspace(-0.2, 0.3, 10)
        dt = 0.05
        params = pose_ik.make_pose_ik_params(damping=0.05, singular_threshold=1e-3)
        u = [jnp.asarray(1.0 / np.sqrt(6.0))] * 6
        dq0, sigma, lam2, _ = pose_ik.pose_dls_step(rows, r, v, dt, params, u)
        assert float(lam2) == 0.0
        wide = pose_ik.limited_pose_step(rows, r, v, dt, params, u, q, np.full(10, -9.0), np.full(10, 9.0))
        np.testing.assert_allclose(wide[0], dq0, rtol=1e-12, atol=1e-15)  # the same solve (masks of ones)
        lower, upper = np.full(10, -9.0), np.full(10, 9.0)
        for j in np.argsort(-np.abs(np.asarray(dq0)))[:2]:  # the two joints that move most stop half-way
            bound = float(q[j] + 0.5 * dq0[j])
            (upper if dq0[j] > 0 else lower)[j] = bound
        dq, sigma_l, lam2_l, _ = pose_ik.limited_pose_step(rows, r, v, dt, params, u, q, lower, upper)
        dq = np.asarray(dq)
        assert float(sigma_l) == pytest.approx(float(sigma), rel=1e-12) and float(lam2_l) == 0.0
        assert np.all(np.asarray(q) + dq <= upper + 1e-12) and np.all(np.asarray(q) + dq >= lower - 1e-12)
        w = 1e4
        a = np.vstack([w * np.asarray(rows), np.eye(10)])
        b = np.concatenate([w * np.asarray(r), np.asarray(v) * dt])
        ref = lsq_linear(a, b, bounds=(lower - np.asarray(q), upper - np.asarray(q)), tol=1e-14, lsmr_tol=1e-14).x
        np.testing.assert_allclose(dq, ref, atol=1e-5)


def test_full_pose_methods_keep_the_limits_by_default():
    """A full-pose policy on COMAN with limits tightened around its demonstrations: theta0 with eq. 6
    (enforce_limits=False) leaves them, the default executed pass keeps them and still reaches the pose."""
    import dataclasses

    import jaxhybrid as jh
    from jaxhybrid.paper.coman import coman
    from jaxhybrid.paper.teacher import coman_teacher, teacher_demos

    robot = coman()
    teacher = coman_teacher(robot, "handshake", duration=2.0, num_steps=80)
    demos, _ = teacher_demos(robot, teacher, [0.25, -0.20, 0.15], 4, seed=0)
    q = np.asarray(demos.joints)
    tight = dataclasses.replace(robot, lower=q.min(axis=(0, 1)) - 0.02, upper=q.max(axis=(0, 1)) + 0.02)
    goal = np.array([0.30, -0.22, 0.18])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # EM convergence notes on these tiny demos
        kept = jh.HybridPolicy.fit(demos, tight, tau=2.0, orientation=True, num_components=3)
        free = jh.HybridPolicy.fit(demos, tight, tau=2.0, orientation=True,
                                   config=jh.HybridConfig(num_components=3, enforce_limits=False))
    eq6 = free.adapt(goal, method="theta0")
    assert int(eq6.num_beyond_limits) > 0, "the goal should ask the eq.-6 pass beyond the tightened limits"
    res = kept.adapt(goal, method="theta0")
    assert int(res.num_beyond_limits) == 0 and float(res.limit_violation) == 0.0
    assert float(res.goal_error) < 1e-3 and np.degrees(float(res.goal_angle_error)) < 0.5
