"""The hybrid cost's per-step increments in the Pallas kernel (paper eq. 8-13, position tasks).

One update of the goal search evaluates, for H rollouts, the IK pass (eq. 6, the kernel of
:mod:`jaxhybrid.kinematics.pallas`) and then the cost of the joint DMP towards its last state
:math:`g_q^*`: the joint DMP is affine in its goal (:class:`~jaxhybrid.primitives.dmp.AffineRollout`),

.. math:: q_n = o_n + a_n q_0 + b_n g', \\qquad g' = (g_q^* - o_{N-1} - a_{N-1} q_0) / b_{N-1}

(:func:`~jaxhybrid.primitives.dmp.endpoint_goal`; :math:`g' = g_q^*` without ``exact_endpoint``), and
every step n = 1..N-1 needs the IK increment :math:`\\Delta q^{IK}_n` at :math:`q_{n-1}` (FK, Jacobian
and the damped least-squares step of :mod:`jaxhybrid.kinematics.ik`, with the residual
:math:`\\xi_n - fk(q_{n-1})` or :math:`\\xi_n - \\xi_{n-1}`) for

.. math:: J_e = \\sum_n e_n^T P_n e_n,\\ e_n = (q_n - q_{n-1}) - \\Delta q^{IK}_n,\\quad
          J_l = \\sum_{n,d} ((q_{nd} - m_d) / (u_d - l_d))^2,\\quad J_s = \\sum_n \\|q_n - q_{n-1}\\|^2

(:mod:`jaxhybrid.methods.costs`). On the XLA path that is a vmapped program over all rollouts and
steps after the kernel; here it is a loop per lane in a Pallas kernel, with the joint state and the
three sums in registers:

* ``cost_kernel="split"`` (:class:`~jaxhybrid.kinematics.pallas.PallasKinematics`, the default): the IK
  kernel, then a cost kernel whose grid also spreads the steps of every lane over ``cost_step_blocks``
  programs (partial sums added after it).
* ``cost_kernel="fused"``: one launch; each lane runs the IK pass, then walks the joint DMP's N steps.

Why split by default (measured on an H200, COMAN, 700 steps, 33 rollouts a goal, 250 updates; see
``docs/gpu.md``): with 1024 goals both are about 6.5x faster than the XLA cost (fused 1.00 s, split
1.05 s, XLA 6.64 s), but with one goal the fused kernel's second sequential loop makes every update
2.6x slower (0.69 s against 0.26 s with the XLA cost), while split stays at 0.28 s.

The arithmetic is the XLA path's (the same helpers as the IK kernel: ``_fk_jac``, ``_dls_lists``,
``_velocity``); the order of the sums differs (float32 rounding), and on a GPU the XLA cost's einsum of
:math:`e^T P e` runs in TF32 at JAX's default matmul precision while the kernel uses float32
multiply-adds (measured: the kernel is the closer to float64 there). Tested against
:func:`jaxhybrid.methods.hybrid.batch_cost_parts` on the chain backend in ``tests/test_pallas_cost.py``.

The functions take plain arrays (this layer does not know the hybrid model): the dispatch is in
:func:`jaxhybrid.methods.hybrid.batch_cost_parts`. Batched axes: H rollouts (leading); under
``vmap`` over goals the mapped axis is folded into the lanes as for the IK kernel (the same launches).
Mapping over the model's arrays (precisions, coefficients, limits) runs one launch per mapped index.
Forward only (no derivative rule).
"""

from __future__ import annotations

import dataclasses
import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxhybrid.errors import InvalidInputError
from jaxhybrid.kinematics.ik import IKParams
from jaxhybrid.kinematics.pallas import (
    _checked_args,
    _consts,
    _dls_lists,
    _fk_jac,
    _fold_lanes,
    _ik_loop,
    _pack_inputs,
    _pallas_call,
    _read_lanes,
    _seq_loader,
    _shape_check,
    _Static,
    _store_rows,
    _velocity,
)

__all__ = ["PallasCost", "cost_parts_pallas", "LAUNCHES"]

#: The Pallas cost's launch modes (see the module docstring).
LAUNCHES = ("split", "fused")

