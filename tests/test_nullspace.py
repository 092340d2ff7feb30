"""Tests of the null-space parameterisations."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxhybrid.errors import InvalidInputError
from jaxhybrid.kinematics.nullspace import ConstantVelocity, PostureAttractor, RBFVelocity


def test_constant_velocity():
    nsp = ConstantVelocity(3)
    assert nsp.num_params == 3 and hash(nsp) == hash(ConstantVelocity(3))
    theta = jnp.array([0.1, 0.2, -0.3])
    np.testing.assert_allclose(nsp.velocity(theta, 0.3, jnp.ones(3)), theta)


def test_rbf_velocity_interpolates_weights():
    nsp = RBFVelocity(2, 3)
    assert nsp.num_params == 6
    hash(nsp)
    w = np.array([[1.0, 0.0], [0.0, 1.0], [-1.0, 2.0]])
    v0 = nsp.velocity(jnp.asarray(w.reshape(-1)), 0.0, jnp.zeros(2))
    assert np.argmax(nsp.basis(0.0)) == 0 and np.isclose(float(jnp.sum(nsp.basis(0.7))), 1.0)
    basis = np.asarray(nsp.basis(0.0))
    np.testing.assert_allclose(v0, basis @ w, rtol=1e-6)
    vs = jax.jit(jax.vmap(lambda s: nsp.velocity(jnp.asarray(w.reshape(-1)), s, jnp.zeros(2))))(jnp.linspace(0, 1, 5))
    assert vs.shape == (5, 2) and np.all(np.isfinite(vs))


def test_posture_attractor():
    nsp = PostureAttractor(2, 2.0, (0.5, -0.5))
    assert nsp.q_preferred == (0.5, -0.5) and nsp.num_params == 2
    hash(nsp)
    v = nsp.velocity(jnp.array([0.1, 0.0]), 0.0, jnp.array([0.0, 0.0]))
    np.testing.assert_allclose(v, [1.2, -1.0], rtol=1e-6)


def test_bad_settings_and_theta():
    with pytest.raises(InvalidInputError, match="num_dofs"):
        ConstantVelocity(0)
    with pytest.raises(InvalidInputError, match="num_basis"):
        RBFVelocity(2, 0)
    with pytest.raises(InvalidInputError, match="width"):
        RBFVelocity(2, 3, width=-1.0)
    with pytest.raises(InvalidInputError, match="q_preferred"):
        PostureAttractor(3, 1.0, (0.0, 0.0))
    with pytest.raises(InvalidInputError, match="gain"):
        PostureAttractor(2, 0.0, (0.0, 0.0))
    with pytest.raises(InvalidInputError, match="theta"):
        ConstantVelocity(3).velocity(jnp.zeros(4), 0.0, jnp.zeros(3))
