"""Pose kinematics against MuJoCo C; the 6-D null-space IK against NumPy and against jaxhybrid.kinematics.ik."""

import warnings

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxhybrid.kinematics import ik
from jaxhybrid.kinematics import pose_ik
from jaxhybrid.primitives import quaternion as qt
from jaxhybrid.demos.datasets import SAWYER_EE, sawyer_file, sawyer_robot
from jaxhybrid.errors import InvalidInputError
from jaxhybrid.kinematics.nullspace import ConstantVelocity, PostureAttractor
from jaxhybrid.paper.coman import coman
from jaxhybrid.kinematics.pose import pose_kinematics, reference_pose_and_jacobian
from jaxhybrid.kinematics.robot import load_robot, planar_arm


@pytest.fixture
def x64():
    """float64 for the test, restored afterwards."""
    with jax.enable_x64(True):
        yield


def _check_against_mujoco(robot, num=30, tol=1e-9):
    pkin = pose_kinematics(robot)
    qs = robot.random_q(np.random.default_rng(1), num)
    ref = [reference_pose_and_jacobian(robot, q) for q in qs]
    kin = robot.chain()

    def everything(q):  # one compile per robot: pose, Jacobian, quaternion and the chain backend's numbers
        return pkin.fk_pose_and_jacobian(q) + (pkin.fk_pose(q)[1],) + kin.fk_and_jacobian(q)

    pos, rot, jac, quats, p_chain, j_chain = jax.jit(jax.vmap(everything))(jnp.asarray(qs))
    np.testing.assert_allclose(pos, np.array([r[0] for r in ref]), atol=tol)
    np.testing.assert_allclose(rot, np.array([r[1] for r in ref]), atol=tol)
    np.testing.assert_allclose(jac, np.array([r[2] for r in ref]), atol=tol)
    # the quaternion of the hand against MuJoCo's mju_mat2Quat of site_xmat / xmat
    import mujoco
    for (_, mat, _), quat in zip(ref, quats):
        mq = np.zeros(4)
        mujoco.mju_mat2Quat(mq, mat.reshape(-1))
        assert float(qt.quat_angle(quat, mq)) < 10 * tol
        assert float(quat[0]) >= 0
    # position and position rows: the same numbers as the chain backend
    same = 1e-12 if pos.dtype == jnp.float64 else 1e-6
    np.testing.assert_allclose(pos, p_chain, atol=same)
    np.testing.assert_allclose(jac[:, :3], j_chain, atol=same)


def test_pose_kinematics_matches_mujoco_c(x64):
    for robot in (coman(), sawyer_robot()):  # site ee (COMAN), body ee (Sawyer URDF right_hand)
        _check_against_mujoco(robot)


def test_pose_kinematics_matches_mujoco_c_float32():
    _check_against_mujoco(coman(), num=10, tol=5e-5)


@pytest.mark.parametrize("name", ["panda", "iiwa14"])
def test_pose_kinematics_matches_mujoco_c_menagerie(shared_data, x64, name):
    files = {"panda": "menagerie-panda-kinematic/panda_nohand_kinematic.xml",
             "iiwa14": "menagerie-iiwa14-kinematic/iiwa14_kinematic.xml"}
    path = shared_data / files[name]
    if not path.exists():
        pytest.skip(f"{path} is not present")
    _check_against_mujoco(load_robot(path, ee="attachment_site"))


def _coman_problem(num_steps=120):
    robot = coman()
    kin = robot.chain()
    pkin = pose_kinematics(robot, kin)
    q0 = jnp.asarray(robot.q_start)
    p0, quat0 = pkin.fk_pose(q0)
    path = jnp.asarray(ik.straight_path(np.asarray(p0), np.asarray(p0) + np.array([0.04, -0.03, 0.06]), num_steps))
    s = jnp.linspace(0.0, 1.0, num_steps)[:, None]
    goal_q = qt.quat_multiply(qt.quat_exp(jnp.array([0.25, -0.2, 0.3])), quat0)
    quats = qt.quat_multiply(qt.quat_exp(s * qt.quat_error(goal_q, quat0)[None]), quat0[None])
    phase = jnp.exp(-4.0 * jnp.linspace(0.0, 1.0, num_steps))
    return robot, kin, pkin, q0, path, quats, phase, 7.0 / (num_steps - 1)


