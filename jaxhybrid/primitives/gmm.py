"""Gaussian mixture models fitted by expectation-maximisation (the GMM of paper eq. 2).

A mixture :math:`p(x) = \\sum_k w_k \\mathcal{N}(x \\mid \\mu_k, \\Sigma_k)` with full covariances is
fitted to the rows of ``x`` by EM. The E- and M-steps follow scikit-learn's ``GaussianMixture``
(``covariance_type="full"``) exactly, so the two agree to round-off from the same initial
parameters: ``reg`` is added to every covariance diagonal at every M-step, component masses get
``10 * eps`` added (which also keeps a collapsing component finite), and the reported
log-likelihood of an EM step is the one of the parameters *before* that step.

Numerical trouble is reported, never hidden: :class:`EMInfo` flags a covariance that became singular
(EM then stops and returns the last non-singular mixture instead of NaN), counts components that
ended (nearly) empty, and says whether EM converged. The eager :func:`fit_gmm_checked` turns these
flags into :class:`~jaxhybrid.errors.ConvergenceWarning` warnings (:func:`warn_if_degenerate`).

Everything here except :func:`fit_gmm_checked` is pure and un-jitted; the caller jits
(``jax.jit(fit_gmm, static_argnames="config")``) and may ``vmap`` over data sets or inits.
The data axis ``N`` belongs to the algorithm and is never vmapped.

Examples:
    >>> import jax, jax.numpy as jnp
    >>> from jaxhybrid.primitives.gmm import fit_gmm_checked
    >>> x = jax.random.normal(jax.random.key(0), (200, 2)).at[100:, 0].add(6.0)  # two clusters
    >>> gmm, info = fit_gmm_checked(x, 2)
    >>> gmm.means.shape, bool(info.converged), bool(info.singular), int(info.num_empty)
    ((2, 2), True, False, 0)
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax
from jax.scipy.linalg import solve_triangular
from jax.scipy.special import logsumexp

from jaxhybrid._validate import as_finite_array, integer, positive
from jaxhybrid.errors import ConvergenceWarning, EmptyComponentWarning, InvalidInputError

Array = jax.Array


class GMM(NamedTuple):
    """Parameters of a Gaussian mixture.

    Attributes:
        weights: (K,) mixing weights, summing to one.
        means: (K, D) component means.
        covariances: (K, D, D) full, symmetric positive-definite component covariances.
    """

    weights: Array
    means: Array
    covariances: Array


class EMInfo(NamedTuple):
    """Diagnostics of an EM fit.

    Attributes:
        log_likelihood: () mean per-sample log-likelihood (weighted by the sample weights, if any)
            computed in the last EM iteration, i.e. of the parameters before the final M-step
            (scikit-learn's ``lower_bound_``).
        num_iter: () int32 number of EM iterations run (scikit-learn's ``n_iter_``).
        converged: () bool, whether the change of the mean log-likelihood fell below ``tol``.
        singular: () bool, a component covariance was (or became) singular / non-finite (e.g.
            ``reg=0`` on data with a constant column). EM stopped at that point and returned the
            last mixture whose covariances were positive-definite (the initial one if none was);
            ``log_likelihood`` is then that of the last good E-step, or NaN if there was none.
        num_empty: () int32 number of components whose mass :math:`N w_k` (with sample weights:
            :math:`w_k \\sum_n v_n`) ended below :data:`EMPTY_MASS` samples (they explain no data;
            fewer components would do).
    """

    log_likelihood: Array
    num_iter: Array
    converged: Array
    singular: Array
    num_empty: Array


EMPTY_MASS = 1.0
"""A component with less than this many samples' worth of responsibility counts as empty."""


#: EM has converged when the mean log-likelihood changes by less than this many float ulps of itself.
RESOLUTION_ULPS = 16


@dataclass(frozen=True)
class EMConfig:
    """Static settings of :func:`fit_gmm` (hashable, pass as a static argument).

    Attributes:
        max_iter: maximum number of EM iterations (>= 1).
        tol: stop when the mean log-likelihood changes by less than this between two iterations
            (scikit-learn's convention), or by less than the working precision resolves of it
            (:data:`RESOLUTION_ULPS` units in the last place; in float64 that is far below any
            usual tol); ``tol=0`` runs exactly ``max_iter`` iterations.
    """

    max_iter: int = 1000
    tol: float = 1e-6

    def __post_init__(self):
        object.__setattr__(self, "max_iter", integer("max_iter", self.max_iter, minimum=1))
        if isinstance(self.tol, bool) or not (isinstance(self.tol, (int, float, np.floating, np.integer))
                                              and math.isfinite(self.tol) and self.tol >= 0):
            raise InvalidInputError("tol", f"must be a finite number >= 0, got {self.tol!r}")


def _cholesky_factors(covariances: Array) -> tuple[Array, Array]:
    """Inverse Cholesky factors and log-determinants.

    Returns:
        ``(inv_chol, half_log_det)``: (K, D, D) lower-triangular :math:`L_k^{-1}` with
        :math:`\\Sigma_k = L_k L_k^T`, and (K,) :math:`\\tfrac12 \\log|\\Sigma_k|`.
    """
    chol = jnp.linalg.cholesky(covariances)
    eye = jnp.broadcast_to(jnp.eye(covariances.shape[-1], dtype=covariances.dtype), covariances.shape)
    inv_chol = solve_triangular(chol, eye, lower=True)
    half_log_det = jnp.sum(jnp.log(jnp.diagonal(chol, axis1=-2, axis2=-1)), axis=-1)
    return inv_chol, half_log_det


def component_log_densities(gmm: GMM, x: Array) -> Array:
    """Weighted log-densities of every sample under every component.

    .. math:: \\ell_{nk} = \\log w_k + \\log \\mathcal{N}(x_n \\mid \\mu_k, \\Sigma_k)

    Computed through the Cholesky factor :math:`\\Sigma_k = L_k L_k^T`:
    :math:`\\log\\mathcal{N} = -\\tfrac12 \\|L_k^{-1}(x-\\mu_k)\\|^2 - \\sum_i \\log L_{k,ii} - \\tfrac D2 \\log 2\\pi`.

    Args:
        gmm: mixture with K components in D dimensions.
        x: (N, D) samples.

    Returns:
        (N, K) log-densities.
    """
    inv_chol, half_log_det = _cholesky_factors(gmm.covariances)
    diff = x[:, None, :] - gmm.means[None, :, :]  # (N, K, D)
    z = jnp.einsum("nkd,ked->nke", diff, inv_chol)  # L_k^{-1} (x - mu_k)
    maha = jnp.sum(z * z, axis=-1)
    dim = x.shape[-1]
    return jnp.log(gmm.weights)[None, :] - half_log_det[None, :] - 0.5 * (maha + dim * math.log(2 * math.pi))


def log_likelihood(gmm: GMM, x: Array) -> Array:
    """Log-density of each sample under the mixture, by log-sum-exp over components.

    Args:
        gmm: mixture with K components in D dimensions.
        x: (N, D) samples.

    Returns:
        (N,) :math:`\\log p(x_n)`.
    """
    return logsumexp(component_log_densities(gmm, x), axis=-1)


def moments_from_responsibilities(x: Array, resp: Array, reg, weights: Array | None = None,
                                  active: Array | None = None) -> GMM:
    """M-step: mixture parameters from (soft) assignments, as scikit-learn computes them.

    .. math::
        n_k = \\sum_n v_n r_{nk} + 10\\epsilon,\\quad w_k = n_k / \\sum_j n_j,\\quad
        \\mu_k = \\frac{1}{n_k}\\sum_n v_n r_{nk} x_n,\\quad
        \\Sigma_k = \\frac{1}{n_k}\\sum_n v_n r_{nk}(x_n-\\mu_k)(x_n-\\mu_k)^T + \\mathrm{reg}\\, I

    with per-sample weights :math:`v_n` (all one by default). An integer weight equals repeating the
    sample that many times; a sample of weight 0 has no influence at all (its responsibilities, even
    NaN ones, are masked out).

    Args:
        x: (N, D) samples.
        resp: (N, K) non-negative responsibilities (rows summing to one, or one-hot labels).
        reg: () non-negative regulariser added to every covariance diagonal.
        weights: optional (N,) non-negative per-sample weights :math:`v_n`; ``None`` means all one.
        active: optional (K,) bool: components outside it get weight exactly 0 (mean 0, covariance
            ``reg * I``), so that EM keeps them switched off (:func:`em_step` reads ``weights > 0``).
            A mixture with ``K_max`` slots of which ``k`` are active fits exactly as a K = k mixture, and
            one compiled program serves every k (:func:`init_kbins_active`).

    Returns:
        The mixture; finite even for a component with no mass (mean 0, covariance ``reg * I``).
    """
    if weights is not None:  # a weight-0 row may hold anything (even NaN): keep it out of every sum
        keep = weights > 0
        resp = jnp.where(keep[:, None], resp * weights[:, None].astype(resp.dtype), 0.0)
        x = jnp.where(keep[:, None], x, 0.0)
    nk = jnp.sum(resp, axis=0) + 10 * jnp.finfo(resp.dtype).eps
    means = (resp.T @ x) / nk[:, None]
    diff = x[None, :, :] - means[:, None, :]  # (K, N, D)
    if weights is not None:
        diff = jnp.where(keep[None, :, None], diff, 0.0)
    weighted = diff * resp.T[:, :, None]
    cov = jnp.einsum("knd,kne->kde", weighted, diff) / nk[:, None, None]
    cov = cov + reg * jnp.eye(x.shape[-1], dtype=x.dtype)[None]
    if active is not None:  # switched-off slots: weight exactly 0, finite moments
        nk = jnp.where(active, nk, 0.0)
        means = jnp.where(active[:, None], means, 0.0)
        cov = jnp.where(active[:, None, None], cov, reg * jnp.eye(x.shape[-1], dtype=x.dtype)[None])
    return GMM(weights=nk / jnp.sum(nk), means=means, covariances=cov)


def weighted_mean_log_likelihood(log_p: Array, weights: Array | None = None) -> Array:
    """() :math:`\\sum_n v_n \\log p_n / \\sum_n v_n` (the plain mean when ``weights`` is ``None``);
    weight-0 samples are masked out, so their ``log_p`` may be -inf or NaN."""
    if weights is None:
        return jnp.mean(log_p)
    w = weights.astype(log_p.dtype)
    return jnp.sum(jnp.where(w > 0, w * log_p, 0.0)) / jnp.sum(w)


def em_step(gmm: GMM, x: Array, reg, weights: Array | None = None) -> tuple[GMM, Array]:
    """One EM iteration (E-step then M-step).

    Args:
        gmm: current mixture (K components, D dimensions).
        x: (N, D) samples.
        reg: () regulariser added to the covariance diagonals in the M-step.
        weights: optional (N,) non-negative per-sample weights (see
            :func:`moments_from_responsibilities`); ``None`` means all one.

    Returns:
        ``(new_gmm, mean_log_likelihood)`` where the log-likelihood, (), is the (weighted) mean over
        samples under the *old* ``gmm`` (the scikit-learn convention).
    """
    log_dens = component_log_densities(gmm, x)
    log_norm = logsumexp(log_dens, axis=-1, keepdims=True)
    resp = jnp.exp(log_dens - log_norm)
    # a component of weight exactly 0 (a switched-off slot, see init_kbins_active) stays off; the M-step
    # never gives an active one weight 0 (its mass has a 10-eps floor), so ordinary fits are unchanged
    active = gmm.weights > 0
    new = moments_from_responsibilities(x, resp, reg, weights, active=active)
    return new, weighted_mean_log_likelihood(log_norm[:, 0], weights)


class _EMState(NamedTuple):
    gmm: GMM
    log_likelihood: Array
    num_iter: Array
    converged: Array
    singular: Array


def _is_regular(gmm: GMM) -> Array:
    """() bool: every parameter finite and every covariance positive-definite (finite Cholesky)."""
    inv_chol, half_log_det = _cholesky_factors(gmm.covariances)
    finite = [jnp.all(jnp.isfinite(a)) for a in (gmm.weights, gmm.means, inv_chol, half_log_det)]
    return finite[0] & finite[1] & finite[2] & finite[3]


def fit_gmm(x: Array, init: GMM, config: EMConfig = EMConfig(), reg=1e-6,
            weights: Array | None = None) -> tuple[GMM, EMInfo]:
    """Fit a mixture by EM from the given initial parameters (a ``lax.while_loop``).

    Stops after ``config.max_iter`` iterations or when the mean log-likelihood changes by less
    than ``config.tol``. Pure: jit with ``jax.jit(fit_gmm, static_argnames="config")``; ``vmap``
    over leading axes of ``x`` and/or ``init`` (and ``reg``) fits several problems at once.

    Args:
        x: (N, D) samples.
        init: initial mixture (K components), e.g. from :func:`init_kbins`.
        config: static iteration settings.
        reg: () covariance regulariser (traced, may be vmapped).
        weights: optional (N,) non-negative per-sample weights (traced; ``None``: all one). Weight 2
            is the sample twice, weight 0 removes it entirely, so data padded with weight-0 rows to
            a fixed N fit exactly as the unpadded data, with one compile for every padded size. The
            log-likelihood is then :math:`\\sum_n v_n \\log p(x_n) / \\sum_n v_n` and ``num_empty``
            counts against the total weight :math:`\\sum_n v_n` instead of N.

    Returns:
        ``(gmm, info)``: the fitted mixture and an :class:`EMInfo`. When a covariance becomes
        singular (``info.singular``) the loop stops and keeps the last regular mixture, so the
        result is never silently NaN.
    """
    dtype = init.means.dtype
    reg = jnp.asarray(reg, dtype)

    def cond(state: _EMState):
        return (state.num_iter < config.max_iter) & ~state.converged & ~state.singular

    def body(state: _EMState):
        new_gmm, ll = em_step(state.gmm, x, reg, weights)
        bad = ~jnp.isfinite(ll) | ~_is_regular(new_gmm)
        # below tol, or below what the working precision can resolve of the likelihood (float32: a
        # mean log-likelihood of order 10 is resolved to ~1e-6, so a tol of 1e-6 would never be met)
        floor = RESOLUTION_ULPS * jnp.finfo(dtype).eps * jnp.abs(ll) if config.tol > 0 else 0.0
        converged = ~bad & (jnp.abs(ll - state.log_likelihood) < jnp.maximum(config.tol, floor))
        keep = lambda new, old: jnp.where(bad, old, new)  # noqa: E731
        gmm = jax.tree.map(keep, new_gmm, state.gmm)
        # the likelihood of state.gmm is still valid when only the M-step output is singular
        ll_out = jnp.where(bad & ~jnp.isfinite(ll), state.log_likelihood, ll)
        return _EMState(gmm, ll_out, state.num_iter + jnp.where(bad, 0, 1).astype(jnp.int32), converged, bad)

    init_singular = ~_is_regular(init)
    init_state = _EMState(init, jnp.asarray(-jnp.inf, dtype), jnp.asarray(0, jnp.int32), jnp.asarray(False),
                          init_singular)
    final = lax.while_loop(cond, body, init_state)
    ll = jnp.where(jnp.isfinite(final.log_likelihood), final.log_likelihood, jnp.nan)
    mass = x.shape[0] if weights is None else jnp.sum(weights.astype(dtype))
    num_empty = jnp.sum((final.gmm.weights > 0) & (final.gmm.weights * mass < EMPTY_MASS)).astype(jnp.int32)
    return final.gmm, EMInfo(ll, final.num_iter, final.converged, final.singular, num_empty)


def warn_if_degenerate(info: EMInfo, config: EMConfig = EMConfig(), what: str = "GMM", stacklevel: int = 2) -> None:
    """Eagerly turn an (unbatched, concrete) :class:`EMInfo` into :class:`ConvergenceWarning` warnings.

    Warns when EM ended on a singular covariance, ended unconverged after ``config.max_iter``
    iterations, or left components (nearly) empty (then :class:`~jaxhybrid.errors.EmptyComponentWarning`,
    a ConvergenceWarning and a ModelWarning). ``what`` names the fit in the messages.
    """
    if bool(info.singular):
        warnings.warn(f"{what}: EM stopped after {int(info.num_iter)} iterations because a component covariance became "
                      "singular (returned the last regular mixture); increase reg or use fewer components",
                      ConvergenceWarning, stacklevel=stacklevel)
    elif not bool(info.converged):
        warnings.warn(f"{what}: EM did not converge in max_iter={config.max_iter} iterations (tol={config.tol:g}); "
                      "increase max_iter, loosen tol or check the data", ConvergenceWarning, stacklevel=stacklevel)
    if int(info.num_empty) > 0:
        warnings.warn(f"{what}: {int(info.num_empty)} component(s) ended with weight ~0 (less than {EMPTY_MASS:g} "
                      "sample's worth); fewer components would do, or the data are duplicated",
                      EmptyComponentWarning, stacklevel=stacklevel)


def _check_counts(n: int, num_components: int) -> None:
    """Static checks of an initialisation (shapes are static, so these also run under jit)."""
    if n < 2:
        raise InvalidInputError("x", f"has {n} sample(s); a Gaussian mixture needs at least 2")
    if num_components > n:
        raise InvalidInputError("num_components", f"is {num_components}, more than the {n} samples of x")


def init_kbins(x: Array, num_components: int, reg=1e-6, weights: Array | None = None) -> GMM:
    """Deterministic k-bins initialisation along the first column (the phase / time).

    The samples are sorted by ``x[:, 0]`` and split into ``num_components`` consecutive bins of
    equal size (sizes differ by at most one, as ``np.array_split``); each bin's sample moments give
    one component (weight = bin fraction, covariance + ``reg * I``).

    With per-sample ``weights`` the bins hold equal *mass* instead: sample n covers the interval
    :math:`[c_n, c_n + v_n)` of the sorted cumulative mass :math:`W = \\sum_n v_n`, bin k covers
    :math:`[kq + \\min(k, r), (k+1)q + \\min(k+1, r))` with :math:`q = \\lfloor W/K \\rfloor`,
    :math:`r = W - Kq` (``np.array_split`` for an integer W), and a sample joins each bin with the
    mass they share. So integer weights equal repeated samples, weight-0 samples are ignored, and
    0/1 weights give the unweighted bins of the weight-1 samples (W must be at least K then).

    Args:
        x: (N, D) samples.
        num_components: static K <= N.
        reg: () covariance regulariser.
        weights: optional (N,) non-negative per-sample weights (traced); ``None`` means all one.

    Returns:
        The initial mixture.
    """
    n = x.shape[0]
    num_components = integer("num_components", num_components, minimum=1)
    _check_counts(n, num_components)
    order = jnp.argsort(x[:, 0], stable=True)
    if weights is not None:
        return _init_kbins_weighted(x, num_components, reg, weights, order)
    # np.array_split: the first (n % K) bins get one sample more.
    sizes = np.full(num_components, n // num_components)
    sizes[: n % num_components] += 1
    labels_sorted = np.repeat(np.arange(num_components), sizes)
    labels = jnp.zeros(n, jnp.int32).at[order].set(jnp.asarray(labels_sorted, jnp.int32))
    resp = jax.nn.one_hot(labels, num_components, dtype=x.dtype)
    return moments_from_responsibilities(x, resp, jnp.asarray(reg, x.dtype))


def _init_kbins_weighted(x: Array, num_components: int, reg, weights: Array, order: Array) -> GMM:
    """Equal-mass k-bins (see :func:`init_kbins`): (N, K) shared masses -> moments."""
    w = jnp.where(weights > 0, weights.astype(x.dtype), 0.0)
    w_sorted = w[order]
    start_sorted = jnp.cumsum(w_sorted) - w_sorted  # c_n in sorted order
    start = jnp.zeros_like(w).at[order].set(start_sorted)
    total = jnp.sum(w)
    q = jnp.floor(total / num_components)
    r = total - num_components * q
    k = jnp.arange(num_components + 1, dtype=x.dtype)
    edges = k * q + jnp.minimum(k, r)  # (K + 1,), edges[K] = total
    lo = jnp.maximum(start[:, None], edges[None, :-1])
    hi = jnp.minimum((start + w)[:, None], edges[None, 1:])
    mass = jnp.maximum(hi - lo, 0.0)  # (N, K) mass sample n shares with bin k
    return moments_from_responsibilities(x, mass, jnp.asarray(reg, x.dtype), (w > 0).astype(x.dtype))


def init_kbins_active(x: Array, max_components: int, num_active, reg=1e-6, weights: Array | None = None) -> GMM:
    """:func:`init_kbins` with ``num_active`` (traced, 1 <= k <= ``max_components``) of ``max_components``
    slots: the first k slots are the k equal-mass bins of :func:`init_kbins`, the rest are switched off
    (weight exactly 0). EM from it (:func:`fit_gmm`) fits a k-component mixture in ``max_components``
    slots, equal to the K = k fit to float round-off, so one compiled fit serves every k (and ``vmap``
    over k fits several numbers of components in one call).

    Args:
        x: (N, D) samples.
        max_components: static number of slots.
        num_active: () integer k (traced).
        reg: () covariance regulariser.
        weights: optional (N,) non-negative per-sample weights; ``None`` means all one.
    """
    n = x.shape[0]
    max_components = integer("max_components", max_components, minimum=1)
    _check_counts(n, max_components)
    order = jnp.argsort(x[:, 0], stable=True)
    w = jnp.ones((n,), x.dtype) if weights is None else jnp.where(weights > 0, weights.astype(x.dtype), 0.0)
    k_act = jnp.clip(jnp.asarray(num_active, x.dtype), 1, max_components)
    w_sorted = w[order]
    start_sorted = jnp.cumsum(w_sorted) - w_sorted
    start = jnp.zeros_like(w).at[order].set(start_sorted)
    total = jnp.sum(w)
    q = jnp.floor(total / k_act)
    r = total - k_act * q
    k = jnp.arange(max_components + 1, dtype=x.dtype)
    edges = jnp.where(k <= k_act, k * q + jnp.minimum(k, r), total)
    lo = jnp.maximum(start[:, None], edges[None, :-1])
    hi = jnp.minimum((start + w)[:, None], edges[None, 1:])
    mass = jnp.maximum(hi - lo, 0.0)
    active = jnp.arange(max_components) < k_act
    return moments_from_responsibilities(x, mass, jnp.asarray(reg, x.dtype), (w > 0).astype(x.dtype), active=active)


def _sq_dists(x: Array, centers: Array) -> Array:
    """(N, K) squared Euclidean distances."""
    return jnp.sum(jnp.square(x[:, None, :] - centers[None, :, :]), axis=-1)


def init_kmeans_pp(key: Array, x: Array, num_components: int, reg=1e-6, num_kmeans_iter: int = 10) -> GMM:
    """k-means++ seeding, a few Lloyd iterations, then the moments of each cluster.

    Seeding: the first centre is a uniformly drawn sample, each further one a sample drawn with
    probability proportional to its squared distance to the nearest centre so far. A cluster that
    becomes empty during the Lloyd iterations keeps its previous centre.

    Args:
        key: PRNG key.
        x: (N, D) samples.
        num_components: static K <= N.
        reg: () covariance regulariser.
        num_kmeans_iter: static number of Lloyd iterations.

    Returns:
        The initial mixture.
    """
    n = x.shape[0]
    num_components = integer("num_components", num_components, minimum=1)
    _check_counts(n, num_components)
    keys = jax.random.split(key, num_components)
    first = x[jax.random.randint(keys[0], (), 0, n)]
    centers = jnp.zeros((num_components, x.shape[1]), x.dtype).at[0].set(first)
    min_d2 = jnp.sum(jnp.square(x - first[None, :]), axis=-1)
    tiny = jnp.finfo(x.dtype).tiny

    def seed(k, carry):
        centers, min_d2 = carry
        logits = jnp.where(jnp.sum(min_d2) > 0, jnp.log(min_d2 + tiny), 0.0)
        c = x[jax.random.categorical(keys[k], logits)]
        return centers.at[k].set(c), jnp.minimum(min_d2, jnp.sum(jnp.square(x - c[None, :]), axis=-1))

    centers, _ = lax.fori_loop(1, num_components, seed, (centers, min_d2))

    def lloyd(_, centers):
        onehot = jax.nn.one_hot(jnp.argmin(_sq_dists(x, centers), axis=-1), num_components, dtype=x.dtype)
        counts = jnp.sum(onehot, axis=0)
        new = (onehot.T @ x) / jnp.maximum(counts, 1.0)[:, None]
        return jnp.where((counts > 0)[:, None], new, centers)

    centers = lax.fori_loop(0, num_kmeans_iter, lloyd, centers)
    labels = jnp.argmin(_sq_dists(x, centers), axis=-1)
    resp = jax.nn.one_hot(labels, num_components, dtype=x.dtype)
    return moments_from_responsibilities(x, resp, jnp.asarray(reg, x.dtype))


_fit_jit = jax.jit(fit_gmm, static_argnames="config")
_init_jit = {
    "kbins": jax.jit(init_kbins, static_argnames="num_components"),
    "kmeans++": jax.jit(init_kmeans_pp, static_argnames=("num_components", "num_kmeans_iter")),
}


def fit_gmm_checked(x, num_components, *, init="kbins", key=None, config: EMConfig = EMConfig(), reg=1e-6) -> tuple[GMM, EMInfo]:
    """Validate the inputs eagerly, then initialise and fit with the jitted :func:`fit_gmm`.

    Args:
        x: (N, D) finite samples, N >= ``num_components``.
        num_components: K >= 1.
        init: ``"kbins"`` (deterministic, along ``x[:, 0]``), ``"kmeans++"`` (needs ``key``), or a
            :class:`GMM` with K components in D dimensions.
        key: PRNG key for ``"kmeans++"``.
        config: :class:`EMConfig`.
        reg: covariance regulariser > 0.

    Returns:
        ``(gmm, info)`` as :func:`fit_gmm`.

    Raises:
        InvalidInputError: naming the offending field (an initial mixture's bad component by index).

    Warns:
        ConvergenceWarning: EM ended unconverged, on a singular covariance, or with (nearly) empty
            components (see :func:`warn_if_degenerate`).
    """
    xa = as_finite_array("x", x, ndim=2)
    num_components = integer("num_components", num_components, minimum=1)
    n, d = xa.shape
    if n < 2:
        raise InvalidInputError("x", f"has {n} sample(s); a Gaussian mixture needs at least 2")
    if n < num_components:
        raise InvalidInputError("x", f"has {n} samples, fewer than num_components={num_components}")
    if d < 1:
        raise InvalidInputError("x", "has no columns")
    reg = float(positive("reg", reg))
    if not isinstance(config, EMConfig):
        raise InvalidInputError("config", f"must be an EMConfig, got {type(config).__name__}")
    xj = jnp.asarray(xa, dtype=jnp.result_type(float))
    if isinstance(init, GMM):
        gmm0 = GMM(*(jnp.asarray(a, xj.dtype) for a in check_gmm(init, num_components, d, "init")))
    elif init == "kbins":
        gmm0 = _init_jit["kbins"](xj, num_components=num_components, reg=reg)
    elif init == "kmeans++":
        if key is None:
            raise InvalidInputError("key", 'a PRNG key is required for init="kmeans++"')
        gmm0 = _init_jit["kmeans++"](key, xj, num_components=num_components, reg=reg)
    else:
        raise InvalidInputError("init", f'must be "kbins", "kmeans++" or a GMM, got {init!r}')
    gmm, info = _fit_jit(xj, gmm0, config=config, reg=reg)
    warn_if_degenerate(info, config, "fit_gmm_checked", stacklevel=3)
    return gmm, info


def check_gmm(gmm: GMM, num_components: int, dim: int, field: str = "gmm") -> GMM:
    """Eagerly validate a mixture of K components in D dimensions; errors name the component.

    Returns:
        The mixture as NumPy arrays.

    Raises:
        InvalidInputError: e.g. ``init.covariances[2]: not positive-definite``.
    """
    w = as_finite_array(f"{field}.weights", gmm.weights, shape=(num_components,))
    means = as_finite_array(f"{field}.means", gmm.means, shape=(num_components, dim))
    cov = as_finite_array(f"{field}.covariances", gmm.covariances, shape=(num_components, dim, dim))
    for k in range(num_components):
        if w[k] <= 0:
            raise InvalidInputError(f"{field}.weights[{k}]", f"must be positive, got {w[k]:g} (component {k})")
    if not np.isclose(w.sum(), 1.0, atol=1e-5):
        raise InvalidInputError(f"{field}.weights", f"must sum to one, got {w.sum():g}")
    for k in range(num_components):
        c = cov[k]
        if not np.allclose(c, c.T, atol=1e-6 * max(1.0, np.abs(c).max())):
            raise InvalidInputError(f"{field}.covariances[{k}]", f"must be symmetric (component {k})")
        low = float(np.linalg.eigvalsh(c)[0])
        if low <= 0:
            raise InvalidInputError(f"{field}.covariances[{k}]",
                                    f"must be positive-definite (component {k}; smallest eigenvalue {low:.3g})")
    return GMM(w, means, cov)
