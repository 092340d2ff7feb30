"""Differential IK with null-space exploration (Huang et al., ICRA 2018, eq. 6).

.. math:: q_t = q_{t-1} + J^+(q_{t-1})\\,(\\xi_t - \\xi_{t-1})
               + (I - J^+ J)\\, N(\\theta)\\, \\delta_t,\\qquad \\delta_t = dt

with the damped pseudo-inverse :math:`J^+ = J^T (J J^T + \\lambda^2 I)^{-1}` and damping only near
singularities: :math:`\\lambda^2 = (1 - (\\sigma_{min}/\\epsilon)^2)\\,\\lambda_{max}^2` if
:math:`\\sigma_{min} < \\epsilon`, else 0.

Rank of the task: a row of ``J`` that is numerically zero (squared norm below
:data:`ZERO_ROW_TOL` times :math:`\\|J\\|_F^2`) is a Cartesian direction the chain cannot move in at
this posture -- the z row of a planar arm in the x-y plane, always (unless all of J is zero). It is left out of the task:
:math:`\\sigma_{min}` is taken over the other rows (so a planar arm is not damped at good postures),
and the row's entry of :math:`J J^T` is replaced by a positive constant, which leaves the step
unchanged (that row of ``J`` is zero) and keeps the 3x3 solve regular. The damping actually used is
recorded (:attr:`IKResult.max_damping`).

A flat direction in any orientation -- the normal of a planar arm whose plane is tilted, where J
has no zero row but rank 2 at every posture -- is left out the same way: the eigenvector u of the
smallest eigenvalue of :math:`J J^T` is tested on J itself, :math:`\|J^T u\|^2 \le`
:data:`FLAT_DIRECTION_TOL` :math:`\|J\|_F^2` (:math:`\sigma \lesssim 10^{-4}\|J\|_F`), and
:math:`\max(\|J\|_F^2, \epsilon^2)\, u u^T` is added to :math:`J J^T`. A tilted planar arm then
steps exactly as the same arm in the x-y plane (undamped :math:`J^+` at good postures). A 3-D arm
with :math:`\sigma_{min}` above that bound (0.1 mm for a 1-m arm) is damped exactly as before.
Limitation: at a posture where a 3-D arm's J is singular to within that bound (e.g. stretched
exactly) the direction is left out too -- the step is then the exact pseudo-inverse (no motion
along the lost direction), but ``min_sigma`` reports the task's remaining directions. By default the Cartesian increment is closed-loop,
:math:`\\xi_t - fk(q_{t-1})` (equal to eq. 6 when tracking is exact; it removes drift), and the
open-loop eq.-6 form is ``feedback=False``.

The step is computed as :math:`dq = v\\,dt + J^+ (r - J v\\,dt)` (:math:`= J^+ r + (I - J^+J) v\\,dt`),
with the 3x3 system solved in closed form (adjugate) and :math:`\\sigma_{min}` from the closed-form
eigenvalues of the symmetric :math:`J J^T`: no SVD, no projector matrix, only elementwise
arithmetic, so a batch of rollouts can sit on the *last* axis (:func:`ik_pass_batch`).

All functions are pure and un-jitted; the caller jits. Inputs are validated by the eager
``*_checked`` wrappers. An unreachable target is not an error: the pass runs and reports the final
error and the smallest singular value met.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxhybrid._validate import as_finite_array, integer, positive, scalar
from jaxhybrid.errors import InvalidInputError
from jaxhybrid.kinematics import ChainKinematics, fk_jacobian_lists

_TINY = 1e-30


class IKParams(NamedTuple):
    """Traced IK hyper-parameters.

    Attributes:
        damping: () :math:`\\lambda_{max}`, the damping at an exact singularity (m).
        singular_threshold: () :math:`\\epsilon`, damping acts when :math:`\\sigma_{min} < \\epsilon` (m).
    """

    damping: jax.Array
    singular_threshold: jax.Array


def make_ik_params(damping: float = 0.05, singular_threshold: float = 0.04) -> IKParams:
    """Validated :class:`IKParams` (eager). Defaults suit arms of 0.3-1 m reach.

    Examples:
        >>> make_ik_params().damping.item()
        0.05000000074505806
    """
    d = positive("damping", scalar("damping", damping), allow_zero=True)
    e = positive("singular_threshold", scalar("singular_threshold", singular_threshold))
    return IKParams(jnp.asarray(d, dtype=float), jnp.asarray(e, dtype=float))


class IKResult(NamedTuple):
    """Outcome of an IK pass (leading axis H on every field for :func:`ik_pass_batch`).

    Attributes:
        q_final: (D,) joint state after the last step.
        q: (N, D) joint trajectory, ``q[0] = q0`` (``None`` when not stored).
        ee_final: (3,) end-effector position at ``q_final``.
        final_error: () :math:`|fk(q_{final}) - path[-1]|` (m).
        max_error: () max over n of :math:`|fk(q[n]) - path[n]|` (m), n = 0..N-1.
        min_sigma: () smallest :math:`\\sigma_{min}` of the task Jacobian met over the steps (m);
            numerically zero rows of J are left out (see the module docstring).
        max_limit_violation: () largest excursion of q[n] beyond a joint limit (rad or m; 0 if none).
        max_damping: () largest damping :math:`\\lambda` actually applied over the steps (m; 0 when no
            step was near a singularity, ``params.damping`` at an exact one). ``None`` from a
            backend that does not record it.
    """

    q_final: jax.Array
    q: Any
    ee_final: jax.Array
    final_error: jax.Array
    max_error: jax.Array
    min_sigma: jax.Array
    max_limit_violation: jax.Array
    max_damping: Any = None


# ---------------------------------------------------------------- closed-form 3x3 algebra
# Every function below works on arrays of any common shape (elementwise), so the same code
# serves one configuration and a batch-last block; sums over joints run along axis 0.


def _sum0(x):
    """Sum over the leading (joint) axis, unrolled into elementwise adds.

    ``jnp.sum(x, axis=0)`` on a batch-last (D, H) block is a column reduction that XLA:CPU compiles
    very badly for some D: measured on the 7-DoF Sawyer, the batched IK pass cost 170 us per
    rollout-step with it and about 1 us with the unrolled sum (COMAN, D = 10: 0.8 us either way).
    """
    out = x[0]
    for i in range(1, x.shape[0]):
        out = out + x[i]
    return out


def _gram(j0, j1, j2):
    """The 6 entries of the symmetric J J^T from the rows of J (each (D, ...))."""
    s = lambda a, b: _sum0(a * b)  # noqa: E731
    return s(j0, j0), s(j0, j1), s(j0, j2), s(j1, j1), s(j1, j2), s(j2, j2)


def _sym3_min_eig(a00, a01, a02, a11, a12, a22):
    """Smallest eigenvalue of a symmetric 3x3 matrix (trigonometric closed form)."""
    q = (a00 + a11 + a22) / 3.0
    b00, b11, b22 = a00 - q, a11 - q, a22 - q
    p2 = b00 * b00 + b11 * b11 + b22 * b22 + 2.0 * (a01 * a01 + a02 * a02 + a12 * a12)
    p = jnp.sqrt(jnp.maximum(p2 / 6.0, _TINY))
    det_b = (b00 * (b11 * b22 - a12 * a12) - a01 * (a01 * b22 - a12 * a02) + a02 * (a01 * a12 - b11 * a02))
    r = jnp.clip(det_b / (2.0 * p * p * p), -1.0, 1.0)
    # arccos(r) as atan2: exact at r = +-1 (repeated eigenvalues) and with finite gradients there
    phi = jnp.arctan2(jnp.sqrt(jnp.maximum(1.0 - r * r, _TINY)), r) / 3.0
    return q + 2.0 * p * jnp.cos(phi + 2.0 * np.pi / 3.0)


ZERO_ROW_TOL = 1e-10
"""A row k of J with :math:`\\|J_k\\|^2 \\le` ZERO_ROW_TOL :math:`\\|J\\|_F^2` is left out of the task."""


def _fill_zero_rows(gram, params: IKParams):
    """J J^T with every numerically zero row of J (a direction the chain cannot move in) left out.

    Such a row's diagonal entry becomes :math:`\\max(\\|J\\|_F^2, \\epsilon^2)` and its off-diagonal
    entries 0: it then never sets :math:`\\sigma_{min}` (nor the damping), and the solve stays
    regular while the step is unchanged (the row of J multiplying that component is zero).
    Call it before :func:`_sigma_and_lambda2` and the solve.
    """
    a00, a01, a02, a11, a12, a22 = gram
    total = a00 + a11 + a22
    zero = [(a <= ZERO_ROW_TOL * total) & (total > 0) for a in (a00, a11, a22)]  # J = 0: no task left, sigma = 0
    fill = jnp.maximum(total, params.singular_threshold ** 2)
    off = lambda a, i, j: jnp.where(zero[i] | zero[j], 0.0, a)  # noqa: E731
    diag = lambda a, i: jnp.where(zero[i], fill, a)  # noqa: E731
    return diag(a00, 0), off(a01, 0, 1), off(a02, 0, 2), diag(a11, 1), off(a12, 1, 2), diag(a22, 2)


FLAT_DIRECTION_TOL = 1e-8
"""A unit direction u with :math:`\\|J^T u\\|^2 \\le` FLAT_DIRECTION_TOL :math:`\\|J\\|_F^2` is left out of the task."""


def _cross(a, b):
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def _leave_out_flat_direction(gram, rows, params: IKParams):
    """J J^T with a direction the chain cannot move in (in any orientation) left out of the task.

    The candidate u is the eigenvector of the smallest eigenvalue of the 3x3 ``gram`` (the
    normalised largest cross product of two rows of :math:`J J^T - \\lambda_{min} I`). The test is
    made on J itself, :math:`\\|J^T u\\|^2 \\le` :data:`FLAT_DIRECTION_TOL` :math:`\\|J\\|_F^2`, not
    on :math:`\\lambda_{min}` (which carries float32 rounding of the Gram entries, ~1e-7
    :math:`\\|J\\|_F^2`): whatever the accuracy of u, a unit u that passes is a direction in which
    the hand cannot move. Such a direction gets :math:`\\max(\\|J\\|_F^2, \\epsilon^2)\\, u u^T` added,
    which removes it from :math:`\\sigma_{min}` and the damping and leaves the step unchanged to
    rounding (:math:`J^T u \\approx 0`). A tilted planar arm thus steps as the same arm in the x-y
    plane (where :func:`_fill_zero_rows` already removed the zero z row, so nothing is added).

    ``rows``: the 3 rows of J as lists of D entries (arrays, or Python floats for constant zeros).
    Call it after :func:`_fill_zero_rows` and before :func:`_sigma_and_lambda2`.
    """
    a00, a01, a02, a11, a12, a22 = gram
    lam = _sym3_min_eig(*gram)
    b = ((a00 - lam, a01, a02), (a01, a11 - lam, a12), (a02, a12, a22 - lam))
    crosses = (_cross(b[0], b[1]), _cross(b[0], b[2]), _cross(b[1], b[2]))
    norms = [c[0] * c[0] + c[1] * c[1] + c[2] * c[2] for c in crosses]
    first = (norms[0] >= norms[1]) & (norms[0] >= norms[2])
    second = jnp.logical_not(first) & (norms[1] >= norms[2])
    pick = lambda x: jnp.where(first, x[0], jnp.where(second, x[1], x[2]))  # noqa: E731
    nn = pick(norms)
    inv = 1.0 / jnp.sqrt(jnp.maximum(nn, _TINY))
    u = [pick([c[k] for c in crosses]) * inv for k in range(3)]
    g = [u[0] * x + u[1] * y + u[2] * z for x, y, z in zip(rows[0], rows[1], rows[2])]
    s = _lsum([x * x for x in g])
    total = a00 + a11 + a22
    flat = (s <= FLAT_DIRECTION_TOL * total) & (nn > _TINY) & (total > 0)
    add = jnp.where(flat, jnp.maximum(total, params.singular_threshold ** 2), 0.0)
    return (a00 + add * u[0] * u[0], a01 + add * u[0] * u[1], a02 + add * u[0] * u[2],
            a11 + add * u[1] * u[1], a12 + add * u[1] * u[2], a22 + add * u[2] * u[2])


def _task_gram(gram, rows, params: IKParams):
    """:math:`J J^T` of the task: zero rows (:func:`_fill_zero_rows`), then a flat direction in any
    orientation (:func:`_leave_out_flat_direction`) left out."""
    return _leave_out_flat_direction(_fill_zero_rows(gram, params), rows, params)


def _sigma_and_lambda2(gram, params: IKParams):
    sigma = jnp.sqrt(jnp.maximum(_sym3_min_eig(*gram), _TINY))
    ratio = sigma / params.singular_threshold
    lam2 = jnp.where(sigma < params.singular_threshold, (1.0 - ratio * ratio) * params.damping ** 2, 0.0)
    return sigma, lam2


def _sym3_adjugate(m00, m01, m02, m11, m12, m22):
    """Cofactors (c00, c01, c02, c11, c12, c22) and determinant of a symmetric 3x3 matrix."""
    c00 = m11 * m22 - m12 * m12
    c01 = m02 * m12 - m01 * m22
    c02 = m01 * m12 - m02 * m11
    c11 = m00 * m22 - m02 * m02
    c12 = m01 * m02 - m00 * m12
    c22 = m00 * m11 - m01 * m01
    det = m00 * c00 + m01 * c01 + m02 * c02
    return (c00, c01, c02, c11, c12, c22), jnp.maximum(det, _TINY)


def _entries(x) -> list:
    """A (D, ...) array or a list of D entries, as a list of D entries."""
    return list(x) if isinstance(x, (list, tuple)) else [x[i] for i in range(x.shape[0])]


def _dls_step(j0, j1, j2, r, v, dt, params: IKParams):
    """dq = v dt + J^+ (r - J v dt), sigma_min and the damping lambda^2 used.

    Rows ``j*`` and ``v`` are (D, ...) arrays or lists of D entries of a common batch shape; ``r``
    has 3 entries. Returns ``dq`` in the same form (array or list). Everything is written per
    joint entry: stacking the FK/Jacobian entries into (D, H) blocks inside the IK loop made
    XLA:CPU recompute them per use (measured on the 7-DoF Sawyer: 140-170 us per rollout-step
    against ~1 us this way).
    """
    as_list = isinstance(j0, (list, tuple))
    rows = [_entries(j0), _entries(j1), _entries(j2)]
    vdt = [x * dt for x in _entries(v)]
    dot = lambda a, b: _lsum([x * y for x, y in zip(a, b)])  # noqa: E731
    w = [r[k] - dot(rows[k], vdt) for k in range(3)]
    gram = (dot(rows[0], rows[0]), dot(rows[0], rows[1]), dot(rows[0], rows[2]),
            dot(rows[1], rows[1]), dot(rows[1], rows[2]), dot(rows[2], rows[2]))
    a00, a01, a02, a11, a12, a22 = gram = _task_gram(gram, rows, params)
    sigma, lam2 = _sigma_and_lambda2(gram, params)
    (c00, c01, c02, c11, c12, c22), det = _sym3_adjugate(a00 + lam2, a01, a02, a11 + lam2, a12, a22 + lam2)
    inv_det = 1.0 / det
    y0 = (c00 * w[0] + c01 * w[1] + c02 * w[2]) * inv_det
    y1 = (c01 * w[0] + c11 * w[1] + c12 * w[2]) * inv_det
    y2 = (c02 * w[0] + c12 * w[1] + c22 * w[2]) * inv_det
    dq = [vdt[i] + rows[0][i] * y0 + rows[1][i] * y1 + rows[2][i] * y2 for i in range(len(vdt))]
    return (dq if as_list else jnp.stack(dq)), sigma, lam2


def _lsum(terms):
    out = terms[0]
    for t in terms[1:]:
        out = out + t
    return out


# ---------------------------------------------------------------- public single-example maths


def _check_jac(jac: jax.Array) -> jax.Array:
    jac = jnp.asarray(jac)
    if jac.ndim != 2 or jac.shape[0] != 3:
        raise InvalidInputError("jac", f"expected a (3, D) position Jacobian, got shape {jac.shape}")
    return jac


def damped_pinv(jac: jax.Array, damping: jax.Array, singular_threshold: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Singularity-damped pseudo-inverse of a position Jacobian.

    .. math:: J^+ = J^T (J J^T + \\lambda^2 I)^{-1},\\quad
              \\lambda^2 = (1 - (\\sigma_{min}/\\epsilon)^2)\\lambda_{max}^2 \\text{ if } \\sigma_{min} < \\epsilon \\text{ else } 0

    Args:
        jac: (3, D) Jacobian.
        damping: () :math:`\\lambda_{max}`.
        singular_threshold: () :math:`\\epsilon`.

    Numerically zero rows of ``jac`` are left out of the task (module docstring): their column
    of ``jac_pinv`` is zero and they do not set ``sigma_min``.

    Returns:
        ``(jac_pinv, sigma_min)``: (D, 3) and () the smallest singular value of the task Jacobian.
    """
    jac = _check_jac(jac)
    params = IKParams(jnp.asarray(damping), jnp.asarray(singular_threshold))
    rows = [_entries(jac[k]) for k in range(3)]
    a00, a01, a02, a11, a12, a22 = gram = _task_gram(_gram(jac[0], jac[1], jac[2]), rows, params)
    sigma, lam2 = _sigma_and_lambda2(gram, params)
    (c00, c01, c02, c11, c12, c22), det = _sym3_adjugate(a00 + lam2, a01, a02, a11 + lam2, a12, a22 + lam2)
    inv = jnp.stack([jnp.stack([c00, c01, c02]), jnp.stack([c01, c11, c12]), jnp.stack([c02, c12, c22])]) / det
    return jac.T @ inv, sigma