def test_orientation_weight_zero_equals_position_only_ik_pass(x64):
    """The 6-D pass at w = 0 is jaxhybrid.kinematics.ik.ik_pass (the 3-row fast path): the two cannot drift apart."""
    robot, kin, pkin, q0, path, quats, phase, dt = _coman_problem()
    ns = ConstantVelocity(robot.num_dofs)
    theta = jnp.asarray(np.random.default_rng(0).normal(scale=0.1, size=robot.num_dofs))
    for feedback in (True,):
        ref = jax.jit(lambda th: ik.ik_pass(kin, q0, path, th, ns, phase, dt, ik.make_ik_params(), feedback=feedback))(theta)
        got = jax.jit(lambda th: pose_ik.pose_ik_pass(pkin, q0, path, quats, th, ns, phase, dt,
                                                      pose_ik.make_pose_ik_params(orientation_weight=0.0),
                                                      pose_ik.PoseIKConfig(feedback=feedback)))(theta)
        np.testing.assert_allclose(got.q, ref.q, atol=1e-10)
        np.testing.assert_allclose(got.final_error, ref.final_error, atol=1e-12)
        np.testing.assert_allclose(got.max_error, ref.max_error, atol=1e-12)
        np.testing.assert_allclose(got.max_limit_violation, ref.max_limit_violation, atol=1e-12)
        np.testing.assert_allclose(got.min_sigma, ref.min_sigma, rtol=1e-4)  # estimate vs closed form
        assert float(got.min_sigma) >= float(ref.min_sigma) * (1 - 1e-9)


def test_pose_goal_is_reached_and_sigma_estimate(x64):
    robot, kin, pkin, q0, path, quats, phase, dt = _coman_problem()
    ns = PostureAttractor(robot.num_dofs, 1.0, tuple(robot.q_start))
    theta = jnp.full(robot.num_dofs, 0.05)
    params = pose_ik.make_pose_ik_params()
    res = jax.jit(lambda th: pose_ik.pose_ik_pass(pkin, q0, path, quats, th, ns, phase, dt, params))(theta)
    assert float(res.final_error) < 1e-3
    assert np.degrees(float(res.final_angle_error)) < 0.5
    assert np.degrees(float(res.max_angle_error)) < 1.0
    # independent check of the hand pose at q_final (MuJoCo C)
    pos, mat, _ = reference_pose_and_jacobian(robot, np.asarray(res.q_final))
    np.testing.assert_allclose(res.ee_final, pos, atol=1e-9)
    ref_q = np.zeros(4)
    import mujoco
    mujoco.mju_mat2Quat(ref_q, mat.reshape(-1))
    assert np.degrees(float(qt.quat_angle(quats[-1], ref_q))) < 0.5
    # min_sigma against numpy eigvalsh of the weighted Jacobian along the trajectory (MuJoCo C's Jacobian:
    # independent, and 119 eager pose_jacobian calls took ~35 s of op-by-op dispatch)
    w = float(params.orientation_weight)
    exact = []
    for q in np.asarray(res.q[:-1]):
        jac = reference_pose_and_jacobian(robot, q)[2]
        jac[3:] *= w
        exact.append(np.sqrt(np.linalg.eigvalsh(jac @ jac.T)[0]))
    assert float(res.min_sigma) >= min(exact) * (1 - 1e-9)
    np.testing.assert_allclose(res.min_sigma, min(exact), rtol=3e-3)  # warm-started estimate, 2 iterations


def test_dls_step_against_numpy_near_a_singularity(x64):
    """One damped step against the NumPy formula (eigvalsh for sigma_min, explicit inverse)."""
    rng = np.random.default_rng(3)
    u, _, vt = np.linalg.svd(rng.normal(size=(6, 7)))
    params = pose_ik.make_pose_ik_params(damping=0.05, singular_threshold=0.04)
    for smallest in (0.02, 0.2):
        sing = np.array([1.0, 0.8, 0.6, 0.5, 0.3, smallest])
        jac = u @ np.diag(sing) @ vt[:6]
        r, v = rng.normal(size=6) * 0.01, rng.normal(size=7)
        u0 = [jnp.asarray(1.0 / np.sqrt(6.0))] * 6
        dq, sigma, lam2, _ = pose_ik.pose_dls_step(jnp.asarray(jac), jnp.asarray(r), jnp.asarray(v),
                                                   0.1, params, u0, num_power_iter=30)
        sig = np.sqrt(np.linalg.eigvalsh(jac @ jac.T)[0])
        np.testing.assert_allclose(sigma, sig, rtol=1e-8)
        lam2_ref = (1 - (sig / 0.04) ** 2) * 0.05**2 if sig < 0.04 else 0.0
        np.testing.assert_allclose(lam2, lam2_ref, atol=1e-12)
        pinv = jac.T @ np.linalg.inv(jac @ jac.T + lam2_ref * np.eye(6))
        ref = pinv @ r + (np.eye(7) - pinv @ jac) @ v * 0.1
        np.testing.assert_allclose(np.asarray(dq), ref, atol=1e-12)
        assert (lam2_ref > 0) == (smallest < 0.04)


