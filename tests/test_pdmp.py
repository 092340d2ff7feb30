"""Tests of jaxhybrid.primitives.pdmp on synthetic demos and on the pbdlib 2-D letters."""

import jax
import jax.numpy as jnp
import numpy as np

from jaxhybrid.primitives.dmp import extract_forcing, make_dmp_params, phase, rollout
from jaxhybrid.primitives.gmm import EMConfig
from jaxhybrid.primitives.pdmp import acceleration_moments, fit_prob_dmp, forcing_dataset, mean_rollout

fit_jit = jax.jit(fit_prob_dmp, static_argnames=("num_components", "em_config"))


def _synthetic(m=5, n=200, seed=0):
    rng = np.random.default_rng(seed)
    t = np.linspace(0, 1, n)[:, None]
    mj = 10 * t**3 - 15 * t**4 + 6 * t**5  # starts and ends at rest
    base = np.concatenate([mj, 0.5 * np.sin(np.pi * t) ** 2 + 0.3 * mj], 1)
    return np.stack([base * rng.uniform(0.9, 1.1) + 0.02 * rng.normal(size=2) for _ in range(m)])


def test_forcing_dataset_layout():
    demos = jnp.asarray(_synthetic(m=3, n=50), jnp.float32)
    p = make_dmp_params(2, tau=1.0, dt=1 / 49)
    data = forcing_dataset(p, demos)
    assert data.shape == (150, 3)
    np.testing.assert_allclose(np.asarray(data[50:100, 0]), np.asarray(phase(p, 50)))
    np.testing.assert_allclose(np.asarray(data[100:, 1:]), np.asarray(extract_forcing(p, demos[2])), rtol=1e-5)


def test_fit_synthetic_reproduces_mean_demo():
    demos = _synthetic()
    p = make_dmp_params(2, tau=1.0, dt=1 / 199)
    pdmp, info = fit_jit(p, jnp.asarray(demos, jnp.float32), num_components=6, em_config=EMConfig(max_iter=100))
    assert pdmp.forcing_mean.shape == (200, 2) and pdmp.forcing_cov.shape == (200, 2, 2)
    assert np.all(np.isfinite(np.asarray(pdmp.forcing_cov))) and np.isfinite(float(info.log_likelihood))
    assert np.all(np.linalg.eigvalsh(np.asarray(pdmp.forcing_cov, np.float64)) > 0)
    mean_demo = demos.mean(0)
    traj = mean_rollout(pdmp, jnp.asarray(mean_demo[0], jnp.float32), jnp.asarray(mean_demo[-1], jnp.float32))
    err = np.abs(np.asarray(traj.position) - mean_demo).max()
    assert err < 0.05 * np.ptp(mean_demo), err


def test_acceleration_moments_match_rollout_step():
    demos = _synthetic()
    p = make_dmp_params(2, tau=1.0, dt=1 / 199)
    pdmp, _ = fit_jit(p, jnp.asarray(demos, jnp.float32), num_components=4, em_config=EMConfig(max_iter=30))
    y0, g = jnp.asarray(demos[0, 0], jnp.float32), jnp.asarray(demos[0, -1], jnp.float32)
    traj = rollout(p, y0, g, pdmp.forcing_mean)
    for n in (1, 57, 199):
        mean, cov = jax.jit(acceleration_moments)(pdmp, n, traj.position[n - 1], traj.velocity[n - 1], g)
        np.testing.assert_allclose(np.asarray(mean), np.asarray(traj.acceleration[n]), rtol=1e-4, atol=1e-4)
        s = float(pdmp.phase[n])
        np.testing.assert_allclose(np.asarray(cov), s**2 * np.asarray(pdmp.forcing_cov[n]), rtol=1e-5)


def test_pbdlib_letter_g(shared_data):
    import scipy.io

    m = scipy.io.loadmat(shared_data / "pbdlib-2dletters" / "G.mat", squeeze_me=True, struct_as_record=False)
    demos = np.stack([np.asarray(d.pos, np.float64).T for d in m["demos"]])  # (M, 200, 2)
    assert demos.shape[1:] == (200, 2)
    p = make_dmp_params(2, tau=1.0, dt=1 / 199)
    pdmp, info = fit_jit(p, jnp.asarray(demos, jnp.float32), num_components=8, em_config=EMConfig(max_iter=200))
    assert np.isfinite(float(info.log_likelihood))
    mean_demo = demos.mean(0)
    traj = mean_rollout(pdmp, jnp.asarray(mean_demo[0], jnp.float32), jnp.asarray(mean_demo[-1], jnp.float32))
    err = np.linalg.norm(np.asarray(traj.position) - mean_demo, axis=1)
    size = np.ptp(mean_demo, axis=0).max()
    assert err.mean() < 0.1 * size and err.max() < 0.25 * size, (err.mean(), err.max(), size)