def nullspace_projector(jac: jax.Array, jac_pinv: jax.Array) -> jax.Array:
    """(D, D) null-space projector :math:`I - J^+ J` (eq. 6). The IK itself never forms it."""
    jac = _check_jac(jac)
    return jnp.eye(jac.shape[1], dtype=jac.dtype) - jac_pinv @ jac


def ik_increment(kin, q: jax.Array, dxi: jax.Array, null_velocity: jax.Array, dt, params: IKParams
                 ) -> tuple[jax.Array, jax.Array]:
    """One eq.-6 step from state ``q`` for a Cartesian increment ``dxi`` and a null-space velocity.

    .. math:: dq = J^+ dxi + (I - J^+ J)\\, N\\, dt

    Args:
        kin: a kinematics backend (``fk_and_jacobian``).
        q: (D,) joint state.
        dxi: (3,) Cartesian increment (``xi_t - xi_{t-1}``, or ``xi_t - fk(q)`` closed-loop).
        null_velocity: (D,) joint velocity to project onto the null space.
        dt: () step length :math:`\\delta_t`.
        params: :class:`IKParams`.

    Returns:
        ``(dq, sigma_min)``: (D,) and (). Vmappable over every array argument.
    """
    if isinstance(kin, ChainKinematics):
        dq, sigma = ik_increments(kin, q[None], dxi[None], null_velocity[None], dt, params)
        return dq[0], sigma[0]
    _, jac = kin.fk_and_jacobian(q)
    dq, sigma, _ = _dls_step(jac[0], jac[1], jac[2], dxi, null_velocity, dt, params)
    return dq, sigma


