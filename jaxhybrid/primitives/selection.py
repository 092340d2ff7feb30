"""Choosing a probabilistic DMP's number of Gaussians and its regulariser from the demonstrations.

The candidates (K, reg) are scored by **held-out-demonstration predictive likelihood**: the
training demos are split into F folds by demonstration (never by sample: samples of one demo are
strongly correlated in time, which is also why BIC, counting every sample as independent, picks the
largest K it is offered); for each fold and candidate the forcing GMM is fitted on the other folds'
demos and scored by the mean log-density of the held-out demos' forcing under the GMR prediction
the method uses, :math:`\\log \\mathcal{N}(f_n \\mid \\hat f(s_n), \\hat\\Sigma^f(s_n))`.

The choice follows the one-standard-error rule (Hastie, Tibshirani and Friedman, *The Elements of
Statistical Learning*, 7.10): among the candidates whose mean score is within one standard error (of
the paired per-fold differences) of the best, the simplest is kept: fewest Gaussians, then the
largest regulariser. Every candidate and fold is one batched call of one compiled program: the
candidates share ``max_components`` slots, of which K are active
(:func:`jaxhybrid.primitives.gmm.init_kbins_active`), so a new demo set or another K costs no compile.

Examples:
    >>> import jax.numpy as jnp
    >>> from jaxhybrid.primitives.dmp import make_dmp_params
    >>> t = jnp.linspace(0.0, 1.0, 60)
    >>> demos = jnp.stack([jnp.stack([t**2 * a, jnp.sin(3 * t) * a], -1) for a in (0.8, 0.9, 1.0, 1.1, 1.2)])
    >>> out = select_components(make_dmp_params(2, tau=1.0, dt=t[1] - t[0]), demos, jnp.ones(5),
    ...                         ComponentSelection(max_components=3, regs=(1e-4, 1e-2)))
    >>> out.scores.shape, int(out.num_components) in (1, 2, 3)
    ((6,), True)
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxhybrid._validate import integer
from jaxhybrid.errors import InvalidInputError
from jaxhybrid.primitives.dmp import DMPParams
from jaxhybrid.primitives.gmm import EMConfig
from jaxhybrid.primitives.gmr import gmr
from jaxhybrid.primitives.pdmp import fit_forcing_gmm, forcing_dataset

Array = jax.Array

SELECTION_RULES = ("one_se", "best")


@dataclass(frozen=True)
class ComponentSelection:
    """Static settings of the (K, reg) choice (hashable).

    Attributes:
        max_components: candidates K = 1 .. max_components (also the number of GMM slots of a model
            fitted with the choice).
        regs: candidate covariance regularisers, relative to each dimension's variance (see
            :func:`jaxhybrid.primitives.pdmp.fit_prob_dmp`).
        max_folds: at most this many held-out folds (by demonstration); fewer demos give one fold each.
        rows_per_demo: the forcing rows of every demo are subsampled in time to about this many for the
            scoring fits (their forcing terms are computed at full resolution first); the final fit
            uses every row.
        rule: ``"one_se"`` (the simplest candidate within one standard error of the best) or ``"best"``.
        fallback_components, fallback_reg: used when fewer than two demos carry weight (nothing can be
            held out).
        k_offset: the chosen K shifted by this (clipped to 1 .. max_components), for sensitivity
            studies (``selection.k_offset=1``: one Gaussian more than chosen); 0 by default.
    """

    max_components: int = 6
    regs: tuple = (1e-4, 1e-3, 1e-2)
    max_folds: int = 5
    rows_per_demo: int = 50
    rule: str = "one_se"
    fallback_components: int = 4
    fallback_reg: float = 1e-4
    k_offset: int = 0

    def __post_init__(self):
        if isinstance(self.k_offset, bool) or not isinstance(self.k_offset, (int, np.integer)):
            raise InvalidInputError("selection.k_offset", f"must be an integer, got {self.k_offset!r}")
        object.__setattr__(self, "k_offset", int(self.k_offset))
        object.__setattr__(self, "max_components", integer("selection.max_components", self.max_components, minimum=1))
        object.__setattr__(self, "max_folds", integer("selection.max_folds", self.max_folds, minimum=2))
        object.__setattr__(self, "rows_per_demo", integer("selection.rows_per_demo", self.rows_per_demo, minimum=2))
        regs = self.regs
        if isinstance(regs, (int, float)) and not isinstance(regs, bool):
            regs = (regs,)
        try:
            regs = tuple(float(r) for r in regs)
        except (TypeError, ValueError):
            raise InvalidInputError("selection.regs", f"must be a list of numbers > 0, got {self.regs!r}") from None
        if not regs or not all(math.isfinite(r) and r > 0 for r in regs):
            raise InvalidInputError("selection.regs", f"must be a non-empty list of finite numbers > 0, got {self.regs!r}")
        object.__setattr__(self, "regs", regs)
        if self.rule not in SELECTION_RULES:
            raise InvalidInputError("selection.rule", f"must be one of {SELECTION_RULES}, got {self.rule!r}")
        fb = integer("selection.fallback_components", self.fallback_components, minimum=1)
        object.__setattr__(self, "fallback_components", min(fb, self.max_components))
        if not (math.isfinite(float(self.fallback_reg)) and float(self.fallback_reg) > 0):
            raise InvalidInputError("selection.fallback_reg", f"must be a finite number > 0, got {self.fallback_reg!r}")
        object.__setattr__(self, "fallback_reg", float(self.fallback_reg))

    def candidates(self) -> tuple[np.ndarray, np.ndarray]:
        """(C,) K and (C,) reg of every candidate, simplest first (K ascending, then reg descending)."""
        ks = np.repeat(np.arange(1, self.max_components + 1), len(self.regs))
        regs = np.tile(np.sort(np.asarray(self.regs))[::-1], self.max_components)
        return ks, regs


class SelectionResult(NamedTuple):
    """The chosen (K, reg) and every candidate's score.

    Attributes:
        num_components: () int32 chosen K.
        reg: () chosen regulariser.
        scores: (C,) mean held-out log-density per row of each candidate (order of
            :meth:`ComponentSelection.candidates`).
        stderr: (C,) standard error of each candidate's per-fold difference to the best.
        num_folds: () int32 folds that held out at least one demo (0: the fallback was used).
    """

    num_components: Array
    reg: Array
    scores: Array
    stderr: Array
    num_folds: Array


def _gauss_logpdf(x: Array, mean: Array, cov: Array) -> Array:
    chol = jnp.linalg.cholesky(cov)
    z = jax.scipy.linalg.solve_triangular(chol, (x - mean)[..., None], lower=True)[..., 0]
    half_log_det = jnp.sum(jnp.log(jnp.diagonal(chol, axis1=-2, axis2=-1)), axis=-1)
    return -0.5 * jnp.sum(z * z, axis=-1) - half_log_det - 0.5 * x.shape[-1] * math.log(2 * math.pi)


def select_components(params: DMPParams, positions: Array, demo_weights: Array | None,
                      selection: ComponentSelection = ComponentSelection(),
                      em_config: EMConfig = EMConfig()) -> SelectionResult:
    """Choose (K, reg) for the probabilistic DMP of ``positions`` (M, N, D) (module docstring).

    Pure and jittable (``selection`` and ``em_config`` static) and ``vmap``-able over demo sets (e.g.
    the folds of a leave-one-out evaluation); ``demo_weights`` (M,) > 0 marks the demos used (padded
    weight-0 copies and a held-out demo are ignored); ``None`` means all.
    """
    m, n = positions.shape[:2]
    data = forcing_dataset(params, positions).reshape(m, n, -1)
    stride = max(1, -(-n // selection.rows_per_demo))
    data = data[:, ::stride]
    rows = data.shape[1]
    dtype = data.dtype
    w = jnp.ones((m,), dtype) if demo_weights is None else jnp.where(jnp.asarray(demo_weights) > 0,
                                                                     jnp.asarray(demo_weights, dtype), 0.0)
    used = w > 0
    num_used = jnp.sum(used.astype(jnp.int32))
    num_folds = min(selection.max_folds, m)
    rank = jnp.cumsum(used.astype(jnp.int32)) - 1
    fold_of = jnp.where(used, rank % jnp.maximum(jnp.minimum(num_used, num_folds), 1), -1)  # (M,)
    ks, regs = selection.candidates()
    flat = data.reshape(m * rows, -1)

    def one(k, reg, f):
        held = fold_of == f
        train_w = jnp.where(held, 0.0, w)
        gmm, _ = fit_forcing_gmm(flat, jnp.repeat(train_w, rows), selection.max_components, em_config,
                                 jnp.asarray(reg, dtype), num_active=k)
        mean, cov = gmr(gmm, flat[:, :1], (0,))
        logp = _gauss_logpdf(flat[:, 1:], mean, cov).reshape(m, rows)
        mask = jnp.repeat(held[:, None], rows, axis=1)
        count = jnp.sum(mask)
        score = jnp.sum(jnp.where(mask, logp, 0.0)) / jnp.maximum(count, 1)
        valid = (count > 0) & (jnp.sum(train_w) > 0)
        return jnp.where(valid, score, 0.0), valid

    folds = jnp.arange(num_folds)
    # candidates one after another (lax.map), the folds of one candidate batched: a batched EM runs until
    # its slowest lane converges, and lanes of one candidate converge alike (measured on the Sawyer demos:
    # 35 iterations median, 178 max over all 90 fits of the 18 candidates x 5 folds)
    per, valid = jax.lax.map(lambda kr: jax.vmap(lambda f: one(kr[0], kr[1], f))(folds),
                             (jnp.asarray(ks), jnp.asarray(regs, dtype)))
    valid_f = valid[0]  # (F,) the same for every candidate
    nf = jnp.sum(valid_f.astype(jnp.int32))
    per = jnp.where(jnp.isfinite(per), per, -jnp.inf)  # a candidate that failed on a fold never wins
    scores = jnp.sum(jnp.where(valid_f[None], per, 0.0), axis=1) / jnp.maximum(nf, 1)
    best = jnp.argmax(scores)
    diff = jnp.where(valid_f[None], per - per[best][None], 0.0)
    diff = jnp.where(jnp.isfinite(diff), diff, 0.0)
    mean_diff = jnp.sum(diff, axis=1) / jnp.maximum(nf, 1)
    var = jnp.sum(jnp.where(valid_f[None], jnp.square(diff - mean_diff[:, None]), 0.0), axis=1) / jnp.maximum(nf - 1, 1)
    stderr = jnp.sqrt(var / jnp.maximum(nf, 1))
    stderr = jnp.where(jnp.isfinite(scores), stderr, jnp.inf)
    if selection.rule == "one_se":
        ok = jnp.isfinite(scores) & (scores >= scores[best] - stderr)
        choice = jnp.argmax(ok)  # candidates are ordered simplest first
    else:
        choice = best
    enough = (nf >= 1) & (num_used >= 2) & jnp.isfinite(scores[best])
    k_out = jnp.where(enough, jnp.asarray(ks)[choice], selection.fallback_components).astype(jnp.int32)
    k_out = jnp.clip(k_out + selection.k_offset, 1, selection.max_components).astype(jnp.int32)
    reg_out = jnp.where(enough, jnp.asarray(regs, dtype)[choice], jnp.asarray(selection.fallback_reg, dtype))
    return SelectionResult(k_out, reg_out, scores, stderr, jnp.where(enough, nf, 0).astype(jnp.int32))


def describe(result: SelectionResult, selection: ComponentSelection, what: str = "") -> str:
    """One log line naming the choice (eager)."""
    k, reg, nf = int(result.num_components), float(result.reg), int(result.num_folds)
    head = f"{what}: " if what else ""
    if nf == 0:
        return (f"{head}GMM states {k}, reg {reg:g} (the fallback: fewer than two demonstrations to hold out)")
    ks, regs = selection.candidates()
    best = int(np.nanargmax(np.asarray(result.scores)))
    return (f"{head}GMM states {k}, reg {reg:g} chosen by held-out-demo likelihood ({nf} folds, rule "
            f"{selection.rule}; best K={int(ks[best])}, reg {regs[best]:g})")
