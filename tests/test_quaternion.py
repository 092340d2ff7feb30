"""jaxhybrid.primitives.quaternion against SciPy's Rotation and MuJoCo C's mju_* functions (float64)."""

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from jaxhybrid.primitives import quaternion as qt
from jaxhybrid.errors import InvalidInputError


def _random_quats(num, seed=0):
    q = np.random.default_rng(seed).normal(size=(num, 4))
    return q / np.linalg.norm(q, axis=1, keepdims=True)  # both hemispheres


def _scipy(q_wxyz):
    return Rotation.from_quat(np.asarray(q_wxyz)[..., [1, 2, 3, 0]])


def test_against_scipy():
    a, b = _random_quats(64, 0), _random_quats(64, 1)
    with jax.enable_x64(True):
        prod = qt.quat_multiply(a, b)
        ref = (_scipy(a) * _scipy(b)).as_quat()[:, [3, 0, 1, 2]]
        np.testing.assert_allclose(qt.positive_hemisphere(prod), qt.positive_hemisphere(ref), atol=1e-12)
        np.testing.assert_allclose(jnp.linalg.norm(prod, axis=-1), 1.0, atol=1e-14)
        np.testing.assert_allclose(qt.quat_log(a), _scipy(a).as_rotvec(), atol=1e-12)
        np.testing.assert_allclose(qt.quat_to_matrix(a), _scipy(a).as_matrix(), atol=1e-12)
        mats = _scipy(a).as_matrix()
        np.testing.assert_allclose(qt.matrix_to_quat(mats), qt.positive_hemisphere(a), atol=1e-12)
        rv = _scipy(a).as_rotvec()
        np.testing.assert_allclose(qt.quat_exp(rv), qt.positive_hemisphere(a), atol=1e-12)
        angle = qt.quat_angle(a, b)
        np.testing.assert_allclose(angle, (_scipy(a) * _scipy(b).inv()).magnitude(), atol=1e-12)
        np.testing.assert_allclose(qt.quat_error(a, b), (_scipy(a) * _scipy(b).inv()).as_rotvec(), atol=1e-12)
        v = np.random.default_rng(2).normal(size=(64, 3))
        np.testing.assert_allclose(qt.quat_rotate(a, v), _scipy(a).apply(v), atol=1e-12)