def ik_increments(kin: ChainKinematics, q: jax.Array, dxi: jax.Array, null_velocity: jax.Array, dt,
                  params: IKParams) -> tuple[jax.Array, jax.Array]:
    """:func:`ik_increment` for M states at once on the chain backend: q (M, D), dxi (M, 3),
    null_velocity (M, D) -> dq (M, D), sigma (M,).

    Computed on per-joint entries of shape (M,), with no (3, D) Jacobian stacked per state: under
    nested vmaps (folds x seeds x rollouts x steps) the stacked form made XLA:CPU recompute the
    FK entries per use (measured: the cost of 4 Sawyer folds x 33 rollouts 1.7 s, against 10 ms
    for one fold).
    """
    dtype = jnp.result_type(q, dxi)
    qs = [q[:, i] for i in range(q.shape[-1])]
    _, rows = _fk_jac_lists(kin, qs, dtype)
    v = [null_velocity[:, i] for i in range(q.shape[-1])]
    dq, sigma, _ = _dls_step(rows[0], rows[1], rows[2], [dxi[:, k] for k in range(3)], v, dt, params)
    return jnp.stack(dq, axis=-1), sigma


def _violation(q, lower, upper):
    lower, upper = jnp.asarray(lower, dtype=q.dtype), jnp.asarray(upper, dtype=q.dtype)
    if q.ndim == 2:  # batch-last (D, H)
        lower, upper = lower[:, None], upper[:, None]
    beyond = jnp.maximum(jnp.maximum(lower - q, q - upper), 0.0)
    out = beyond[0]
    for i in range(1, beyond.shape[0]):  # unrolled max over joints (see _sum0)
        out = jnp.maximum(out, beyond[i])
    return out


