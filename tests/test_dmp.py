"""Tests of jaxhybrid.primitives.dmp against a plain NumPy loop of the Euler scheme."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxhybrid.primitives.dmp import (
    affine_rollout, affine_trajectory, apply_affine, extract_forcing, make_dmp_params, phase, rollout,
)
from jaxhybrid.errors import InvalidInputError

rollout_jit = jax.jit(rollout)
apply_affine_jit = jax.jit(apply_affine)


def _numpy_rollout(tau, alpha, kp, kv, dt, y0, g, f, yd0=None):
    n = f.shape[0]
    y, yd = np.array(y0, float), np.zeros_like(y0) if yd0 is None else np.array(yd0, float)
    pos, vel, acc = [y.copy()], [yd.copy()], [np.zeros_like(y)]
    for i in range(1, n):
        s = np.exp(-alpha * i * dt / tau)
        a = (kp * (g - y) - tau * kv * yd + s * f[i]) / tau**2
        y = y + yd * dt + a * dt**2
        yd = yd + a * dt
        pos.append(y.copy()), vel.append(yd.copy()), acc.append(a)
    return np.array(pos), np.array(vel), np.array(acc)


def _demo(n=300, d=3, seed=0):
    t = np.linspace(0, 1, n)[:, None]
    rng = np.random.default_rng(seed)
    return np.sin(np.pi * t * rng.uniform(0.5, 2, d)) + rng.normal(size=d) + 0.3 * t**2


def test_make_params_defaults_and_errors():
    p = make_dmp_params(3, dt=0.01)
    np.testing.assert_allclose(np.asarray(p.kv), 2 * np.sqrt(np.asarray(p.kp)))
    assert p.kp.shape == (3,) and p.tau.shape == () and p.kp.dtype == jnp.float32
    assert 0.01 <= float(np.exp(-p.alpha)) <= 0.05  # s(t = tau)
    p2 = make_dmp_params(2, tau=2.0, kp=[50.0, 80.0], kv=3.0, dt=0.1)
    np.testing.assert_allclose(np.asarray(p2.kv), [3.0, 3.0])
    for kwargs, field in [
        (dict(dt=0.0), "dt"), (dict(dt=0.01, tau=-1.0), "tau"), (dict(dt=0.01, alpha=0.0), "alpha"),
        (dict(dt=0.01, kp=[1.0, -1.0, 1.0]), "kp"), (dict(dt=0.01, kv=0.0), "kv"), (dict(dt=0.01, kp=[1.0, 2.0]), "kp"),
        (dict(dt=np.nan), "dt"),
    ]:
        with pytest.raises(InvalidInputError) as exc:
            make_dmp_params(3, **kwargs)
        assert exc.value.field == field
    with pytest.raises(InvalidInputError, match="dim"):
        make_dmp_params(0, dt=0.1)


def test_critically_damped_no_overshoot():
    p = make_dmp_params(1, tau=1.0, dt=0.001)
    traj = rollout(p, jnp.zeros(1), jnp.ones(1), jnp.zeros((3001, 1)))
    pos = np.asarray(traj.position[:, 0])
    assert pos.max() <= 1.0 + 1e-5 and abs(pos[-1] - 1.0) < 1e-3
    assert np.all(np.diff(pos) >= -1e-6)


def test_phase():
    p = make_dmp_params(2, tau=2.0, alpha=3.0, dt=0.05)
    np.testing.assert_allclose(np.asarray(phase(p, 41)), np.exp(-3.0 * np.arange(41) * 0.05 / 2.0), rtol=1e-6)


def test_rollout_matches_numpy_loop():
    p = make_dmp_params(3, tau=1.5, kp=[80.0, 100.0, 120.0], dt=0.005)
    rng = np.random.default_rng(0)
    f = rng.normal(size=(300, 3)) * 20
    y0, g, yd0 = rng.normal(size=3), rng.normal(size=3), rng.normal(size=3)
    traj = jax.jit(rollout)(p, jnp.asarray(y0, jnp.float32), jnp.asarray(g, jnp.float32), jnp.asarray(f, jnp.float32), jnp.asarray(yd0, jnp.float32))
    want = _numpy_rollout(1.5, 4.0, np.array([80.0, 100.0, 120.0]), 2 * np.sqrt([80.0, 100.0, 120.0]), 0.005, y0, g, f, yd0)
    for got, ref in zip(traj, want):
        np.testing.assert_allclose(np.asarray(got), ref, rtol=1e-4, atol=1e-4)


def test_extracted_forcing_reproduces_demo_float64():
    with jax.enable_x64(True):
        y = jnp.asarray(_demo(), jnp.float64)
        p = make_dmp_params(3, tau=1.0, dt=1.0 / 299)
        assert p.tau.dtype == jnp.float64
        f = extract_forcing(p, y)
        traj = rollout(p, y[0], y[-1], f)
        np.testing.assert_allclose(np.asarray(traj.position), np.asarray(y), atol=1e-9)
        np.testing.assert_allclose(np.asarray(f[0]), np.asarray(f[1]))


def test_extracted_forcing_reproduces_demo_float32():
    y = jnp.asarray(_demo(), jnp.float32)
    p = make_dmp_params(3, tau=1.0, dt=1.0 / 299)
    traj = jax.jit(rollout)(p, y[0], y[-1], extract_forcing(p, y))
    np.testing.assert_allclose(np.asarray(traj.position), np.asarray(y), atol=2e-3)


def test_extract_forcing_continuous_form():
    with jax.enable_x64(True):
        p = make_dmp_params(2, tau=1.0, dt=0.001, kp=100.0)
        t = np.arange(1001) * 0.001
        y = np.stack([np.sin(t), t**3], 1)
        yd = np.stack([np.cos(t), 3 * t**2], 1)
        ydd = np.stack([-np.sin(t), 6 * t], 1)
        f = extract_forcing(p, jnp.asarray(y), jnp.asarray(y[-1]), jnp.asarray(yd), jnp.asarray(ydd))
        s = np.exp(-4.0 * t)[:, None]
        want = (ydd - 100.0 * (y[-1] - y) + 20.0 * yd) / s
        np.testing.assert_allclose(np.asarray(f), want, rtol=1e-10)
        f2 = extract_forcing(p, jnp.asarray(y), velocities=jnp.asarray(yd))  # accelerations by gradient
        np.testing.assert_allclose(np.asarray(f2[5:-5]), want[5:-5], rtol=1e-4, atol=1e-3)


def test_affine_equals_scan_for_random_goals():
    with jax.enable_x64(True):
        p = make_dmp_params(3, tau=1.0, kp=[60.0, 100.0, 150.0], dt=1.0 / 199)
        rng = np.random.default_rng(1)
        f = jnp.asarray(rng.normal(size=(200, 3)) * 30)
        aff_traj = jax.jit(affine_trajectory)(p, f)
        aff = jax.jit(affine_rollout)(p, f)
        y0, yd0 = jnp.asarray(rng.normal(size=3)), jnp.asarray(rng.normal(size=3))
        goals = jnp.asarray(rng.normal(size=(5, 3)))
        batch = apply_affine(aff, y0, goals, yd0)
        assert batch.shape == (5, 200, 3)
        for b in range(5):
            ref = rollout_jit(p, y0, goals[b], f, yd0)
            np.testing.assert_allclose(np.asarray(batch[b]), np.asarray(ref.position), atol=1e-10)
            np.testing.assert_allclose(np.asarray(apply_affine_jit(aff_traj.velocity, y0, goals[b], yd0)), np.asarray(ref.velocity), atol=1e-9)
            np.testing.assert_allclose(np.asarray(apply_affine_jit(aff_traj.acceleration, y0, goals[b], yd0)), np.asarray(ref.acceleration), atol=1e-8)
        ref0 = rollout_jit(p, y0, goals[0], f)
        np.testing.assert_allclose(np.asarray(apply_affine(aff, y0, goals[0])), np.asarray(ref0.position), atol=1e-10)


def test_rollout_vmap_over_goals():
    p = make_dmp_params(2, tau=1.0, dt=0.01)
    f = jnp.ones((101, 2))
    goals = jnp.asarray(np.random.default_rng(0).normal(size=(4, 2)), jnp.float32)
    batched = jax.vmap(lambda g: rollout(p, jnp.zeros(2), g, f).position)(goals)
    for b in range(4):
        np.testing.assert_allclose(np.asarray(batched[b]), np.asarray(rollout_jit(p, jnp.zeros(2), goals[b], f).position), atol=1e-6)