def test_matrix_to_quat_near_180_degrees():
    # rotations by ~pi about many axes: the trace formula alone would cancel catastrophically
    axes = np.random.default_rng(3).normal(size=(32, 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    rv = axes * (np.pi - np.logspace(-9, -1, 32))[:, None]
    mats = Rotation.from_rotvec(rv).as_matrix()
    with jax.enable_x64(True):
        q = qt.matrix_to_quat(mats)
        np.testing.assert_allclose(qt.quat_to_matrix(q), mats, atol=1e-12)
        np.testing.assert_allclose(jnp.linalg.norm(q, axis=-1), 1.0, atol=1e-14)


def test_against_mujoco_c():
    a, b = _random_quats(20, 4), _random_quats(20, 5)
    with jax.enable_x64(True):
        for qa, qb in zip(a, b):
            ref = np.zeros(4)
            mujoco.mju_mulQuat(ref, qa, qb)
            np.testing.assert_allclose(qt.quat_multiply(qa, qb), ref, atol=1e-14)
            mujoco.mju_negQuat(ref, qa)
            np.testing.assert_allclose(qt.quat_conjugate(qa), ref, atol=1e-15)
            mat = np.zeros(9)
            mujoco.mju_quat2Mat(mat, qa)
            np.testing.assert_allclose(qt.quat_to_matrix(qa), mat.reshape(3, 3), atol=1e-14)
            back = np.zeros(4)
            mujoco.mju_mat2Quat(back, mat)
            np.testing.assert_allclose(qt.positive_hemisphere(qt.matrix_to_quat(mat.reshape(3, 3))),
                                       qt.positive_hemisphere(back), atol=1e-12)
            # mju_subQuat(res, qa, qb): qb * quat(res) = qa, res in qb's local frame
            vel = np.zeros(3)
            mujoco.mju_subQuat(vel, qa, qb)
            local = qt.quat_log(qt.quat_multiply(qt.quat_conjugate(qb), qa))
            np.testing.assert_allclose(local, vel, atol=1e-12)
            # mju_quat2Vel(res, quat, dt): angular velocity that rotates by quat in dt
            mujoco.mju_quat2Vel(vel, qt.positive_hemisphere(qa), 0.5)
            np.testing.assert_allclose(qt.quat_log(qa) / 0.5, vel, atol=1e-12)
            rv = np.random.default_rng(6).normal(size=3)
            ang = np.linalg.norm(rv)
            mujoco.mju_axisAngle2Quat(ref, rv / ang, ang)
            np.testing.assert_allclose(qt.quat_exp(rv), ref, atol=1e-14)


def test_exp_log_small_angles_and_gradients():
    with jax.enable_x64(True):
        for scale in (0.0, 1e-12, 1e-7, 1e-4, 1e-2):
            rv = np.array([0.3, -0.5, 0.8]) * scale
            q = qt.quat_exp(rv)
            np.testing.assert_allclose(q, Rotation.from_rotvec(rv).as_quat()[[3, 0, 1, 2]], atol=1e-16, rtol=1e-14)
            np.testing.assert_allclose(qt.quat_log(q), rv, atol=1e-18, rtol=1e-12)
            assert abs(float(jnp.linalg.norm(q)) - 1.0) < 1e-15
        # finite gradients at the identity (the where-trick), and d log(exp(r)) / dr = I there
        jac = jax.jacfwd(lambda r: qt.quat_log(qt.quat_exp(r)))(jnp.zeros(3))
        np.testing.assert_allclose(jac, np.eye(3), atol=1e-12)
        grad = jax.grad(lambda q: qt.quat_angle(q, jnp.array([1.0, 0, 0, 0])) ** 2)(jnp.array([1.0, 0, 0, 0]))
        assert np.all(np.isfinite(grad))


def test_sign_invariance_and_hemispheres():
    a, b = _random_quats(16, 7), _random_quats(16, 8)
    with jax.enable_x64(True):
        np.testing.assert_allclose(qt.quat_log(-a), qt.quat_log(a), atol=1e-14)
        np.testing.assert_allclose(qt.quat_error(a, -b), qt.quat_error(a, b), atol=1e-12)
        np.testing.assert_allclose(qt.quat_angle(-a, b), qt.quat_angle(a, b), atol=1e-12)
        al = qt.align_hemisphere(a, b)
        assert np.all(np.sum(np.asarray(al) * b, axis=-1) >= 0)
        np.testing.assert_allclose(np.abs(al), np.abs(a))
        seq = np.asarray(qt.quat_exp(np.linspace(0, 1, 50)[:, None] * np.array([0.2, 1.0, -0.4])))
        flipped = seq * np.where(np.arange(50) % 3 == 1, -1.0, 1.0)[:, None]
        np.testing.assert_allclose(qt.make_continuous(flipped), seq, atol=1e-15)


def test_jit_and_vmap_match_plain():
    a, b = jnp.asarray(_random_quats(8, 9), jnp.float32), jnp.asarray(_random_quats(8, 10), jnp.float32)
    for fn in (qt.quat_multiply, qt.quat_error, qt.quat_angle):
        np.testing.assert_allclose(jax.jit(fn)(a, b), fn(a, b), atol=1e-6)
        np.testing.assert_allclose(jax.vmap(fn)(a, b), np.stack([fn(x, y) for x, y in zip(a, b)]), atol=1e-6)
    for fn in (qt.quat_log, qt.quat_to_matrix, lambda q: qt.matrix_to_quat(qt.quat_to_matrix(q))):
        np.testing.assert_allclose(jax.vmap(fn)(a), jax.jit(fn)(a), atol=1e-6)
    np.testing.assert_allclose(jax.jit(qt.quat_exp)(qt.quat_log(a)), qt.positive_hemisphere(a), atol=1e-6)


def test_orders_are_explicit():
    q = _random_quats(5, 11)
    xyzw = q[:, [1, 2, 3, 0]]
    np.testing.assert_array_equal(qt.check_quaternion("quat", xyzw, "xyzw"), q)
    np.testing.assert_array_equal(qt.check_quaternion("quat", q, "wxyz"), q)
    np.testing.assert_array_equal(qt.from_xyzw(xyzw), np.float32(q))
    np.testing.assert_array_equal(qt.to_xyzw(q), np.float32(xyzw))
    for bad in (None, "auto", "WXYZ", 4):
        with pytest.raises(InvalidInputError, match="quat.order"):
            qt.check_quaternion("quat", q, bad)


@pytest.mark.parametrize("value, message", [
    (np.array([1.0, 0.0, 0.0, 1e-2]), "not unit length"),
    (np.array([1.0 + 2e-6, 0.0, 0.0, 0.0]), "not unit length"),
    (np.array([np.nan, 0.0, 0.0, 1.0]), "NaN"),
    (np.array([1.0, 0.0, 0.0]), "4 components"),
    (np.zeros((3, 5)), "4 components"),
    ("abc", "numeric"),
])
def test_bad_quaternions_name_the_field(value, message):
    with pytest.raises(InvalidInputError, match=f"goal_quat: .*{message}"):
        qt.check_quaternion("goal_quat", value, "wxyz")


def test_unit_tolerance_boundary():
    ok = np.array([1.0 + 5e-7, 0.0, 0.0, 0.0])
    np.testing.assert_array_equal(qt.check_quaternion("q", ok, "wxyz"), ok)
