"""Probabilistic DMP: a GMM on the joint {phase, forcing} data of several demonstrations.

Each demonstration's forcing term is extracted with :func:`jaxhybrid.primitives.dmp.extract_forcing` (its
own goal: its last sample), the rows :math:`[s_n, f_n]` of all demonstrations are modelled by a
GMM (paper eq. 2), and GMR (eq. 3-5) at every step's phase gives the forcing distribution
:math:`\\mathcal{N}(\\hat f_n, \\hat\\Sigma^f_n)`. Through the Euler step of eq. 7 the acceleration at
step n is then Gaussian (eq. 9):

.. math::
    \\mathbb{E}[\\ddot y_n] = (K^p (g - y_{n-1}) - \\tau K^v \\dot y_{n-1} + s_n \\hat f_n)/\\tau^2, \\quad
    \\mathrm{Cov}[\\ddot y_n] = s_n^2 \\hat\\Sigma^f_n / \\tau^4.

Examples:
    >>> import jax.numpy as jnp
    >>> from jaxhybrid.primitives.dmp import make_dmp_params
    >>> from jaxhybrid.primitives.pdmp import fit_prob_dmp
    >>> t = jnp.linspace(0.0, 1.0, 100)
    >>> demos = jnp.stack([jnp.stack([t**2 * a, jnp.sin(3 * t) * a], -1) for a in (0.9, 1.0, 1.1)])
    >>> pdmp, info = fit_prob_dmp(make_dmp_params(2, tau=1.0, dt=0.01), demos, num_components=3)
    >>> pdmp.forcing_mean.shape, pdmp.forcing_cov.shape
    ((100, 2), (100, 2, 2))
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxhybrid.errors import InvalidInputError
from jaxhybrid.primitives.dmp import DMPParams, extract_forcing, phase, rollout, DMPTrajectory
from jaxhybrid.primitives.gmm import GMM, EMConfig, EMInfo, fit_gmm, init_kbins, init_kbins_active
from jaxhybrid.primitives.gmr import gmr

Array = jax.Array


class ProbDMP(NamedTuple):
    """A fitted probabilistic DMP.

    Attributes:
        params: DMP parameters (D dimensions).
        gmm: mixture on rows [s, f] (1 + D dimensions).
        phase: (N,) phase at every step.
        forcing_mean: (N, D) GMR mean of the forcing at every step's phase.
        forcing_cov: (N, D, D) GMR covariance of the forcing at every step's phase.
    """

    params: DMPParams
    gmm: GMM
    phase: Array
    forcing_mean: Array
    forcing_cov: Array


def forcing_dataset(params: DMPParams, positions: Array) -> Array:
    """Rows [s_n, f_n] of all demonstrations.

    Args:
        params: DMP parameters (D dimensions).
        positions: (M, N, D) M time-aligned demonstrations; each one's goal is its last sample.

    Returns:
        (M * N, 1 + D) data, demonstration-major.
    """
    num_demos, num_steps, dim = positions.shape
    forcing = jax.vmap(lambda y: extract_forcing(params, y))(positions)  # (M, N, D)
    s = jnp.broadcast_to(phase(params, num_steps)[None, :, None], (num_demos, num_steps, 1))
    return jnp.concatenate([s, forcing], axis=-1).reshape(num_demos * num_steps, 1 + dim)


def fit_prob_dmp(
    params: DMPParams, positions: Array, num_components: int = 4, em_config: EMConfig = EMConfig(), reg=1e-4,
    demo_weights: Array | None = None, num_active=None,
) -> tuple[ProbDMP, EMInfo]:
    """Fit a probabilistic DMP: k-bins init on the phase, EM, then GMR at every step.

    EM runs on per-dimension standardised data (so ``reg`` is relative to each dimension's
    variance) and the mixture is returned in the original units; ``info.log_likelihood`` is that of
    the standardised data.

    Pure and jittable with ``num_components`` and ``em_config`` static:
    ``jax.jit(fit_prob_dmp, static_argnames=("num_components", "em_config"))``. That compiles once
    per number of demonstrations M; to share one compile between M = 3 and 4 (or 5..8), pad with
    :func:`pad_demos` and pass its ``demo_weights`` (weight-0 copies have no influence at all).

    Args:
        params: DMP parameters (D dimensions).
        positions: (M, N, D) time-aligned demonstrations (M * N >= num_components).
        num_components: static number of Gaussians K.
        em_config: static EM settings.
        reg: () covariance regulariser, relative to each dimension's variance. The default 1e-4 (a
            noise floor of 1 % of a standard deviation) keeps float32 EM finite on 11-D COMAN data,
            where 1e-6 gave NaN under jit (components that are nearly singular in float32).
        demo_weights: optional (M,) non-negative weight of each demonstration (traced), applied to
            all its rows in the standardisation, the k-bins init and EM; ``None`` means all one.
            The weight-1 demonstrations must hold at least ``num_components`` rows.
        num_active: optional () integer k <= ``num_components`` (traced): fit k Gaussians in
            ``num_components`` slots, the others switched off (weight exactly 0;
            :func:`jaxhybrid.primitives.gmm.init_kbins_active`); equal to the K = k fit, and one compile
            serves every k. ``None``: all ``num_components`` (the plain fit).

    Returns:
        ``(pdmp, info)``: the :class:`ProbDMP` and the EM diagnostics.
    """
    data = forcing_dataset(params, positions)
    row_weights = None
    if demo_weights is not None:
        num_demos, num_steps = positions.shape[:2]
        w = jnp.asarray(demo_weights, data.dtype)
        row_weights = jnp.repeat(jnp.where(w > 0, w, 0.0), num_steps, total_repeat_length=num_demos * num_steps)
    gmm, info = fit_forcing_gmm(data, row_weights, num_components, em_config, reg, num_active)
    s = phase(params, positions.shape[1])
    mean, cov = gmr(gmm, s[:, None], (0,))
    return ProbDMP(params, gmm, s, mean, cov), info


def fit_forcing_gmm(data: Array, row_weights: Array | None, num_components: int, em_config: EMConfig = EMConfig(),
                    reg=1e-4, num_active=None) -> tuple[GMM, EMInfo]:
    """The GMM of :func:`fit_prob_dmp` on given rows ``data`` (R, 1 + D) = [s, f] (weighted rows optional):
    standardise per dimension, k-bins init on the phase (``num_active`` of ``num_components`` slots
    when given), EM, and the mixture mapped back to the original units."""
    # EM runs on standardised data: forcing terms of different joints differ by orders of magnitude
    # (up to 1e4 near the end of a movement, where 1/s is large), which breaks float32 Cholesky
    # factorisations; standardising makes the fit scale-invariant and ``reg`` relative to each
    # dimension's variance. The GMM is mapped back to the original units afterwards.
    if row_weights is None:
        centre = jnp.mean(data, axis=0)
        scale = jnp.std(data, axis=0)
    else:
        keep = (row_weights > 0)[:, None]
        data = jnp.where(keep, data, 0.0)  # a weight-0 demo may hold anything
        total = jnp.sum(row_weights)
        centre = jnp.sum(row_weights[:, None] * data, axis=0) / total
        dev = jnp.where(keep, data - centre[None], 0.0)
        scale = jnp.sqrt(jnp.sum(row_weights[:, None] * jnp.square(dev), axis=0) / total)
    scale = jnp.where(scale > 1e-8 * jnp.max(scale), scale, 1.0)
    z = (data - centre[None]) / scale[None]
    if num_active is None:
        init = init_kbins(z, num_components, reg, weights=row_weights)
    else:
        init = init_kbins_active(z, num_components, num_active, reg, weights=row_weights)
    gmm_z, info = fit_gmm(z, init, em_config, reg, weights=row_weights)
    gmm = GMM(
        weights=gmm_z.weights,
        means=gmm_z.means * scale[None] + centre[None],
        covariances=gmm_z.covariances * (scale[:, None] * scale[None, :])[None],
    )
    return gmm, info


def demo_bucket(num_demos: int) -> int:
    """The padded number of demonstrations: the next power of two (1, 2, 4, 8, 16, ...).

    Powers of two keep the number of distinct compiles logarithmic in M while wasting at most
    half the EM work on weight-0 rows (M = 5 pads to 8).
    """
    if isinstance(num_demos, bool) or not isinstance(num_demos, (int, np.integer)) or num_demos < 1:
        raise InvalidInputError("num_demos", f"must be a positive integer, got {num_demos!r}")
    return 1 << (int(num_demos) - 1).bit_length()


def pad_demos(*arrays, size: int | None = None) -> tuple[tuple[np.ndarray, ...], np.ndarray]:
    """Pad demonstration arrays along their first axis M with weight-0 copies (eager, NumPy).

    Args:
        *arrays: arrays with the same leading M (e.g. (M, N, 3) Cartesian and (M, N, D) joint demos).
        size: padded count >= M; default :func:`demo_bucket` (M), the next power of two.

    Returns:
        ``(padded, demo_weights)``: the arrays with ``size`` rows (rows M.. repeat the demos
        cyclically, so they stay finite and in range) and the (size,) weights, one for the real
        demonstrations and zero for the copies; pass both to :func:`fit_prob_dmp`.
    """
    if not arrays:
        raise InvalidInputError("arrays", "pass at least one array")
    arrs = [np.asarray(a) for a in arrays]
    m = arrs[0].shape[0] if arrs[0].ndim else 0
    for i, a in enumerate(arrs):
        if a.ndim == 0 or a.shape[0] != m:
            raise InvalidInputError(f"arrays[{i}]", f"must have the leading axis M={m} of arrays[0], got {a.shape}")
    size = demo_bucket(m) if size is None else size
    if isinstance(size, bool) or not isinstance(size, (int, np.integer)) or size < m:
        raise InvalidInputError("size", f"must be an integer >= the {m} demonstrations, got {size!r}")
    idx = np.arange(size) % m
    weights = (np.arange(size) < m).astype(np.float64)
    return tuple(a[idx] for a in arrs), weights


def acceleration_moments(pdmp: ProbDMP, n, y_prev: Array, yd_prev: Array, goal: Array) -> tuple[Array, Array]:
    """Mean and covariance of the step-n acceleration given the previous state (eq. 7, 9).

    Args:
        pdmp: fitted probabilistic DMP (D dimensions).
        n: () step index in 1..N-1 (may be traced).
        y_prev: (D,) position at step n-1.
        yd_prev: (D,) velocity at step n-1.
        goal: (D,) goal.

    Returns:
        ``(mean, cov)``: (D,) and (D, D).
    """
    p = pdmp.params
    s = pdmp.phase[n]
    mean = (p.kp * (goal - y_prev) - p.tau * p.kv * yd_prev + s * pdmp.forcing_mean[n]) / p.tau**2
    cov = jnp.square(s) * pdmp.forcing_cov[n] / p.tau**4
    return mean, cov


def mean_rollout(pdmp: ProbDMP, y0: Array, goal: Array, yd0: Array | None = None) -> DMPTrajectory:
    """Roll the DMP out with the GMR mean forcing (the most likely reproduction).

    Args:
        pdmp: fitted probabilistic DMP (D dimensions).
        y0: (D,) start.
        goal: (D,) goal.
        yd0: (D,) start velocity, zero if ``None``.

    Returns:
        The :class:`~jaxhybrid.primitives.dmp.DMPTrajectory` of N steps.
    """
    return rollout(pdmp.params, y0, goal, pdmp.forcing_mean, yd0)
