"""Tests of the null-space IK (eq. 6): maths vs NumPy, path following, vmap/batch equivalence, gradients."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxhybrid.kinematics import ik
from jaxhybrid.errors import InvalidInputError
from jaxhybrid.kinematics.nullspace import ConstantVelocity, PostureAttractor, RBFVelocity
from jaxhybrid.kinematics.robot import load_robot, planar_arm
from jaxhybrid.paper.coman import COMAN_GOALS, coman


@pytest.fixture(scope="module")
def robot():
    return coman()


def _path(robot, goal, num):
    start, _ = robot.reference_fk_and_jacobian(robot.q_start)
    return ik.straight_path(start, goal, num)


def test_damped_pinv_and_projector_match_numpy():
    rng = np.random.default_rng(0)
    with jax.enable_x64(True):
        for _ in range(20):
            jac = rng.normal(size=(3, 7))
            pinv, sigma = ik.damped_pinv(jnp.asarray(jac), 0.05, 0.04)
            s = np.linalg.svd(jac, compute_uv=False)
            np.testing.assert_allclose(sigma, s.min(), rtol=1e-9)
            np.testing.assert_allclose(pinv, np.linalg.pinv(jac), atol=1e-10)
            proj = ik.nullspace_projector(jnp.asarray(jac), pinv)
            np.testing.assert_allclose(jac @ proj, 0.0, atol=1e-10)
            np.testing.assert_allclose(proj @ proj, proj, atol=1e-10)


def test_damping_acts_only_near_singularity():
    with jax.enable_x64(True):
        jac = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 0.01]])
        pinv, sigma = ik.damped_pinv(jnp.asarray(jac), 0.05, 0.04)
        lam2 = (1 - (0.01 / 0.04) ** 2) * 0.05**2
        np.testing.assert_allclose(sigma, 0.01, rtol=1e-9)
        np.testing.assert_allclose(pinv, jac.T @ np.linalg.inv(jac @ jac.T + lam2 * np.eye(3)), atol=1e-10)
        pinv0, sigma0 = ik.damped_pinv(jnp.zeros((3, 4)), 0.05, 0.04)  # exactly singular: finite
        assert np.all(np.isfinite(pinv0)) and float(sigma0) < 1e-10


def test_ik_increment_matches_eq6(robot):
    kin = robot.chain()
    with jax.enable_x64(True):
        q = jnp.asarray(robot.q_start)
        dxi, v = jnp.array([0.01, -0.02, 0.005]), jnp.linspace(-0.3, 0.3, 10)
        dq, sigma = ik.ik_increment(kin, q, dxi, v, 0.01, ik.make_ik_params())
        _, jac = robot.reference_fk_and_jacobian(np.asarray(q))
        pinv = np.linalg.pinv(jac)
        np.testing.assert_allclose(dq, pinv @ dxi + (np.eye(10) - pinv @ jac) @ v * 0.01, atol=1e-12)
        np.testing.assert_allclose(sigma, np.linalg.svd(jac, compute_uv=False).min(), rtol=1e-9)
        # null-space motion leaves the end-effector still to first order
        _, dq_null_sigma = None, None
        dq_null, _ = ik.ik_increment(kin, q, jnp.zeros(3), v, 1e-3, ik.make_ik_params())
        moved = kin.fk(q + dq_null) - kin.fk(q)
        assert float(jnp.linalg.norm(dq_null)) > 1e-4 and float(jnp.linalg.norm(moved)) < 1e-6


@pytest.mark.parametrize("goal_index", [0, 1])
def test_coman_reaches_paper_goals_within_limits(robot, goal_index):
    """Both paper goals, in the Waist frame, reached within 1 mm and within the joint limits."""
    n = 700
    path = _path(robot, COMAN_GOALS[goal_index], n)
    nsp = PostureAttractor(10, 2.0, tuple(robot.q_start))  # keeps the redundancy near q_start
    # the path is an argument, not a constant: both goals run one compiled program (the session's cache)
    res = jax.jit(lambda th, p: ik.ik_pass(robot.chain(), robot.q_start, p, th, nsp, np.linspace(1, 0, n), 0.01,
                                           ik.make_ik_params()))(jnp.zeros(10), jnp.asarray(path, jnp.float32))
    assert float(res.max_error) < 1e-3 and float(res.final_error) < 1e-3
    assert float(res.max_limit_violation) == 0.0
    assert np.all(np.asarray(res.q) >= robot.lower - 1e-6) and np.all(np.asarray(res.q) <= robot.upper + 1e-6)
    pos, _ = robot.reference_fk_and_jacobian(np.asarray(res.q_final, dtype=float))
    np.testing.assert_allclose(pos, COMAN_GOALS[goal_index], atol=1e-3)


def test_planar_path_following_and_open_loop():
    robot = planar_arm(3)
    kin = robot.chain()
    start, _ = robot.reference_fk_and_jacobian(robot.q_start)
    n = 100
    path = ik.straight_path(start, start + np.array([-0.2, -0.1, 0.0]), n)  # inwards, away from the stretched singularity
    # a planar arm's position Jacobian has rank 2 (its z row is zero): the IK leaves that row out of
    # the task, so the default damping does not act at these good postures
    args = (kin, robot.q_start, path, 0.2 * jnp.ones(3), ConstantVelocity(3), jnp.linspace(1, 0, n), 0.01,
            ik.make_ik_params())
    closed = jax.jit(lambda: ik.ik_pass(*args))()
    opened = jax.jit(lambda: ik.ik_pass(*args, feedback=False))()
    assert closed.q.shape == (n, 3) and float(closed.max_error) < 1e-3
    assert float(opened.max_error) < 5e-3  # drifts (no feedback) but follows
    np.testing.assert_allclose(closed.q[0], robot.q_start)
    assert float(closed.min_sigma) > 0.05 and float(closed.max_damping) == 0.0  # in-plane sigma, undamped


def test_jit_vmap_and_batch_equivalence(robot):
    kin = robot.chain()
    n, h = 40, 4
    path = _path(robot, COMAN_GOALS[0], n)
    phase = jnp.linspace(1, 0, n)
    params = ik.make_ik_params()
    for nsp in (ConstantVelocity(10), RBFVelocity(10, 3), PostureAttractor(10, 0.5, tuple(robot.q_start))):
        thetas = 0.3 * jax.random.normal(jax.random.key(0), (h, nsp.num_params))
        run = lambda th: ik.ik_pass(kin, robot.q_start, path, th, nsp, phase, 0.01, params, store_trajectory=False)
        vm = jax.jit(jax.vmap(run))(thetas)
        batch = jax.jit(lambda th: ik.ik_pass_batch(kin, robot.q_start, path, th, nsp, phase, 0.01, params))(thetas)
        if isinstance(nsp, RBFVelocity):  # vmap == Python loop (once; the others reuse vmap)
            run_jit = jax.jit(run)
            for i in range(h):
                np.testing.assert_allclose(vm.q_final[i], run_jit(thetas[i]).q_final, atol=1e-5)
        for field in ("q_final", "ee_final", "final_error", "max_error", "min_sigma", "max_limit_violation"):
            np.testing.assert_allclose(getattr(batch, field), getattr(vm, field), atol=2e-5, err_msg=field)
        assert batch.q is None and batch.q_final.shape == (h, 10)
    # per-rollout start states and paths, and the MJX fallback
    q0s = jnp.asarray(robot.q_start)[None] + 0.01 * jnp.arange(h)[:, None]
    paths = jnp.broadcast_to(jnp.asarray(path, jnp.float32), (h, n, 3))
    nsp = ConstantVelocity(10)
    thetas = jnp.zeros((h, 10))
    b1 = ik.ik_pass_batch(kin, q0s, paths, thetas, nsp, phase, 0.01, params)
    b2 = jax.vmap(lambda q, p: ik.ik_pass(kin, q, p, jnp.zeros(10), nsp, phase, 0.01, params))(q0s, paths)
    np.testing.assert_allclose(b1.q_final, b2.q_final, atol=1e-5)


ARM3D = """<mujoco><compiler angle="radian"/><worldbody><body><joint name="a" axis="0 0 1" range="-3 3"/><geom size=".05"/>
  <body pos="0 0 .2"><joint name="b" axis="0 1 0" range="-3 3"/><geom size=".05"/>
  <body pos=".3 0 0"><joint name="c" axis="0 1 0" range="-3 3"/><geom size=".05"/>
  <site name="tip" pos=".3 0 0"/></body></body></body></worldbody></mujoco>"""


def test_mjx_backend_in_ik_pass():
    robot = load_robot(ARM3D, ee="tip", q_start=[0.2, 0.3, 0.8])
    start, _ = robot.reference_fk_and_jacobian(robot.q_start)
    path = ik.straight_path(start, start + np.array([0.05, 0.05, 0.0]), 10)
    args = (robot.q_start, path, jnp.zeros((2, 3)), ConstantVelocity(3), jnp.linspace(1, 0, 10), 0.01,
            ik.make_ik_params())
    a = jax.jit(lambda: ik.ik_pass_batch(robot.mjx(), *args))()
    b = jax.jit(lambda: ik.ik_pass_batch(robot.chain(), *args))()
    np.testing.assert_allclose(a.q_final, b.q_final, atol=1e-5)


def test_gradient_wrt_theta_matches_finite_differences(robot):
    kin = robot.chain()
    n = 20
    with jax.enable_x64(True):
        path = jnp.asarray(_path(robot, COMAN_GOALS[0], n))
        phase = jnp.linspace(1.0, 0.0, n)
        nsp = RBFVelocity(10, 2)

        def loss(theta):
            res = ik.ik_pass(kin, jnp.asarray(robot.q_start), path, theta, nsp, phase, 0.05, ik.make_ik_params())
            return jnp.sum(res.q_final**2) + res.max_error

        theta = 0.2 * jax.random.normal(jax.random.key(1), (nsp.num_params,), dtype=jnp.float64)
        # one compiled program (reverse mode) gives the gradient and, at the shifted thetas, the losses
        # of the central differences (a separate jit(loss) was a second float64 compile)
        value_and_grad = jax.jit(jax.value_and_grad(loss))
        grad = value_and_grad(theta)[1]
        assert np.all(np.isfinite(grad))
        f = lambda th: value_and_grad(th)[0]  # noqa: E731
        eps = 1e-6
        for i in range(0, nsp.num_params, 3):
            e = jnp.zeros_like(theta).at[i].set(eps)
            fd = (f(theta + e) - f(theta - e)) / (2 * eps)
            np.testing.assert_allclose(grad[i], fd, rtol=1e-5, atol=1e-7)


def test_unreachable_target_reports_without_nan(robot):
    n = 60
    path = _path(robot, np.array([2.0, -1.0, 0.5]), n)
    res = jax.jit(lambda: ik.ik_pass_batch(robot.chain(), robot.q_start, path, jnp.zeros((2, 10)),
                                           ConstantVelocity(10), jnp.linspace(1, 0, n), 0.01, ik.make_ik_params()))()
    for field in ("q_final", "ee_final", "final_error", "max_error", "min_sigma"):
        assert np.all(np.isfinite(getattr(res, field))), field
    assert np.all(res.final_error > 1.0) and np.all(res.min_sigma < 0.04)


def test_checked_wrappers_reject_bad_input(robot):
    kin = robot.chain()
    path = _path(robot, COMAN_GOALS[0], 5)
    nsp, phase = ConstantVelocity(10), np.linspace(1, 0, 5)
    good = dict(q0=robot.q_start, path=path, theta=np.zeros(10), phase=phase, dt=0.01)
    res = ik.ik_pass_checked(kin, nullspace=nsp, **good)
    assert res.q.shape == (5, 10)
    bad_cases = [("q0", np.zeros(9), "q0"), ("q0", np.full(10, np.nan), "q0"), ("theta", np.zeros(3), "theta"),
                 ("path", np.zeros((5, 2)), "path"), ("path", np.zeros((1, 3)), "path"),
                 ("phase", np.zeros(4), "phase"), ("dt", 0.0, "dt"), ("theta", [np.inf] * 10, "theta")]
    for key, value, field in bad_cases:
        with pytest.raises(InvalidInputError, match=f"^{field}: "):
            ik.ik_pass_checked(kin, nullspace=nsp, **{**good, key: value})
    with pytest.raises(InvalidInputError, match="nullspace"):
        ik.ik_pass_checked(kin, nullspace=ConstantVelocity(3), **good)
    with pytest.raises(InvalidInputError, match="leading axis"):
        ik.ik_pass_batch_checked(kin, np.zeros((3, 10)), path, np.zeros((2, 10)), nsp, phase, 0.01)
    batch = ik.ik_pass_batch_checked(kin, robot.q_start, path, np.zeros((2, 10)), nsp, phase, 0.01)
    assert batch.q_final.shape == (2, 10)
    with pytest.raises(InvalidInputError, match="damping"):
        ik.make_ik_params(damping=-1.0)
    with pytest.raises(InvalidInputError, match="jac"):
        ik.damped_pinv(jnp.zeros((2, 4)), 0.05, 0.04)


SIX_DOF_XML = """
<mujoco model="six"><compiler angle="radian"/><worldbody>
  <body name="base"><joint name="j0" axis="0 0 1" range="-3 3"/><geom size="0.05"/>
    <body name="upper" pos="0 0 0.3"><joint name="j1" axis="0 1 0" range="-2 2"/><geom size="0.05"/>
      <body name="fore" pos="0 0 0.4"><joint name="j2" axis="0 1 0" range="-2.5 2.5"/><geom size="0.05"/>
        <body name="w1" pos="0 0 0.35"><joint name="j3" axis="0 0 1" range="-3 3"/><geom size="0.03"/>
          <body name="w2"><joint name="j4" axis="0 1 0" range="-2 2"/><geom size="0.03"/>
            <body name="w3"><joint name="j5" axis="0 0 1" range="-3 3"/><geom size="0.03"/>
              <site name="tool" pos="0 0 0.1"/></body></body></body></body></body></body>
