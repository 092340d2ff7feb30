"""Benchmark of the probabilistic DMP core (EM, GMR, DMP rollout) against its peers.

Every JAX function is jitted, compiled ahead (``jax.jit(f).lower(...).compile()``, timed
separately), warmed up, then timed as the median of ``--repeats`` runs; its peer runs in the same
process on the same data. Usage::

    python experiments/benchmarks/bench_core.py [--out results.json] [--repeats 7]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
import warnings

import jax
import jax.numpy as jnp
import numpy as np
from sklearn.mixture import GaussianMixture

from jaxhybrid.primitives.dmp import affine_rollout, apply_affine, extract_forcing, make_dmp_params, rollout
from jaxhybrid.primitives.gmm import EMConfig, fit_gmm, init_kbins
from jaxhybrid.primitives.gmr import gmr
from jaxhybrid.primitives.pdmp import forcing_dataset as _raw_forcing_dataset


def forcing_dataset(params, positions):
    """{s, f} rows, standardised per dimension as ``fit_prob_dmp`` does before EM (float32-safe)."""
    data = _raw_forcing_dataset(params, positions)
    return (data - data.mean(0)[None]) / data.std(0)[None]

NUM_DEMOS, NUM_STEPS, DIM, K = 4, 700, 10, 4


def _median_time(fn, repeats):
    """Median wall time of ``fn()`` (which must block until done), after one warm-up call."""
    fn()
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return float(np.median(times))


def _compile(fn, *args, **static):
    t0 = time.perf_counter()
    compiled = jax.jit(fn, static_argnames=tuple(static) or None).lower(*args, **static).compile()
    return compiled, time.perf_counter() - t0


def _block(out):
    return jax.block_until_ready(out)


def make_demos(seed=0):
    """Realistic joint-space demos: 4 smooth 10-D reaching motions (min-jerk + bumps), at rest at both ends."""
    rng = np.random.default_rng(seed)
    t = np.linspace(0.0, 1.0, NUM_STEPS)[:, None]
    mj = 10 * t**3 - 15 * t**4 + 6 * t**5
    base_start, base_goal = rng.uniform(-1, 1, DIM), rng.uniform(-1, 1, DIM)
    bump_amp, bump_freq = rng.uniform(-0.4, 0.4, DIM), rng.integers(1, 3, DIM)
    demos = []
    for _ in range(NUM_DEMOS):
        start = base_start + 0.05 * rng.normal(size=DIM)
        goal = base_goal + 0.05 * rng.normal(size=DIM)
        bump = (bump_amp * (1 + 0.1 * rng.normal(size=DIM))) * np.sin(np.pi * t * bump_freq) ** 2
        demos.append(start + (goal - start) * mj + bump)
    return np.stack(demos)  # (M, N, D)


def bench_em(repeats, results):
    params = make_dmp_params(DIM, tau=7.0, dt=7.0 / (NUM_STEPS - 1))
    data = forcing_dataset(params, jnp.asarray(make_demos(), jnp.float32))  # (2800, 11)
    reg = 1e-4  # the regulariser fit_prob_dmp uses on standardised data
    init = init_kbins(data, K, reg)
    n_iter = 50
    cfg = EMConfig(max_iter=n_iter, tol=0.0)
    # the peer runs first: run right after the JAX loop, it measured up to 15x slower (thread contention)
    x64 = np.asarray(data, np.float64)
    w = np.asarray(init.weights, np.float64)
    prec = np.linalg.inv(np.asarray(init.covariances, np.float64))

    def sk(max_iter):
        gm = GaussianMixture(K, covariance_type="full", tol=0.0, max_iter=max_iter, reg_covar=reg,
                             weights_init=w / w.sum(), means_init=np.asarray(init.means, np.float64),
                             precisions_init=0.5 * (prec + np.swapaxes(prec, -1, -2)), init_params="random_from_data")
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            return gm.fit(x64)

    # per-iteration time without sklearn's fixed set-up cost: (T(n + 10) - T(10)) / n
    t_sk = (_median_time(lambda: sk(n_iter + 10), repeats) - _median_time(lambda: sk(10), repeats)) / n_iter
    t_sk_total = _median_time(lambda: sk(n_iter), repeats) / n_iter
    gm = sk(n_iter)
    fit = lambda x, g0, config: fit_gmm(x, g0, config, reg)  # noqa: E731
    compiled, t_compile = _compile(fit, data, init, config=cfg)
    t_jax = _median_time(lambda: _block(compiled(data, init)), repeats) / n_iter
    _, info = compiled(data, init)

    results["em"] = dict(
        data_shape=list(data.shape), num_components=K, num_iter=n_iter, compile_s=t_compile,
        jax_ms_per_iter=t_jax * 1e3, sklearn_ms_per_iter=t_sk * 1e3, sklearn_ms_per_iter_incl_setup=t_sk_total * 1e3,
        speedup=t_sk / t_jax, jax_final_mean_loglik=float(info.log_likelihood), sklearn_final_mean_loglik=float(gm.lower_bound_),
    )


def _numpy_gmr(w, mu, cov, q):
    """Vectorised NumPy GMR peer: 1-D input (dim 0), moment-matched mean and covariance."""
    s_ii, s_oi, s_oo = cov[:, 0, 0], cov[:, 1:, 0], cov[:, 1:, 1:]
    gain = s_oi / s_ii[:, None]  # (K, Do)
    cond_cov = s_oo - gain[:, :, None] * s_oi[:, None, :]
    diff = q[:, None] - mu[None, :, 0]  # (Q, K)
    logh = np.log(w) - 0.5 * np.log(2 * np.pi * s_ii) - 0.5 * diff**2 / s_ii
    h = np.exp(logh - logh.max(1, keepdims=True))
    h /= h.sum(1, keepdims=True)
    cm = mu[None, :, 1:] + diff[:, :, None] * gain[None]  # (Q, K, Do)
    mean = np.einsum("qk,qko->qo", h, cm)
    dev = cm - mean[:, None]
    cov_out = np.einsum("qk,kop->qop", h, cond_cov) + np.einsum("qk,qko,qkp->qop", h, dev, dev)
    return mean, cov_out


def bench_gmr(repeats, results):
    params = make_dmp_params(DIM, tau=7.0, dt=7.0 / (NUM_STEPS - 1))
    data = forcing_dataset(params, jnp.asarray(make_demos(), jnp.float32))
    gmm, _ = jax.jit(fit_gmm, static_argnames="config")(data, init_kbins(data, K, 1e-4), config=EMConfig(max_iter=100), reg=1e-4)
    q = data[:NUM_STEPS, :1]
    compiled, t_compile = _compile(gmr, gmm, q)
    t_jax = _median_time(lambda: _block(compiled(gmm, q)), max(repeats, 50))
    mean, cov = compiled(gmm, q)
    w, mu, cv = (np.asarray(a, np.float64) for a in gmm)
    qn = np.asarray(q[:, 0], np.float64)
    t_np = _median_time(lambda: _numpy_gmr(w, mu, cv, qn), max(repeats, 50))
    np_mean, np_cov = _numpy_gmr(w, mu, cv, qn)
    res = dict(num_queries=NUM_STEPS, compile_s=t_compile, jax_ms=t_jax * 1e3, numpy_ms=t_np * 1e3,
               max_abs_diff_mean_vs_numpy=float(np.abs(np.asarray(mean) - np_mean).max()),
               max_abs_diff_cov_vs_numpy=float(np.abs(np.asarray(cov) - np_cov).max()))
    try:
        import gmr as gmr_pkg

        ref = gmr_pkg.GMM(K, priors=w, means=mu, covariances=cv)
        t_pkg = _median_time(lambda: ref.predict(np.array([0]), qn[:, None]), repeats)
        res["gmr_package_predict_mean_only_ms"] = t_pkg * 1e3
        res["gmr_package_version"] = gmr_pkg.__version__
    except ImportError:
        res["gmr_package_predict_mean_only_ms"] = None
    results["gmr"] = res


def _numpy_rollout(tau, kp, kv, dt, s, y0, g, f):
    y, yd = y0.copy(), np.zeros_like(y0)
    pos = np.empty_like(f)
    pos[0] = y
    for n in range(1, f.shape[0]):
        acc = (kp * (g - y) - tau * kv * yd + s[n] * f[n]) / tau**2
        y = y + yd * dt + acc * dt * dt
        yd = yd + acc * dt
        pos[n] = y
    return pos


def bench_rollout(repeats, results):
    params = make_dmp_params(DIM, tau=7.0, dt=7.0 / (NUM_STEPS - 1))
    demo = jnp.asarray(make_demos()[0], jnp.float32)
    f = extract_forcing(params, demo)
    y0, g = demo[0], demo[-1]
    c_roll, t_c_roll = _compile(rollout, params, y0, g, f)
    t_roll = _median_time(lambda: _block(c_roll(params, y0, g, f)), max(repeats, 50))
    c_aff, t_c_aff = _compile(affine_rollout, params, f)
    t_aff_build = _median_time(lambda: _block(c_aff(params, f)), max(repeats, 50))
    aff = c_aff(params, f)
    goals = g[None, :] + 0.1 * jax.random.normal(jax.random.key(0), (1000, DIM))
    c_app1, t_c_app1 = _compile(apply_affine, aff, y0, g)
    t_app1 = _median_time(lambda: _block(c_app1(aff, y0, g)), max(repeats, 50))
    c_app, t_c_app = _compile(apply_affine, aff, y0, goals)
    t_app = _median_time(lambda: _block(c_app(aff, y0, goals)), repeats)
    kp, kv = np.asarray(params.kp, np.float64), np.asarray(params.kv, np.float64)
    s = np.exp(-4.0 * np.arange(NUM_STEPS) / (NUM_STEPS - 1))
    fn, y0n, gn = (np.asarray(a, np.float64) for a in (f, y0, g))
    t_np = _median_time(lambda: _numpy_rollout(7.0, kp, kv, 7.0 / (NUM_STEPS - 1), s, y0n, gn, fn), repeats)
    ref = _numpy_rollout(7.0, kp, kv, 7.0 / (NUM_STEPS - 1), s, y0n, gn, fn)
    results["rollout"] = dict(
        num_steps=NUM_STEPS, dim=DIM, scan_ms=t_roll * 1e3, scan_compile_s=t_c_roll,
        affine_build_ms=t_aff_build * 1e3, affine_build_compile_s=t_c_aff,
        affine_apply_1_goal_ms=t_app1 * 1e3, affine_apply_1_compile_s=t_c_app1,
        affine_apply_1000_goals_ms=t_app * 1e3, affine_apply_1000_compile_s=t_c_app,
        numpy_loop_ms=t_np * 1e3,
        max_abs_diff_vs_numpy=float(np.abs(np.asarray(c_roll(params, y0, g, f).position) - ref).max()),
    )


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", help="write the results as JSON to this path")
    ap.add_argument("--repeats", type=int, default=7)
    args = ap.parse_args()
    results = dict(
        device=str(jax.devices()[0]), platform=platform.processor() or platform.machine(), cpu_count=os.cpu_count(),
        jax_version=jax.__version__, dtype=str(jnp.zeros(()).dtype), xla_flags=os.environ.get("XLA_FLAGS", ""),
        repeats=args.repeats,
    )
    bench_em(args.repeats, results)
    bench_gmr(args.repeats, results)
    bench_rollout(args.repeats, results)

    em, gr, ro = results["em"], results["gmr"], results["rollout"]
    print(f"device {results['device']} ({results['cpu_count']} CPUs), jax {results['jax_version']}, dtype {results['dtype']}")
    print(f"{'benchmark':44s} {'jaxhybrid':>12s} {'peer':>12s} {'compile':>9s}")
    print(f"{'EM iteration, 2800x11, K=4 (ms/iter)':44s} {em['jax_ms_per_iter']:12.3f} {em['sklearn_ms_per_iter']:12.3f} {em['compile_s']:8.2f}s  sklearn; {em['speedup']:.1f}x")
    print(f"{'  final mean log-lik (jax / sklearn)':44s} {em['jax_final_mean_loglik']:12.5f} {em['sklearn_final_mean_loglik']:12.5f}")
    print(f"{'GMR mean+cov, 700 queries (ms)':44s} {gr['jax_ms']:12.3f} {gr['numpy_ms']:12.3f} {gr['compile_s']:8.2f}s  vectorised NumPy")
    if gr.get("gmr_package_predict_mean_only_ms") is not None:
        print(f"{'  gmr package predict (means only) (ms)':44s} {'':12s} {gr['gmr_package_predict_mean_only_ms']:12.3f}")
    print(f"{'DMP rollout scan, 700x10 (ms)':44s} {ro['scan_ms']:12.3f} {ro['numpy_loop_ms']:12.3f} {ro['scan_compile_s']:8.2f}s  NumPy loop")
    print(f"{'  affine coefficients build (ms)':44s} {ro['affine_build_ms']:12.3f} {'':12s} {ro['affine_build_compile_s']:8.2f}s")
    print(f"{'  affine apply, 1 goal (ms)':44s} {ro['affine_apply_1_goal_ms']:12.3f} {'':12s} {ro['affine_apply_1_compile_s']:8.2f}s")
    print(f"{'  affine apply, 1000 goals (ms)':44s} {ro['affine_apply_1000_goals_ms']:12.3f} {'':12s} {ro['affine_apply_1000_compile_s']:8.2f}s")
    if args.out:
        with open(args.out, "w") as fh:
            json.dump(results, fh, indent=2)


if __name__ == "__main__":
    main()