_PARTS = 4  # mismatch, limits, smoothness, min_sigma


class PallasCost(NamedTuple):
    """The kernel's cost of H rollouts (every field has leading axis H).

    Attributes:
        joint_goal: (H, D) :math:`g_q^*`, the last state of the IK pass.
        mismatch: (H,) :math:`J_e` (eq. 11, unweighted).
        limits: (H,) :math:`J_l` (eq. 12).
        smoothness: (H,) :math:`J_s` (eq. 13).
        min_sigma: (H,) smallest :math:`\\sigma_{min}` met over the IK pass and the cost's steps.
    """

    joint_goal: jax.Array
    mismatch: jax.Array
    limits: jax.Array
    smoothness: jax.Array
    min_sigma: jax.Array


@dataclasses.dataclass(frozen=True)
class _CostStatic:
    ik: _Static  # kinematics, null space, IK feedback, interpret
    cost_feedback: bool
    exact_endpoint: bool
    launch: str
    step_blocks: int


# ---------------------------------------------------------------- the cost's loop (one block of lanes)
# Shared cost array (1-D): a header [mid (D), 1/span (D), finite (D)], then one record per step n
# [offset_n (D), start_n (D), goal_n (D), precision_n (D*D, row-major)].


def _cost_loop(cs: _CostStatic, num_steps: int, q0, theta, dt, params: IKParams, joint_goal, load, cost_ref,
               n_first, count: int, masked: bool, with_q0_limit, zero):
    """Cost steps n = n_first .. n_first + count - 1 (those <= N - 1) of one block of lanes.

    ``q0``, ``theta``, ``joint_goal``: lane vectors; ``load(n)`` the path + phase of step n; ``n_first``
    a traced or static step; ``masked``: whether some steps may lie beyond N - 1; ``with_q0_limit``:
    a traced or static bool, add :math:`J_l` of :math:`q_0` (the block that holds step 1).
    Returns (mismatch, limits, smoothness, min_sigma) lane vectors.
    """
    st = cs.ik
    kin, ns = st.kin, st.nullspace
    d, dtype = kin.num_dofs, zero.dtype
    consts = _consts(kin)
    head, rec = 3 * d, 3 * d + d * d
    n_last = num_steps - 1
    mid = [cost_ref[i] for i in range(d)]
    inv_span = [cost_ref[d + i] for i in range(d)]
    finite = [cost_ref[2 * d + i] for i in range(d)]

    def coef(n, k, i):  # k = 0 offset, 1 start, 2 goal
        return cost_ref[head + rec * n + k * d + i]

    if cs.exact_endpoint:  # endpoint_goal: the attractor that makes the rollout end at the joint goal
        attractor = [(joint_goal[i] - (coef(n_last, 0, i) + coef(n_last, 1, i) * q0[i])) / coef(n_last, 2, i)
                     for i in range(d)]
    else:
        attractor = list(joint_goal)

    def state(n):  # apply_affine: offset + start * q0, then + goal * attractor
        return [(coef(n, 0, i) + coef(n, 1, i) * q0[i]) + coef(n, 2, i) * attractor[i] for i in range(d)]

    def limit(q):
        out = zero
        for i in range(d):
            u = (q[i] - mid[i]) * inv_span[i]
            out = out + finite[i] * (u * u)
        return out

    def body(k, carry):
        q_prev, mism, lim, smooth, min_sigma = carry
        n = n_first + k
        nc = jnp.minimum(n, n_last) if masked else n
        q = state(nc)
        tx, ty, tz, s = load(nc)
        pos, jac = _fk_jac(consts, list(q_prev))
        if cs.cost_feedback:
            r = [t - (p + zero if isinstance(p, float) else p) for t, p in zip((tx, ty, tz), pos)]
        else:
            px, py, pz, _ = load(nc - 1)
            r = [tx - px + zero, ty - py + zero, tz - pz + zero]
        v = _velocity(ns, theta, s, q_prev, dtype)
        dq, sigma, _ = _dls_lists(jac, r, v, dt, params, zero)
        step = [q[i] - q_prev[i] for i in range(d)]
        e = [step[i] - dq[i] for i in range(d)]
        base = head + rec * nc + 3 * d
        quad = zero
        for i in range(d):
            pe = cost_ref[base + i * d] * e[0]
            for j in range(1, d):
                pe = pe + cost_ref[base + i * d + j] * e[j]
            quad = quad + e[i] * pe
        sq = step[0] * step[0]
        for i in range(1, d):
            sq = sq + step[i] * step[i]
        lim_n = limit(q)
        if masked:
            valid = n <= n_last
            quad, lim_n, sq = (jnp.where(valid, x, 0.0) for x in (quad, lim_n, sq))
            sigma = jnp.where(valid, sigma, jnp.inf)
        return q, mism + quad, lim + lim_n, smooth + sq, jnp.minimum(min_sigma, sigma)

    q_start = state(jnp.minimum(n_first - 1, n_last) if masked else n_first - 1)
    lim0 = limit(q_start)
    lim0 = lim0 if with_q0_limit is True else jnp.where(with_q0_limit, lim0, 0.0)
    init = (q_start, zero, lim0, zero, jnp.full(zero.shape, jnp.inf, dtype))
    _, mism, lim, smooth, min_sigma = jax.lax.fori_loop(0, count, body, init)
    return mism, lim, smooth, min_sigma