def ik_pass(kin, q0, path, theta, nullspace, phase, dt, params: IKParams, *, feedback: bool = True,
            store_trajectory: bool = True) -> IKResult:
    """Follow a Cartesian path with eq.-6 IK and null-space motion ``nullspace.velocity(theta, s, q)``.

    Step n = 1..N-1 moves q[n-1] -> q[n] towards ``path[n]`` with null-space velocity evaluated at
    phase ``phase[n]`` and state q[n-1]. One ``lax.scan``; vmappable over theta, q0 and path.

    Args:
        kin: kinematics backend (chain or MJX).
        q0: (D,) start joints (``fk(q0)`` should be ``path[0]``).
        path: (N,3) Cartesian path, ``path[0]`` the start hand position.
        theta: (P,) null-space parameters, P = ``nullspace.num_params``.
        nullspace: parameterisation (static), e.g. :class:`~jaxhybrid.nullspace.ConstantVelocity`.
        phase: (N,) DMP phase per step.
        dt: () :math:`\\delta_t`.
        params: :class:`IKParams`.
        feedback: closed-loop increments ``path[n] - fk(q[n-1])`` (default) or eq. 6's
            ``path[n] - path[n-1]``.
        store_trajectory: keep ``q`` (N, D); else ``q`` is ``None``.

    Returns:
        :class:`IKResult`.
    """
    q0, path, phase = jnp.asarray(q0), jnp.asarray(path), jnp.asarray(phase)
    dtype = jnp.result_type(q0, path)
    q0, path = q0.astype(dtype), path.astype(dtype)

    if isinstance(kin, ChainKinematics):
        return _ik_pass_chain(kin, q0, path, theta, nullspace, phase, dt, params, feedback, store_trajectory, dtype)

    def step(carry, xs):
        q, min_sigma, max_err2, max_viol, max_lam2 = carry
        target, prev_target, s = xs
        pos, jac = kin.fk_and_jacobian(q)
        err = pos - prev_target
        r = target - pos if feedback else target - prev_target
        v = nullspace.velocity(theta, s, q).astype(dtype)
        dq, sigma, lam2 = _dls_step(jac[0], jac[1], jac[2], r, v, dt, params)
        q_new = q + dq
        carry = (q_new, jnp.minimum(min_sigma, sigma), jnp.maximum(max_err2, jnp.sum(err * err)),
                 jnp.maximum(max_viol, _violation(q_new, kin.lower, kin.upper)), jnp.maximum(max_lam2, lam2))
        return carry, (q_new if store_trajectory else None)

    init = (q0, jnp.asarray(jnp.inf, dtype), jnp.asarray(0.0, dtype), _violation(q0, kin.lower, kin.upper),
            jnp.asarray(0.0, dtype))
    (q_final, min_sigma, max_err2, max_viol, max_lam2), qs = jax.lax.scan(step, init, (path[1:], path[:-1], phase[1:]))
    ee_final = kin.fk(q_final)
    final_err2 = jnp.sum((ee_final - path[-1]) ** 2)
    traj = jnp.concatenate([q0[None], qs], axis=0) if store_trajectory else None
    return IKResult(q_final=q_final, q=traj, ee_final=ee_final, final_error=jnp.sqrt(final_err2),
                    max_error=jnp.sqrt(jnp.maximum(max_err2, final_err2)), min_sigma=min_sigma,
                    max_limit_violation=max_viol, max_damping=jnp.sqrt(max_lam2))