def test_batch_equals_vmap_and_plain():
    robot = sawyer_robot()
    pkin = pose_kinematics(robot)
    q0 = jnp.asarray(robot.q_start, jnp.float32)
    p0, quat0 = pkin.fk_pose(q0)
    num_steps = 30
    path = jnp.asarray(ik.straight_path(np.asarray(p0), np.asarray(p0) + np.array([0.03, 0.02, -0.03]), num_steps),
                       jnp.float32)
    s = jnp.linspace(0.0, 1.0, num_steps)[:, None]
    quats = qt.quat_multiply(qt.quat_exp(s * jnp.array([0.1, 0.2, -0.1])[None]), quat0[None])
    phase, dt = jnp.exp(-4.0 * s[:, 0]), 0.05
    ns = ConstantVelocity(robot.num_dofs)
    thetas = jnp.asarray(np.random.default_rng(1).normal(scale=0.1, size=(3, robot.num_dofs)), jnp.float32)
    params = pose_ik.make_pose_ik_params()
    batch = jax.jit(lambda th: pose_ik.pose_ik_pass_batch(pkin, q0, path, quats, th, ns, phase, dt, params))(thetas)
    single = jax.jit(jax.vmap(lambda th: pose_ik.pose_ik_pass(pkin, q0, path, quats, th, ns, phase, dt, params,
                                                             store_trajectory=False)))(thetas)
    for field in ("q_final", "ee_final", "quat_final", "final_error", "final_angle_error", "max_angle_error",
                  "min_sigma", "max_limit_violation"):
        np.testing.assert_allclose(getattr(batch, field), getattr(single, field), atol=2e-5, rtol=1e-4)
    assert float(jnp.max(batch.final_error)) < 1e-3 and np.degrees(float(jnp.max(batch.final_angle_error))) < 0.5
    # per-rollout start, paths and orientations (H, ., .) give the same as the shared ones
    tile = lambda a: jnp.tile(a[None], (3,) + (1,) * a.ndim)  # noqa: E731
    tiled = jax.jit(lambda th: pose_ik.pose_ik_pass_batch(pkin, tile(q0), tile(path), tile(quats), th, ns, phase, dt,
                                                          params))(thetas)
    np.testing.assert_allclose(tiled.q_final, batch.q_final, atol=1e-6)


def test_orientation_goal_needs_six_dofs():
    arm = planar_arm(3)
    pkin = pose_kinematics(arm)
    n = 5
    args = (np.asarray(arm.q_start), np.zeros((n, 3)), np.tile([1.0, 0, 0, 0], (n, 1)), np.zeros(3),
            ConstantVelocity(3), np.ones(n), 0.1)
    with pytest.raises(InvalidInputError, match="kin: an orientation goal needs at least 6 DoF.*has 3"):
        pose_ik.pose_ik_pass_checked(pkin, *args, quat_order="wxyz")
    with pytest.raises(InvalidInputError, match="at least 6 DoF"):
        pose_ik.pose_ik_pass(pkin, *args[:-1], args[-1], pose_ik.make_pose_ik_params())


def test_six_dofs_warn_that_no_null_space_is_left():
    joints = [f"right_j{i}" for i in range(6)]
    q_bent = np.asarray(sawyer_robot().q_start)  # the demos' start posture (the limits' middle is singular)
    robot = load_robot(sawyer_file("sawyer_kinematic.urdf"), ee=SAWYER_EE, joints=joints, held={"right_j6": 0.0},
                       q_start=q_bent[:6])
    pkin = pose_kinematics(robot)
    q0 = np.asarray(robot.q_start)
    p0, quat0 = (np.asarray(a) for a in pkin.fk_pose(jnp.asarray(q0)))
    n = 4
    with pytest.warns(pose_ik.NoNullSpaceWarning, match="no null space left"):
        res = pose_ik.pose_ik_pass_checked(pkin, q0, np.tile(p0, (n, 1)), np.tile(quat0, (n, 1)), np.zeros(6),
                                           ConstantVelocity(6), np.ones(n), 0.1, quat_order="wxyz")
    assert float(res.final_error) < 1e-4
    # 7 DoF: no warning
    full = sawyer_robot()
    pk7 = pose_kinematics(full)
    p7, quat7 = (np.asarray(a) for a in pk7.fk_pose(jnp.asarray(full.q_start)))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        pose_ik.check_pose_ik_inputs(pk7, full.q_start, np.tile(p7, (n, 1)), np.tile(quat7, (n, 1)), np.zeros(7),
                                     ConstantVelocity(7), np.ones(n), 0.1, quat_order="wxyz")


