"""Gaussian mixture regression (paper eq. 3-5).

Conditioning a joint mixture :math:`p(x_i, x_o)` on an input :math:`x_i` gives the mixture
:math:`p(x_o \\mid x_i) = \\sum_k h_k(x_i)\\, \\mathcal{N}(\\hat\\mu_k(x_i), \\hat\\Sigma_k)` with

.. math::
    h_k = \\frac{w_k \\mathcal{N}(x_i \\mid \\mu_k^i, \\Sigma_k^{ii})}{\\sum_j w_j \\mathcal{N}(x_i \\mid \\mu_j^i, \\Sigma_j^{ii})},
    \\quad \\hat\\mu_k = \\mu_k^o + \\Sigma_k^{oi} (\\Sigma_k^{ii})^{-1} (x_i - \\mu_k^i),
    \\quad \\hat\\Sigma_k = \\Sigma_k^{oo} - \\Sigma_k^{oi} (\\Sigma_k^{ii})^{-1} \\Sigma_k^{io}

(eq. 3-4), which is approximated by one moment-matched Gaussian (eq. 5):
:math:`\\hat\\mu = \\sum_k h_k \\hat\\mu_k`,
:math:`\\hat\\Sigma = \\sum_k h_k (\\hat\\Sigma_k + \\hat\\mu_k \\hat\\mu_k^T) - \\hat\\mu\\hat\\mu^T`.
The covariance is evaluated in the algebraically identical, cancellation-free form
:math:`\\sum_k h_k (\\hat\\Sigma_k + (\\hat\\mu_k - \\hat\\mu)(\\hat\\mu_k - \\hat\\mu)^T)`, which is
positive semi-definite by construction in float32 too.

:func:`condition` handles one query; :func:`gmr` vmaps it over queries. Under ``vmap`` the
query-independent work (Cholesky factors, regression matrices, conditional covariances) is not
batched, so it is done once per call.

Examples:
    >>> import jax.numpy as jnp
    >>> from jaxhybrid.primitives.gmm import GMM
    >>> from jaxhybrid.primitives.gmr import gmr
    >>> gmm = GMM(jnp.ones(1), jnp.zeros((1, 2)), jnp.array([[[1.0, 0.5], [0.5, 1.0]]]))
    >>> mean, cov = gmr(gmm, jnp.array([[2.0]]))
    >>> mean.tolist(), cov.tolist()
    ([[1.0]], [[[0.75]]])
"""

from __future__ import annotations

import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax.scipy.linalg import cho_solve, solve_triangular

from jaxhybrid.errors import InvalidInputError
from jaxhybrid.primitives.gmm import GMM

Array = jax.Array


class GMRResult(NamedTuple):
    """Result of conditioning a mixture on one input.

    Attributes:
        mean: (Do,) moment-matched mean (eq. 5).
        covariance: (Do, Do) moment-matched covariance (eq. 5).
        responsibilities: (K,) :math:`h_k(x_i)` (eq. 4).
        component_means: (K, Do) conditional component means :math:`\\hat\\mu_k` (eq. 3).
        component_covariances: (K, Do, Do) conditional component covariances :math:`\\hat\\Sigma_k` (eq. 3).
    """

    mean: Array
    covariance: Array
    responsibilities: Array
    component_means: Array
    component_covariances: Array


def _split_dims(dim: int, in_dims: tuple[int, ...]) -> tuple[np.ndarray, np.ndarray]:
    in_idx = np.asarray(tuple(in_dims), dtype=int).reshape(-1)
    if in_idx.size == 0 or in_idx.size >= dim or len(set(in_idx.tolist())) != in_idx.size:
        raise InvalidInputError("in_dims", f"must be distinct and leave at least one output of {dim} dims, got {in_dims}")
    if np.any(in_idx < 0) or np.any(in_idx >= dim):
        raise InvalidInputError("in_dims", f"{in_dims} out of range for a {dim}-dimensional mixture")
    out_idx = np.setdiff1d(np.arange(dim), in_idx)
    return in_idx, out_idx