def _fk_jac_lists(kin: ChainKinematics, qs: list, dtype):
    """FK and Jacobian entries of the chain on per-joint entries, constants broadcast to arrays."""
    pos, jac = fk_jacobian_lists(kin, qs)
    full = lambda x: jnp.full(qs[0].shape, x, dtype) if isinstance(x, float) else x  # noqa: E731
    return [full(x) for x in pos], [[full(x) for x in row] for row in jac]


def _violation_lists(kin: ChainKinematics, qs: list):
    """Largest distance beyond a joint limit over the per-joint entries ``qs``."""
    lower, upper = np.asarray(kin.lower, dtype=float).tolist(), np.asarray(kin.upper, dtype=float).tolist()
    return _lsum_max([jnp.maximum(jnp.maximum(lo - x, x - hi), 0.0) for x, lo, hi in zip(qs, lower, upper)])


def _ik_pass_chain(kin, q0, path, theta, nullspace, phase, dt, params, feedback, store_trajectory, dtype) -> IKResult:
    """:func:`ik_pass` for the chain backend, with the joints carried as a list of D entries.

    Same arithmetic as the generic loop; stacking the FK/Jacobian-dependent entries into a (D,)
    vector inside the scan made XLA:CPU recompute them per use (see :func:`_dls_step`), which on
    the Sawyer cost ~250 us per step under vmap.
    """
    violation = lambda qs: _violation_lists(kin, qs)  # noqa: E731
    fk_jac = lambda qs: _fk_jac_lists(kin, qs, dtype)  # noqa: E731

    def step(carry, xs):
        qs, min_sigma, max_err2, max_viol, max_lam2 = carry
        target, prev_target, s = xs
        pos, jac = fk_jac(qs)
        err2 = sum((pos[k] - prev_target[k]) ** 2 for k in range(3))
        r = [target[k] - pos[k] for k in range(3)] if feedback else [target[k] - prev_target[k] for k in range(3)]
        v = nullspace.velocity(theta, s, jnp.stack(qs)).astype(dtype)
        dq, sigma, lam2 = _dls_step(jac[0], jac[1], jac[2], r, _entries(v), dt, params)
        q_new = [a + b for a, b in zip(qs, dq)]
        carry = (q_new, jnp.minimum(min_sigma, sigma), jnp.maximum(max_err2, err2),
                 jnp.maximum(max_viol, violation(q_new)), jnp.maximum(max_lam2, lam2))
        return carry, (q_new if store_trajectory else None)

    qs0 = [q0[i] for i in range(q0.shape[0])]
    init = (qs0, jnp.asarray(jnp.inf, dtype), jnp.asarray(0.0, dtype), violation(qs0), jnp.asarray(0.0, dtype))
    (qs, min_sigma, max_err2, max_viol, max_lam2), hist = jax.lax.scan(step, init, (path[1:], path[:-1], phase[1:]))
    q_final = jnp.stack(qs)
    pos, _ = fk_jac(qs)
    ee_final = jnp.stack(pos)
    final_err2 = jnp.sum((ee_final - path[-1]) ** 2)
    traj = jnp.concatenate([q0[None], jnp.stack(hist, axis=-1)], axis=0) if store_trajectory else None
    return IKResult(q_final=q_final, q=traj, ee_final=ee_final, final_error=jnp.sqrt(final_err2),
                    max_error=jnp.sqrt(jnp.maximum(max_err2, final_err2)), min_sigma=min_sigma,
                    max_limit_violation=max_viol, max_damping=jnp.sqrt(max_lam2))