def test_bad_pose_inputs_name_the_field():
    robot = sawyer_robot()
    pkin = pose_kinematics(robot)
    n = 4
    good = dict(q0=robot.q_start, path=np.zeros((n, 3)), quats=np.tile([1.0, 0, 0, 0], (n, 1)), theta=np.zeros(7),
                nullspace=ConstantVelocity(7), phase=np.ones(n), dt=0.1)

    def check(match, order="wxyz", **change):
        args = {**good, **change}
        with pytest.raises(InvalidInputError, match=match):
            pose_ik.check_pose_ik_inputs(pkin, *args.values(), quat_order=order)

    check("quats.order", order=None)
    check("quats.order", order="auto")
    check("quats: .*not unit length", quats=np.tile([1.0, 0, 0, 0.01], (n, 1)))
    check("quats: .*NaN", quats=np.tile([np.nan, 0, 0, 1.0], (n, 1)))
    check("quats: .*4 components", quats=np.zeros((n, 3)))
    check("quats: expected shape", quats=np.tile([1.0, 0, 0, 0], (n + 1, 1)))
    check("q0: expected shape", q0=np.zeros(6))
    check("path: .*NaN", path=np.full((n, 3), np.nan))
    check("theta: expected shape", theta=np.zeros(3))
    with pytest.raises(InvalidInputError, match="kin: expected a PoseKinematics"):
        pose_ik.check_pose_ik_inputs(robot.chain(), *good.values(), quat_order="wxyz")
    with pytest.raises(InvalidInputError, match="orientation_weight"):
        pose_ik.make_pose_ik_params(orientation_weight=-1.0)
    with pytest.raises(InvalidInputError, match="num_power_iter"):
        pose_ik.PoseIKConfig(num_power_iter=0)


# ---------------------------------------------------------------- pose_ik_increments (the cost's IK steps)


def _pass_residuals(pkin, q_prev, path, quats):
    """The pass's closed-loop residuals at its own states, recomputed independently (fk_pose, quat_error)."""
    pos, quat = jax.vmap(pkin.fk_pose)(q_prev)
    return path[1:] - pos, qt.quat_error(quats[1:], quat)


def _increments_of_pass(pkin, q0, path, quats, theta, ns, phase, dt, params, config):
    res = pose_ik.pose_ik_pass(pkin, q0, path, quats, theta, ns, phase, dt, params, config)
    q_prev = res.q[:-1]
    r_pos, r_rot = _pass_residuals(pkin, q_prev, path, quats)
    v = jax.vmap(ns.velocity, in_axes=(None, 0, 0))(theta, phase[1:], q_prev)
    dq, sigma = pose_ik.pose_ik_increments(pkin, q_prev, r_pos, r_rot, v, dt, params)
    return res, dq, sigma


def test_increments_reproduce_the_pass(x64):
    """States and residuals of a pose_ik_pass trajectory give back the pass's own increments q[n] - q[n-1]."""
    robot, _, pkin, q0, path, quats, phase, dt = _coman_problem()
    ns = PostureAttractor(robot.num_dofs, 1.0, tuple(robot.q_start))
    theta = jnp.full(robot.num_dofs, 0.05)
    res, dq, sigma = jax.jit(lambda th: _increments_of_pass(pkin, q0, path, quats, th, ns, phase, dt,
                                                            pose_ik.make_pose_ik_params(), pose_ik.PoseIKConfig()))(theta)
    assert float(res.max_damping) == 0.0 and float(jnp.min(sigma)) > 0.04  # no damping along this path
    np.testing.assert_allclose(dq, jnp.diff(res.q, axis=0), rtol=0, atol=1e-9)