def _make_fused_kernel(cs: _CostStatic, num_steps: int, per_lane_seq: bool, dtype):
    """IK pass, then the cost's N - 1 steps, per lane: rows [joint goal (D), the 4 parts]."""
    st = cs.ik
    bh = st.kin.block_lanes

    def kernel(lane_ref, seq_ref, cost_ref, out_ref):
        q0, theta, dt, params = _read_lanes(st, lane_ref)
        zero = jnp.zeros((bh,), dtype)
        load = _seq_loader(seq_ref, per_lane_seq)
        q_goal, ik_sigma, _, _, _ = _ik_loop(st, num_steps, q0, theta, dt, params, load, zero)
        mism, lim, smooth, sigma = _cost_loop(cs, num_steps, q0, theta, dt, params, q_goal, load, cost_ref, 1,
                                              num_steps - 1, False, True, zero)
        _store_rows(out_ref, list(q_goal) + [mism, lim, smooth, jnp.minimum(ik_sigma, sigma)], zero)

    return kernel


def _make_split_kernel(cs: _CostStatic, num_steps: int, per_lane_seq: bool, dtype, chunk: int):
    """The cost alone, steps spread over the grid's second axis: rows [the 4 parts] of one chunk."""
    from jax.experimental import pallas as pl

    st = cs.ik
    d, p, bh = st.kin.num_dofs, st.nullspace.num_params, st.kin.block_lanes

    def kernel(lane_ref, seq_ref, cost_ref, out_ref):
        q0, theta, dt, params = _read_lanes(st, lane_ref)
        joint_goal = [lane_ref[d + p + 3 + i, :] for i in range(d)]
        zero = jnp.zeros((bh,), dtype)
        j = pl.program_id(1)
        parts = _cost_loop(cs, num_steps, q0, theta, dt, params, joint_goal, _seq_loader(seq_ref, per_lane_seq),
                           cost_ref, 1 + j * chunk, chunk, True, j == 0, zero)
        _store_rows(out_ref, list(parts), zero)

    return kernel