def _chain_fk_jac_batch(kin: ChainKinematics, q: jax.Array):
    """Batch-last FK/Jacobian: q (D, H) -> pos 3 x (H,), rows 3 x (D, H)."""
    qs = [q[i] for i in range(kin.num_dofs)]
    pos, jac = fk_jacobian_lists(kin, qs)
    full = lambda x: jnp.full(qs[0].shape, x, q.dtype) if isinstance(x, float) else jnp.broadcast_to(x, qs[0].shape)
    return [full(x) for x in pos], [jnp.stack([full(x) for x in row]) for row in jac]


def ik_pass_batch(kin, q0, path, thetas, nullspace, phase, dt, params: IKParams, *,
                  feedback: bool = True) -> IKResult:
    """:func:`ik_pass` for H rollouts at once (no trajectory stored), same results as its vmap.

    With a :class:`~jaxhybrid.kinematics.ChainKinematics` the batch sits on the last axis inside
    (elementwise arithmetic only, fastest on CPU and GPU); other backends fall back to ``vmap``.
    For the fastest code, close over ``kin`` (its constants then fold at trace time) rather than
    passing it as a jit argument.

    Args:
        kin, nullspace, phase, dt, params, feedback: as in :func:`ik_pass`.
        q0: (D,) shared or (H, D) per-rollout start joints.
        path: (N, 3) shared or (H, N, 3) per-rollout paths.
        thetas: (H, P) null-space parameters.

    Returns:
        :class:`IKResult` with leading axis H and ``q = None``.
    """
    if getattr(kin, "backend", None) == "pallas":  # jaxhybrid.pallas_ik.PallasKinematics: the single-kernel rollout
        return kin.ik_pass_batch(q0, path, thetas, nullspace, phase, dt, params, feedback=feedback)
    thetas, q0, path, phase = jnp.asarray(thetas), jnp.asarray(q0), jnp.asarray(path), jnp.asarray(phase)
    if thetas.ndim != 2:
        raise InvalidInputError("thetas", f"expected shape (H, P), got {thetas.shape}")
    if not isinstance(kin, ChainKinematics):
        return jax.vmap(lambda th, q, p: ik_pass(kin, q, p, th, nullspace, phase, dt, params, feedback=feedback,
                                                 store_trajectory=False),
                        in_axes=(0, 0 if q0.ndim == 2 else None, 0 if path.ndim == 3 else None))(thetas, q0, path)
    num = thetas.shape[0]
    dtype = jnp.result_type(q0, path)
    q = (q0.T if q0.ndim == 2 else jnp.broadcast_to(q0[:, None], (q0.shape[0], num))).astype(dtype)
    path_t = (jnp.transpose(path, (1, 2, 0)) if path.ndim == 3 else path).astype(dtype)  # (N,3,H) or (N,3)
    theta_t = thetas.T.astype(dtype)  # (P, H)
    velocity = jax.vmap(nullspace.velocity, in_axes=(1, None, 1), out_axes=1)
    violation = lambda qs: _violation_lists(kin, qs)  # noqa: E731
    fk_jac = lambda qs: _fk_jac_lists(kin, qs, dtype)  # noqa: E731

    # the joints travel as a list of D (H,) entries: no (D, H) stacking inside the loop (see _dls_step)
    def step(carry, xs):
        qs, min_sigma, max_err2, max_viol, max_lam2 = carry
        target, prev_target, s = xs
        pos, jac = fk_jac(qs)
        err2 = sum((pos[k] - prev_target[k]) ** 2 for k in range(3))
        r = [target[k] - pos[k] for k in range(3)] if feedback else [target[k] - prev_target[k] for k in range(3)]
        v = velocity(theta_t, s, jnp.stack(qs)).astype(dtype)
        dq, sigma, lam2 = _dls_step(jac[0], jac[1], jac[2], r, _entries(v), dt, params)
        q_new = [a + b for a, b in zip(qs, dq)]
        carry = (q_new, jnp.minimum(min_sigma, sigma), jnp.maximum(max_err2, err2),
                 jnp.maximum(max_viol, violation(q_new)), jnp.maximum(max_lam2, lam2))
        return carry, None

    qs0 = [q[i] for i in range(q.shape[0])]
    init = (qs0, jnp.full((num,), jnp.inf, dtype), jnp.zeros((num,), dtype), violation(qs0), jnp.zeros((num,), dtype))
    (qs, min_sigma, max_err2, max_viol, max_lam2), _ = jax.lax.scan(step, init, (path_t[1:], path_t[:-1], phase[1:]))
    pos, _ = fk_jac(qs)
    ee = jnp.stack(pos, axis=-1)  # (H, 3)
    goal = path[:, -1] if path.ndim == 3 else path[-1][None, :]
    final_err2 = jnp.sum((ee - goal) ** 2, axis=-1)
    return IKResult(q_final=jnp.stack(qs, axis=-1), q=None, ee_final=ee, final_error=jnp.sqrt(final_err2),
                    max_error=jnp.sqrt(jnp.maximum(max_err2, final_err2)), min_sigma=min_sigma,
                    max_limit_violation=max_viol, max_damping=jnp.sqrt(max_lam2))