def condition(gmm: GMM, x_in: Array, in_dims: tuple[int, ...]) -> GMRResult:
    """Condition the mixture on one input value (eq. 3-5).

    Args:
        gmm: joint mixture with K components in D dimensions.
        x_in: (Di,) input values, in the order of ``in_dims``.
        in_dims: static tuple of the Di input dimensions; the Do = D - Di outputs are the remaining
            dimensions in increasing order.

    Returns:
        A :class:`GMRResult`.
    """
    in_idx, out_idx = _split_dims(gmm.means.shape[-1], in_dims)
    cov = gmm.covariances
    mu_i, mu_o = gmm.means[:, in_idx], gmm.means[:, out_idx]
    s_ii = cov[:, in_idx][:, :, in_idx]
    s_oi = cov[:, out_idx][:, :, in_idx]
    s_oo = cov[:, out_idx][:, :, out_idx]

    chol = jnp.linalg.cholesky(s_ii)  # (K, Di, Di)
    # Regression matrices A_k = S_oi S_ii^{-1}, stored transposed: (K, Di, Do).
    a_t = cho_solve((chol, True), jnp.swapaxes(s_oi, -1, -2))
    cond_cov = s_oo - jnp.einsum("koi,kip->kop", s_oi, a_t)
    cond_cov = 0.5 * (cond_cov + jnp.swapaxes(cond_cov, -1, -2))

    diff = x_in[None, :] - mu_i  # (K, Di)
    z = solve_triangular(chol, diff[..., None], lower=True)[..., 0]
    half_log_det = jnp.sum(jnp.log(jnp.diagonal(chol, axis1=-2, axis2=-1)), axis=-1)
    log_h = (
        jnp.log(gmm.weights) - half_log_det - 0.5 * jnp.sum(z * z, axis=-1) - 0.5 * len(in_idx) * math.log(2 * math.pi)
    )
    h = jax.nn.softmax(log_h)

    comp_means = mu_o + jnp.einsum("ki,kio->ko", diff, a_t)
    mean = h @ comp_means
    dev = comp_means - mean[None, :]
    covariance = jnp.einsum("k,kop->op", h, cond_cov) + jnp.einsum("k,ko,kp->op", h, dev, dev)
    return GMRResult(mean, covariance, h, comp_means, cond_cov)


def _conditional_components(gmm: GMM, in_idx: np.ndarray, out_idx: np.ndarray):
    """Query-independent parts of eq. 3-4: Cholesky of S_ii, regression matrices, conditional covariances."""
    cov = gmm.covariances
    s_ii = cov[:, in_idx][:, :, in_idx]
    s_oi = cov[:, out_idx][:, :, in_idx]
    s_oo = cov[:, out_idx][:, :, out_idx]
    if len(in_idx) == 1:  # scalar input (the phase): closed form, no LAPACK calls
        var = s_ii[:, 0, 0]
        a_t = s_oi[:, :, 0][:, None, :] / var[:, None, None]
        inv_chol = jax.lax.rsqrt(var)[:, None, None]
        half_log_det = 0.5 * jnp.log(var)
        cond_cov = s_oo - s_oi[:, :, 0][:, :, None] * a_t
    else:
        chol = jnp.linalg.cholesky(s_ii)  # (K, Di, Di)
        a_t = cho_solve((chol, True), jnp.swapaxes(s_oi, -1, -2))  # (K, Di, Do) = (S_oi S_ii^{-1})^T
        cond_cov = s_oo - jnp.einsum("koi,kip->kop", s_oi, a_t)
        eye = jnp.broadcast_to(jnp.eye(len(in_idx), dtype=cov.dtype), chol.shape)
        inv_chol = solve_triangular(chol, eye, lower=True)
        half_log_det = jnp.sum(jnp.log(jnp.diagonal(chol, axis1=-2, axis2=-1)), axis=-1)
    cond_cov = 0.5 * (cond_cov + jnp.swapaxes(cond_cov, -1, -2))
    return a_t, cond_cov, inv_chol, half_log_det


def gmr(gmm: GMM, x_in: Array, in_dims: tuple[int, ...] = (0,)) -> tuple[Array, Array]:
    """Moment-matched GMR at many queries; equal to :func:`condition` vmapped over queries.

    Written batched over the query axis with the contractions over the tiny dimensions (Di, K) as
    broadcasted products and sums, which XLA fuses; this is several times faster on CPU than
    ``vmap(condition)`` (see ``experiments/benchmarks/bench_core.py``).

    Args:
        gmm: joint mixture with K components in D dimensions.
        x_in: (Q, Di) queries (a (Q,) vector is read as Q one-dimensional queries).
        in_dims: static input dimensions, see :func:`condition`.

    Returns:
        ``(means, covariances)``: (Q, Do) and (Q, Do, Do).
    """
    x_in = jnp.asarray(x_in)
    if x_in.ndim == 1:
        x_in = x_in[:, None]
    in_idx, out_idx = _split_dims(gmm.means.shape[-1], tuple(in_dims))
    a_t, cond_cov, inv_chol, half_log_det = _conditional_components(gmm, in_idx, out_idx)
    mu_i, mu_o = gmm.means[:, in_idx], gmm.means[:, out_idx]
    diff = x_in[:, None, :] - mu_i[None, :, :]  # (Q, K, Di)
    z = jnp.sum(diff[:, :, None, :] * inv_chol[None], axis=-1)  # (Q, K, Di)
    log_h = (jnp.log(gmm.weights) - half_log_det - 0.5 * len(in_idx) * math.log(2 * math.pi))[None, :] - 0.5 * jnp.sum(
        z * z, axis=-1
    )
    h = jax.nn.softmax(log_h, axis=-1)  # (Q, K)
    comp_means = mu_o[None] + jnp.sum(diff[:, :, :, None] * a_t[None], axis=2)  # (Q, K, Do)
    mean = jnp.sum(h[:, :, None] * comp_means, axis=1)
    dev = comp_means - mean[:, None, :]
    hdev = h[:, :, None] * dev
    cov = jnp.sum(h[:, :, None, None] * cond_cov[None] + hdev[:, :, :, None] * dev[:, :, None, :], axis=1)
    return mean, cov