def _cost_call(cs: _CostStatic, lane_in, seq, cost_arr, num_steps: int):
    from jax.experimental import pallas as pl

    kin = cs.ik.kin
    bh = kin.block_lanes
    rows_in, lanes = lane_in.shape
    per_lane = seq.ndim == 2
    dtype = lane_in.dtype
    if cs.launch == "fused":
        blocks, chunk = 1, num_steps - 1
        kernel = _make_fused_kernel(cs, num_steps, per_lane, dtype)
        rows_out = kin.num_dofs + _PARTS
    else:
        blocks = min(cs.step_blocks, num_steps - 1)
        chunk = -(-(num_steps - 1) // blocks)
        kernel = _make_split_kernel(cs, num_steps, per_lane, dtype, chunk)
        rows_out = _PARTS
    seq_spec = (pl.BlockSpec((seq.shape[0], bh), lambda i, j: (0, i)) if per_lane
                else pl.BlockSpec((seq.shape[0],), lambda i, j: (0,)))
    kwargs = {}
    if not cs.ik.interpret:
        from jax.experimental.pallas import triton as pl_triton

        kwargs["compiler_params"] = pl_triton.CompilerParams(num_warps=kin.num_warps, num_stages=1)
    return pl.pallas_call(
        kernel,
        out_shape=jax.ShapeDtypeStruct((rows_out * blocks, lanes), dtype),
        grid=(lanes // bh, blocks),
        in_specs=[pl.BlockSpec((rows_in, bh), lambda i, j: (0, i)), seq_spec,
                  pl.BlockSpec((cost_arr.shape[0],), lambda i, j: (0,))],
        out_specs=pl.BlockSpec((rows_out, bh), lambda i, j: (j, i)),
        interpret=cs.ik.interpret,
        name="ik_pass_and_cost" if cs.launch == "fused" else "hybrid_cost_steps",
        **kwargs,
    )(lane_in, seq, cost_arr)


def _pack_cost(coef_offset, coef_start, coef_goal, precisions, lower, upper, dtype):
    """The shared cost array (see the layout above ``_cost_loop``)."""
    finite = jnp.isfinite(lower) & jnp.isfinite(upper)  # joint_limit_cost: infinite limits contribute nothing
    mid = jnp.where(finite, 0.5 * (lower + upper), 0.0)
    span = jnp.where(finite, upper - lower, 1.0)
    num_steps = coef_goal.shape[0]
    head = jnp.concatenate([mid, 1.0 / span, finite.astype(mid.dtype)])
    recs = jnp.concatenate([coef_offset, coef_start, coef_goal, precisions.reshape(num_steps, -1)], axis=1)
    return jnp.concatenate([head, recs.reshape(-1)]).astype(dtype)


def _impl(cs: _CostStatic, q0, path, thetas, phase, dt, damping, threshold, coef_offset, coef_start, coef_goal,
          precisions, lower, upper):
    st = cs.ik
    d, h, num_steps = st.kin.num_dofs, thetas.shape[0], path.shape[-2]
    lane_in, seq = _pack_inputs(st, q0, path, thetas, phase, dt, damping, threshold)
    cost_arr = _pack_cost(coef_offset, coef_start, coef_goal, precisions, lower, upper, lane_in.dtype)
    if cs.launch == "fused":
        out = _cost_call(cs, lane_in, seq, cost_arr, num_steps)[:, :h]
        return (out[:d].T,) + tuple(out[d + k] for k in range(_PARTS))
    ik_out = _pallas_call(st, lane_in, seq, num_steps)  # padded lanes: edge copies, so finite
    parts = _cost_call(cs, jnp.concatenate([lane_in, ik_out[:d]], axis=0), seq, cost_arr, num_steps)
    parts = parts.reshape(-1, _PARTS, parts.shape[-1])[:, :, :h]
    sigma = jnp.minimum(jnp.min(parts[:, 3], axis=0), ik_out[d + 3, :h])
    return ik_out[:d, :h].T, jnp.sum(parts[:, 0], axis=0), jnp.sum(parts[:, 1], axis=0), jnp.sum(parts[:, 2], axis=0), sigma


@functools.lru_cache(maxsize=64)
def _batched_fn(cs: _CostStatic):
    """The call for one static configuration; vmap folds mapped rollout inputs into the lanes."""

    @jax.custom_batching.custom_vmap
    def f(*args):
        return _impl(cs, *args)

    @f.def_vmap
    def rule(axis_size, in_batched, *args):
        if any(in_batched[7:]):  # the model's arrays are mapped: one launch per mapped index
            mapped = [a for a, b in zip(args, in_batched) if b]

            def one(xs):
                it = iter(xs)
                return f(*(next(it) if b else a for a, b in zip(args, in_batched)))

            return jax.lax.map(one, mapped), (True,) * (_PARTS + 1)
        out = f(*_fold_lanes(axis_size, in_batched[:7], args[:7]), *args[7:])
        return tuple(x.reshape((axis_size, -1) + x.shape[1:]) for x in out), (True,) * (_PARTS + 1)

    return f


# ---------------------------------------------------------------- public entry point


def _flag(name, value) -> bool:
    if not isinstance(value, (bool, np.bool_)):
        raise InvalidInputError(name, f"must be a bool (static), got {value!r}")
    return bool(value)


def cost_parts_pallas(kin, q0, path, thetas, nullspace, phase, dt, params: IKParams, coef_offset, coef_start,
                      coef_goal, precisions, lower, upper, *, ik_feedback: bool = True, cost_feedback: bool = False,
                      exact_endpoint: bool = True, launch: str | None = None,
                      interpret: bool | None = None) -> PallasCost:
    """IK pass and cost parts of H rollouts in the Pallas kernel (see the module docstring).

    Args:
        kin: a :class:`~jaxhybrid.kinematics.pallas.PallasKinematics` (or a concrete ChainKinematics).
        q0: (D,) shared or (H, D) start joints, of the IK pass and of the joint DMP.
        path: (N, 3) or (H, N, 3) the adapted Cartesian path :math:`\\xi`.
        thetas: (H, P) null-space parameters; ``nullspace``: ConstantVelocity, RBFVelocity or
            PostureAttractor (static).
        phase: (N,) what the null-space velocity receives per step (the joint DMP's phase).
        dt: () step length; ``params``: :class:`~jaxhybrid.kinematics.ik.IKParams`.
        coef_offset, coef_start, coef_goal: (N, D) the joint DMP's position coefficients
            (:class:`~jaxhybrid.primitives.dmp.AffineRollout` ``offset``, ``start``, ``goal``).
        precisions: (N, D, D) precision :math:`P_n` of step n (row 0 unused).
        lower, upper: (D,) joint limits of :math:`J_l` (non-finite: no contribution).
        ik_feedback: closed-loop IK pass (static).
        cost_feedback: the cost's residual :math:`\\xi_n - fk(q_{n-1})` (``True``) or
            :math:`\\xi_n - \\xi_{n-1}` (static).
        exact_endpoint: the joint DMP's attractor placed so that it ends at the joint goal (static).
        launch: ``"split"`` or ``"fused"``; ``None``: ``kin.cost_kernel`` (``"split"`` when that is ``"xla"``).
        interpret: overrides ``kin.interpret``.

    Returns:
        :class:`PallasCost` (leading axis H). Weigh the parts with
        :func:`jaxhybrid.methods.costs.hybrid_cost` for eq. 14's total.

    Raises:
        InvalidInputError: naming the field (a non-bool flag, bad shapes, an unknown ``launch``, or any of
            :func:`~jaxhybrid.kinematics.pallas.ik_pass_batch_pallas`'s checks), before tracing.
    """
    flags = {name: _flag(name, v) for name, v in (("ik_feedback", ik_feedback), ("cost_feedback", cost_feedback),
                                                  ("exact_endpoint", exact_endpoint))}
    kin, interp, ik_args = _checked_args(kin, q0, path, thetas, nullspace, phase, dt, params, ik_feedback, interpret)
    if launch is None:
        launch = kin.cost_kernel if kin.cost_kernel in LAUNCHES else "split"
    if launch not in LAUNCHES:
        raise InvalidInputError("launch", f"must be one of {', '.join(LAUNCHES)} or None, got {launch!r}")
    d, n = kin.num_dofs, ik_args[1].shape[-2]
    dtype = ik_args[0].dtype
    model_args = []
    for name, x, shape in (("coef_offset", coef_offset, (n, d)), ("coef_start", coef_start, (n, d)),
                           ("coef_goal", coef_goal, (n, d)), ("precisions", precisions, (n, d, d)),
                           ("lower", lower, (d,)), ("upper", upper, (d,))):
        x = jnp.asarray(x)
        _shape_check(name, x, [shape])
        model_args.append(x.astype(dtype))
    if n < 2:
        raise InvalidInputError("path", f"needs N >= 2 steps, got {n}")
    cs = _CostStatic(_Static(kin, nullspace, flags["ik_feedback"], interp), flags["cost_feedback"],
                     flags["exact_endpoint"], launch, int(kin.cost_step_blocks))
    return PallasCost(*_batched_fn(cs)(*ik_args, *model_args))