def _lsum_max(terms):
    out = terms[0]
    for t in terms[1:]:
        out = jnp.maximum(out, t)
    return out


# ---------------------------------------------------------------- eager validation


def check_ik_inputs(kin, q0, path, theta, nullspace, phase, dt, *, batched: bool = False):
    """Validate IK inputs eagerly (shapes, finiteness, matching sizes) and return NumPy arrays.

    Raises:
        InvalidInputError: naming the offending argument.
    """
    dofs = kin.num_dofs
    if getattr(nullspace, "num_dofs", dofs) != dofs:
        raise InvalidInputError("nullspace", f"has num_dofs={nullspace.num_dofs}, the robot has {dofs}")
    nparams = nullspace.num_params
    q0 = as_finite_array("q0", q0)
    if q0.shape not in ((dofs,),) + (((q0.shape[0], dofs),) if batched and q0.ndim == 2 else ()):
        raise InvalidInputError("q0", f"expected shape ({dofs},){' or (H, %d)' % dofs if batched else ''}, got {q0.shape}")
    path = as_finite_array("path", path)
    if path.ndim not in ((2, 3) if batched else (2,)) or path.shape[-1] != 3 or path.shape[-2] < 2:
        raise InvalidInputError("path", f"expected shape (N, 3){' or (H, N, 3)' if batched else ''} with N >= 2, got {path.shape}")
    num_steps = path.shape[-2]
    theta = as_finite_array("thetas" if batched else "theta", theta,
                            shape=(None, nparams) if batched else (nparams,))
    if batched:
        for name, arr, axis_ok in (("q0", q0, q0.ndim == 1), ("path", path, path.ndim == 2)):
            if not axis_ok and arr.shape[0] != theta.shape[0]:
                raise InvalidInputError(name, f"leading axis {arr.shape[0]} != H = {theta.shape[0]} of thetas")
    phase = as_finite_array("phase", phase, shape=(num_steps,))
    dt = positive("dt", scalar("dt", dt))
    return q0, path, theta, phase, dt