def test_increments_reproduce_the_pass_near_a_singularity(x64):
    """The Sawyer with its elbow stretched (right_j3 = 0): sigma_min 0.028-0.035 < epsilon, damped at every step."""
    robot = sawyer_robot()
    pkin = pose_kinematics(robot)
    q0 = np.array(robot.q_start, dtype=float)
    q0[3] = 0.0
    q0 = jnp.asarray(q0)
    num_steps = 120
    p0, quat0 = pkin.fk_pose(q0)
    path = jnp.asarray(ik.straight_path(np.asarray(p0), np.asarray(p0) + np.array([0.03, -0.02, 0.03]), num_steps))
    s = jnp.linspace(0.0, 1.0, num_steps)[:, None]
    quats = qt.quat_multiply(qt.quat_exp(s * jnp.array([0.1, 0.15, -0.1])[None]), quat0[None])
    phase, dt = jnp.exp(-4.0 * s[:, 0]), 7.0 / (num_steps - 1)
    ns = ConstantVelocity(robot.num_dofs)
    theta = jnp.asarray(np.random.default_rng(0).normal(scale=0.1, size=robot.num_dofs))
    params = pose_ik.make_pose_ik_params()
    run = jax.jit(lambda th, config: _increments_of_pass(pkin, q0, path, quats, th, ns, phase, dt, params, config),
                  static_argnums=1)
    # a pass whose sigma estimate has converged (30 warm-started iterations a step): the same steps
    res, dq, sigma = run(theta, pose_ik.PoseIKConfig(num_power_iter=30))
    assert float(res.max_damping) > 0.03 and float(jnp.max(sigma)) < 0.04
    np.testing.assert_allclose(dq, jnp.diff(res.q, axis=0), rtol=0, atol=1e-9)  # measured 2e-15
    # the default pass (1 warm-started iteration a step) lags behind the exact sigma, so its damping does
    res1, dq1, _ = run(theta, pose_ik.PoseIKConfig())
    rel = float(jnp.max(jnp.linalg.norm(dq1 - jnp.diff(res1.q, axis=0), axis=-1)
                        / jnp.linalg.norm(jnp.diff(res1.q, axis=0), axis=-1)))
    assert rel < 2e-2, rel  # measured 7.5e-3 (relative step difference)


def test_increments_at_zero_orientation_weight_equal_position_only(x64):
    robot = coman()
    kin, pkin = robot.chain(), pose_kinematics(robot)
    rng = np.random.default_rng(5)
    q = jnp.asarray(robot.random_q(rng, 64))
    dxi = jnp.asarray(rng.normal(scale=0.01, size=(64, 3)))
    r_rot = jnp.asarray(rng.normal(scale=0.3, size=(64, 3)))  # ignored at w = 0
    v = jnp.asarray(rng.normal(scale=0.2, size=(64, robot.num_dofs)))

    def both(q, dxi, r_rot, v):
        ref = ik.ik_increments(kin, q, dxi, v, 0.05, ik.make_ik_params(singular_threshold=0.1))
        got = pose_ik.pose_ik_increments(pkin, q, dxi, r_rot, v, 0.05,
                                         pose_ik.make_pose_ik_params(singular_threshold=0.1, orientation_weight=0.0))
        return ref, got

    (dq_ref, sig_ref), (dq, sig) = jax.jit(both)(q, dxi, r_rot, v)
    assert float(jnp.min(sig_ref)) < 0.1 < float(jnp.max(sig_ref))  # damped and undamped states both met
    np.testing.assert_allclose(dq, dq_ref, rtol=0, atol=1e-10)
    # sigma: exact where the damping depends on it; above it an upper bound (Rayleigh quotient, cold start)
    damped = np.asarray(sig_ref) < 0.1
    np.testing.assert_allclose(np.asarray(sig)[damped], np.asarray(sig_ref)[damped], rtol=1e-8)
    assert np.all(np.asarray(sig) >= np.asarray(sig_ref) * (1 - 1e-9))