</worldbody></mujoco>
"""


@pytest.mark.parametrize("which", ["planar", "six_dof"])
def test_singular_postures_give_finite_steps_equal_to_lstsq_where_undamped(which):
    """Stretched, folded and at-the-limit postures (exactly singular ones included): every step is
    finite, and where no damping acts it is NumPy's minimum-norm least-squares step."""
    from jaxhybrid.kinematics.robot import load_robot

    if which == "planar":
        robot = planar_arm(3)
        postures = [[0.0, 0.0, 0.0], [0.0, np.pi, 0.0], [0.3, -2.6, 2.6], [2.6, 2.6, 2.6]]
    else:  # a spherical wrist (j3-j5 axes meet): stretched upright, elbow folded, wrist locked, limits
        robot = load_robot(SIX_DOF_XML, ee="tool")
        postures = [[0.0] * 6, [0.0, 0.0, 2.5, 0.0, 0.0, 0.0], [0.2, 0.5, -1.0, 0.3, 0.0, 0.1],
                    [3.0, 2.0, -2.5, 3.0, 2.0, -3.0]]
    kin = robot.chain()
    params = ik.make_ik_params()
    # one compiled step and one compiled fk/Jacobian for every posture and step (eagerly, each call
    # dispatched its chain walk again)
    step = jax.jit(lambda q, dxi: ik.ik_increment(kin, q, dxi, jnp.zeros(kin.num_dofs), 0.01, params))
    fk_and_jacobian = jax.jit(kin.fk_and_jacobian)
    rng = np.random.default_rng(0)
    for q in postures:
        q = jnp.asarray(q, jnp.float32)
        p0, jac = (np.asarray(a, float) for a in fk_and_jacobian(q))
        for dxi in [np.array([0.01, 0.0, 0.0]), np.array([0.0, 0.01, 0.0]), np.array([0.0, 0.0, 0.01]),
                    rng.normal(size=3) * 0.01]:
            dq, sigma = step(q, jnp.asarray(dxi, jnp.float32))
            assert np.all(np.isfinite(np.asarray(dq))) and np.isfinite(float(sigma)), (q, dxi)
            if float(sigma) >= float(params.singular_threshold):
                ref = np.linalg.lstsq(jac, dxi, rcond=1e-5)[0]
                np.testing.assert_allclose(np.asarray(dq), ref, atol=2e-5)
        # the checked pass from the exact singular posture stays finite too
        path = ik.straight_path(p0, p0 + np.array([-0.03, 0.02, 0.01 if which != "planar" else 0.0]), 15)
        res = ik.ik_pass_checked(kin, np.asarray(q), path, np.zeros(kin.num_dofs), ConstantVelocity(kin.num_dofs),
                                 np.ones(15), 0.01)
        assert np.all(np.isfinite(np.asarray(res.q))) and np.isfinite(float(res.max_damping))