def ik_pass_checked(kin, q0, path, theta, nullspace, phase, dt, params: IKParams | None = None, **kwargs) -> IKResult:
    """:func:`ik_pass` after :func:`check_ik_inputs` (eager; default params)."""
    q0, path, theta, phase, dt = check_ik_inputs(kin, q0, path, theta, nullspace, phase, dt)
    return ik_pass(kin, q0, path, theta, nullspace, phase, dt, params or make_ik_params(), **kwargs)


def ik_pass_batch_checked(kin, q0, path, thetas, nullspace, phase, dt, params: IKParams | None = None,
                          **kwargs) -> IKResult:
    """:func:`ik_pass_batch` after :func:`check_ik_inputs` (eager; default params)."""
    q0, path, thetas, phase, dt = check_ik_inputs(kin, q0, path, thetas, nullspace, phase, dt, batched=True)
    return ik_pass_batch(kin, q0, path, thetas, nullspace, phase, dt, params or make_ik_params(), **kwargs)


def straight_path(start, goal, num_steps: int) -> np.ndarray:
    """(N, 3) straight line from ``start`` to ``goal`` with a smooth (minimum-jerk) time law."""
    start = as_finite_array("start", start, shape=(3,))
    goal = as_finite_array("goal", goal, shape=(3,))
    t = np.linspace(0.0, 1.0, integer("num_steps", num_steps, minimum=2))
    s = 10 * t**3 - 15 * t**4 + 6 * t**5
    return start + s[:, None] * (goal - start)