def test_increments_against_numpy_dls_and_under_vmap_and_grad(x64):
    """One step per state against the NumPy formula (MuJoCo C Jacobian, eigvalsh, explicit inverse)."""
    robot = sawyer_robot()
    pkin = pose_kinematics(robot)
    rng = np.random.default_rng(7)
    num, dt = 40, 0.02
    q = robot.random_q(rng, num)
    r_pos, r_rot = rng.normal(scale=0.01, size=(num, 3)), rng.normal(scale=0.05, size=(num, 3))
    v = rng.normal(scale=0.3, size=(num, robot.num_dofs))
    params = pose_ik.make_pose_ik_params(singular_threshold=0.1)  # damping acts at a good share of them
    w, eps, lam_max = 0.5, 0.1, 0.05

    def f(q, r_pos, r_rot, v):
        return pose_ik.pose_ik_increments(pkin, q, r_pos, r_rot, v, dt, params)

    def loss(q, r_pos, r_rot, v):  # 2 inverse iterations: the same code path, a much smaller float64 grad compile
        return jnp.sum(pose_ik.pose_ik_increments(pkin, q, r_pos, r_rot, v, dt, params, num_power_iter=2)[0] ** 2)

    args = tuple(jnp.asarray(a) for a in (q, r_pos, r_rot, v))
    dq, sigma = jax.jit(f)(*args)
    damped = 0
    for k in range(num):
        _, _, jac = reference_pose_and_jacobian(robot, q[k])
        jac = jac.copy()
        jac[3:] *= w
        sig = np.sqrt(np.linalg.eigvalsh(jac @ jac.T)[0])
        lam2 = (1 - (sig / eps) ** 2) * lam_max**2 if sig < eps else 0.0
        damped += lam2 > 0
        pinv = jac.T @ np.linalg.inv(jac @ jac.T + lam2 * np.eye(6))
        r = np.concatenate([r_pos[k], w * r_rot[k]])
        ref = pinv @ r + (np.eye(robot.num_dofs) - pinv @ jac) @ v[k] * dt
        np.testing.assert_allclose(dq[k], ref, rtol=0, atol=1e-9)
        if lam2 > 0:  # where the damping depends on it, the estimate is sigma_min; elsewhere an upper bound
            np.testing.assert_allclose(sigma[k], sig, rtol=1e-6)
        assert float(sigma[k]) >= sig * (1 - 1e-9)
    assert 5 <= damped <= num - 5, damped
    # vmap over a leading axis (rollouts, seeds, folds) gives the same numbers
    few = tuple(x[:6] for x in args)
    batched = jax.jit(jax.vmap(f))(*(x.reshape(2, 3, -1) for x in few))[0]
    np.testing.assert_allclose(batched.reshape(6, -1), dq[:6], rtol=0, atol=1e-12)
    # differentiable: directional derivatives in q (forward mode; reverse mode through the unrolled 6x6
    # factorisations is a minutes-long float64 compile on CPU) against central differences, at a damped
    # and an undamped state
    pick = [int(np.argmin(np.asarray(sigma))), int(np.argmax(np.asarray(sigma)))]
    sub = tuple(x[jnp.asarray(pick)] for x in args)
    # one compiled jvp (a 70 s float64 compile) for both directions: the direction and the states are
    # arguments; its primal output is the loss itself, so the differences need no second program
    loss_and_deriv = jax.jit(lambda q, e, *rest: jax.jvp(lambda x: loss(x, *rest), (q,), (e,)))
    h = 1e-6
    for i in (0, 3):
        e = jnp.zeros_like(sub[0]).at[:, i].set(1.0)
        _, deriv = loss_and_deriv(sub[0], e, *sub[1:])
        fd = (loss_and_deriv(sub[0] + h * e, e, *sub[1:])[0] - loss_and_deriv(sub[0] - h * e, e, *sub[1:])[0]) / (2 * h)
        assert np.isfinite(float(deriv))
        np.testing.assert_allclose(deriv, fd, rtol=1e-5, atol=1e-10)


def test_increments_bad_input_names_the_field():
    robot = sawyer_robot()
    pkin = pose_kinematics(robot)
    good = dict(q_prev=np.zeros((5, 7)), r_pos=np.zeros((5, 3)), r_rot=np.zeros((5, 3)), null_vel=np.zeros((5, 7)))
    params = pose_ik.make_pose_ik_params()
    for field, bad in (("q_prev", np.zeros((5, 6))), ("r_pos", np.zeros((4, 3))), ("r_rot", np.zeros((5, 4))),
                       ("null_vel", np.zeros(7))):
        args = {**good, field: bad}
        with pytest.raises(InvalidInputError, match=f"^{field}: expected shape"):
            pose_ik.pose_ik_increments(pkin, *args.values(), 0.1, params)
    with pytest.raises(InvalidInputError, match="num_power_iter"):
        pose_ik.pose_ik_increments(pkin, *good.values(), 0.1, params, num_power_iter=0)
    arm = planar_arm(3)
    with pytest.raises(InvalidInputError, match="at least 6 DoF"):
        pose_ik.pose_ik_increments(pose_kinematics(arm), np.zeros((2, 3)), np.zeros((2, 3)), np.zeros((2, 3)),
                                   np.zeros((2, 3)), 0.1, params)
