"""Reward-weighted policy search over the null-space parameters (paper eq. 15, Algorithm 1).

Every update draws ``H`` perturbations ``eps_h ~ N(0, Sigma_eps)``, evaluates all ``H`` rollouts in
one vmapped call of the batched cost, and moves

.. math:: \\theta \\leftarrow \\theta + \\frac{\\sum_h \\epsilon_h e^{-c J(\\theta+\\epsilon_h)}}
          {\\sum_h e^{-c J(\\theta+\\epsilon_h)}}.

The whole run of updates is one ``lax.scan``, so one outer ``jit`` compiles a run. Two weightings:

* ``"paper"`` (the reproduction default): ``exp(-c (J_h - min J))`` -- exactly eq. 15 (subtracting
  the minimum cancels in the ratio) computed without overflow;
* ``"pibb"``: PI^BB's ``exp(-h (J_h - min J) / (max J - min J))``, invariant to the scale of ``J``.

The paper uses raw costs with ``c = 3``, so the default keeps that; PI^BB's normalisation is the
better choice when ``J``'s scale is unknown (it never collapses onto a single rollout).

Non-finite costs: a rollout whose cost is NaN or inf gets weight 0. An update in which *every*
rollout is non-finite keeps theta unchanged (it never becomes NaN) and is flagged in the trace
(:attr:`SearchTrace.all_nonfinite`; :attr:`SearchTrace.num_nonfinite` counts the non-finite
rollouts of every update). Under ``jit`` these flags are the report; an *eager* call of
:func:`run_search` (outside any ``jit``/``vmap``), and :func:`run_search_checked`, raise
:class:`~jaxhybrid.errors.NonFiniteError` when more than ``config.max_nonfinite_updates`` updates
had no finite rollout.

The parts of J: ``batch_cost_fn`` may return a :class:`~jaxhybrid.methods.costs.CostParts` of (B,) arrays
(e.g. :func:`jaxhybrid.methods.hybrid.batch_cost_parts`) instead of the totals (B,); the search weighs the
rollouts by ``total`` as before and the trace also keeps the parts of the mean theta per update
(:attr:`SearchTrace.parts`: J_e, J_l, J_s, unweighted; ``None`` for a cost that returns totals only).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxhybrid.methods.costs import CostParts
from jaxhybrid._validate import as_finite_array, check_shape, integer, is_tracer, scalar
from jaxhybrid.errors import InvalidInputError, NonFiniteError

WEIGHTINGS = ("paper", "pibb")


@dataclass(frozen=True)
class SearchConfig:
    """Static settings of the policy search.

    ``num_rollouts`` (H) is not given in the paper; 32 is our default: about 3 samples per
    null-space parameter for the 10-DoF COMAN chain, enough for a low-variance weighted mean, and a
    population that still fills a CPU core's vector lanes without slowing a 250-update run.

    Attributes:
        num_rollouts: H >= 1, rollouts per update (an integer; ``2.5`` is refused).
        num_updates: U >= 1, updates per run.
        weighting: ``"paper"`` or ``"pibb"`` (see the module docstring).
        max_nonfinite_updates: how many updates without a single finite rollout an eager run
            tolerates before raising :class:`~jaxhybrid.errors.NonFiniteError` (default 0: any such
            update means the cost is broken for the whole population). Jitted runs only flag them.
    """

    num_rollouts: int = 32
    num_updates: int = 250
    weighting: str = "paper"
    max_nonfinite_updates: int = 0

    def __post_init__(self):
        for name, minimum in (("num_rollouts", 1), ("num_updates", 1), ("max_nonfinite_updates", 0)):
            object.__setattr__(self, name, integer(name, getattr(self, name), minimum=minimum))
        if not isinstance(self.weighting, str) or self.weighting not in WEIGHTINGS:
            raise InvalidInputError("weighting", f"must be one of {WEIGHTINGS}, got {self.weighting!r}")


class SearchParams(NamedTuple):
    """Traced hyper-parameters (a sweep over them can be one vmap)."""

    c: jax.Array  # () temperature of eq. 15 (or PI^BB's h)
    noise_chol: jax.Array  # (P, P) Cholesky factor of Sigma_eps


def make_search_params(num_params: int, *, c: float = 3.0, sigma_eps=1e-4) -> SearchParams:
    """Validated search hyper-parameters; ``sigma_eps`` is a scalar (times I), a (P,) diagonal or (P,P).

    Raises:
        InvalidInputError: naming ``num_params``, ``c`` or ``sigma_eps`` (with the shape as given).
    """
    num_params = integer("num_params", num_params, minimum=1)
    c_arr = np.asarray(scalar("c", c))
    if c_arr <= 0:
        raise InvalidInputError("c", f"must be a positive finite scalar, got {c}")
    sig = as_finite_array("sigma_eps", sigma_eps)
    if sig.shape not in ((), (num_params,), (num_params, num_params)):
        raise InvalidInputError(
            "sigma_eps", f"expected a scalar, ({num_params},) or ({num_params}, {num_params}) for P = {num_params}, got shape {sig.shape}")
    if sig.ndim == 0:
        sig = sig * np.eye(num_params)
    elif sig.ndim == 1:
        sig = np.diag(sig)
    if not np.allclose(sig, sig.T):
        raise InvalidInputError("sigma_eps", "must be symmetric")
    if np.linalg.eigvalsh(sig)[0] <= 0:
        raise InvalidInputError("sigma_eps", "must be positive definite")
    return SearchParams(c=jnp.asarray(c_arr, jnp.float32), noise_chol=jnp.asarray(np.linalg.cholesky(sig), jnp.float32))


class SearchTrace(NamedTuple):
    """Per-update diagnostics of one run (leading axis: update).

    Attributes:
        cost: (U,) cost of the current mean theta, before the update.
        rollout_cost: (U,) mean cost of the H exploratory rollouts (inf/NaN if any is).
        theta: (U, P) mean theta before each update.
        num_nonfinite: (U,) int32 number of the H rollouts whose cost was NaN or inf.
        all_nonfinite: (U,) bool, no rollout was finite: the update kept theta unchanged.
        ess: (U,) effective sample size of the weights, :math:`1 / \\sum_h w_h^2` (1 = all
            weight on one rollout, H = uniform; 0 for an all-non-finite update).
        parts: (U, 3) the parts ``(J_e, J_l, J_s)`` of ``cost`` (unweighted: eq. 11, 12, 13, so
            ``cost = parts @ gamma`` for the hybrid cost of eq. 14), when ``batch_cost_fn``
            returns :class:`~jaxhybrid.methods.costs.CostParts`; ``None`` when it returns totals only.
    """

    cost: jax.Array
    rollout_cost: jax.Array
    theta: jax.Array
    num_nonfinite: jax.Array
    all_nonfinite: jax.Array
    ess: jax.Array
    parts: jax.Array | None = None


def effective_sample_size(weights: jax.Array) -> jax.Array:
    """:math:`1/\\sum_h w_h^2` of normalised weights (H,); 0 when every weight is 0."""
    total = jnp.sum(jnp.square(weights))
    return jnp.where(total > 0, 1.0 / jnp.where(total > 0, total, 1.0), 0.0)


def reward_weights(costs: jax.Array, c, weighting: str = "paper") -> jax.Array:
    """Normalised weights of eq. 15 (or PI^BB), stable for any cost scale; non-finite costs get 0.

    When no cost is finite every weight is 0 (not NaN), so the update ``theta + w @ eps`` is a no-op.
    """
    finite = jnp.isfinite(costs)
    safe = jnp.where(finite, costs, jnp.inf)
    lo = jnp.min(safe)
    shifted = jnp.where(finite, safe - lo, 0.0)
    if weighting == "pibb":
        hi = jnp.max(jnp.where(finite, safe, lo))
        shifted = shifted / jnp.maximum(hi - lo, jnp.finfo(costs.dtype).tiny)
    logits = jnp.where(finite, -c * shifted, 0.0)
    return jnp.where(jnp.any(finite), jax.nn.softmax(logits, where=finite), 0.0)


def run_search(
    key: jax.Array,
    batch_cost_fn: Callable[[jax.Array], jax.Array],
    theta0: jax.Array,
    params: SearchParams,
    config: SearchConfig,
) -> tuple[jax.Array, SearchTrace]:
    """Run ``config.num_updates`` reward-weighted updates as one ``lax.scan``.

    Args:
        key: PRNG key.
        batch_cost_fn: maps thetas (B, P) to costs (B,) -- all rollouts of an update in one call --
            or to a :class:`~jaxhybrid.methods.costs.CostParts` of (B,) arrays (then the trace keeps the
            parts of the mean theta in :attr:`SearchTrace.parts`). Each update calls it once with
            ``B = H + 1`` (the H perturbed thetas and the mean).
        theta0: (P,) initial parameters (the paper: zeros).
        params: traced hyper-parameters; config: static settings.

    Returns:
        The final theta (P,) and the per-update trace.

    Raises:
        InvalidInputError: ``theta0`` not of shape (P,) with P the size of ``params.noise_chol``,
            or ``batch_cost_fn`` not returning (H + 1,) costs or parts (shape checks, also under jit).
        NonFiniteError: only when called eagerly (outside jit/vmap), after the run, if more than
            ``config.max_nonfinite_updates`` updates had no finite rollout.
    """
    if not isinstance(config, SearchConfig):
        raise InvalidInputError("config", f"must be a SearchConfig, got {type(config).__name__}")
    theta0 = jnp.asarray(theta0)
    num_params = params.noise_chol.shape[-1]
    check_shape("theta0", theta0, (num_params,))
    if not jnp.issubdtype(theta0.dtype, jnp.floating):
        theta0 = theta0.astype(jnp.result_type(float))
    num = config.num_rollouts

    def update(theta, key_u):
        eps = jax.random.normal(key_u, (num, num_params), theta0.dtype) @ params.noise_chol.T.astype(theta0.dtype)
        thetas = jnp.concatenate([theta[None] + eps, theta[None]], axis=0)
        costs, parts = split_costs(batch_cost_fn(thetas), num + 1)
        rollout_costs = costs[:-1]
        finite = jnp.isfinite(rollout_costs)
        weights = reward_weights(rollout_costs, params.c, config.weighting)
        any_finite = jnp.any(finite)
        new_theta = jnp.where(any_finite, theta + (weights @ eps).astype(theta.dtype), theta)
        trace = SearchTrace(cost=costs[-1], rollout_cost=jnp.mean(rollout_costs), theta=theta,
                            num_nonfinite=jnp.sum(~finite).astype(jnp.int32), all_nonfinite=~any_finite,
                            ess=effective_sample_size(weights), parts=None if parts is None else parts[-1])
        return new_theta, trace

    keys = jax.random.split(key, config.num_updates)
    theta, trace = jax.lax.scan(update, theta0, keys)
    if not is_tracer(trace.all_nonfinite):
        check_trace(trace, config.max_nonfinite_updates)
    return theta, trace


def split_costs(out, num: int) -> tuple[jax.Array, jax.Array | None]:
    """The totals (B,) and the parts (B, 3) -- ``None`` for plain totals -- of a batched cost's output.

    Raises:
        InvalidInputError: ``out`` (or one of its parts) not of shape (``num``,).
    """
    if isinstance(out, CostParts):
        fields = ("total", "mismatch", "limits", "smoothness")
        for name in fields:
            check_shape(f"batch_cost_fn output.{name}", jnp.asarray(getattr(out, name)), (num,))
        return jnp.asarray(out.total), jnp.stack([jnp.asarray(getattr(out, f)) for f in fields[1:]], axis=-1)
    return check_shape("batch_cost_fn output", out, (num,)), None


def check_trace(trace: SearchTrace, max_nonfinite_updates: int = 0) -> SearchTrace:
    """Raise :class:`~jaxhybrid.errors.NonFiniteError` if more than ``max_nonfinite_updates`` updates
    of a (concrete, possibly chunked and concatenated) trace had no finite rollout."""
    flags = np.asarray(trace.all_nonfinite).reshape(-1)
    bad = int(flags.sum())
    if bad > max_nonfinite_updates:
        first = int(np.flatnonzero(flags)[0])
        raise NonFiniteError(
            f"run_search: {bad} of {flags.size} updates had no finite rollout cost (first: update {first}); "
            f"theta was kept unchanged there, but the cost function returns NaN/inf for the whole population "
            f"(limit max_nonfinite_updates={max_nonfinite_updates}). Check batch_cost_fn at theta0.")
    return trace


_run_jit = jax.jit(run_search, static_argnums=(1, 4))


def run_search_checked(key, batch_cost_fn, theta0, params: SearchParams, config: SearchConfig
                       ) -> tuple[jax.Array, SearchTrace]:
    """:func:`run_search` after eager validation, jitted, then :func:`check_trace` on the result.

    Raises:
        InvalidInputError: a non-finite or wrongly sized ``theta0`` (the message names it and gives
            the expected and actual shapes), a bad ``config``.
        NonFiniteError: more than ``config.max_nonfinite_updates`` updates had no finite rollout.
    """
    if not isinstance(config, SearchConfig):
        raise InvalidInputError("config", f"must be a SearchConfig, got {type(config).__name__}")
    if not isinstance(params, SearchParams):
        raise InvalidInputError("params", f"must be SearchParams (make_search_params), got {type(params).__name__}")
    num_params = params.noise_chol.shape[-1]
    theta0 = as_finite_array("theta0", theta0, shape=(num_params,))
    theta, trace = _run_jit(key, batch_cost_fn, jnp.asarray(theta0, jnp.result_type(float)), params, config)
    check_trace(trace, config.max_nonfinite_updates)
    return theta, trace
