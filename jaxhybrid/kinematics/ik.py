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
smallest eigenvalue of :math:`J J^T` is tested on J itself, :math:`\\|J^T u\\|^2 \\le`
:data:`FLAT_DIRECTION_TOL` :math:`\\|J\\|_F^2` (:math:`\\sigma \\lesssim 10^{-4}\\|J\\|_F`), and
:math:`\\max(\\|J\\|_F^2, \\epsilon^2)\\, u u^T` is added to :math:`J J^T`. A tilted planar arm then
steps exactly as the same arm in the x-y plane (undamped :math:`J^+` at good postures). A 3-D arm
with :math:`\\sigma_{min}` above that bound (0.1 mm for a 1-m arm) is damped exactly as before.
Limitation: at a posture where a 3-D arm's J is singular to within that bound (e.g. stretched
exactly) the direction is left out too -- the step is then the exact pseudo-inverse (no motion
along the lost direction), but ``min_sigma`` reports the task's remaining directions. By default the Cartesian increment is closed-loop,
:math:`\\xi_t - fk(q_{t-1})` (equal to eq. 6 when tracking is exact; it removes drift), and the
open-loop eq.-6 form is ``feedback=False``.

The step is computed as :math:`dq = v\\,dt + J^+ (r - J v\\,dt)` (:math:`= J^+ r + (I - J^+J) v\\,dt`),
with the 3x3 system solved in closed form (adjugate) and :math:`\\sigma_{min}` from the closed-form
eigenvalues of the symmetric :math:`J J^T`: no SVD, no projector matrix, only elementwise
arithmetic and sums over the joint axis, so a batch of rollouts can sit on the *last* axis
(:func:`ik_pass_batch`). Arrays are joint-major: ``J`` is (3, D, *B), ``q`` (D, *B); the program
has the same size for any number of joints (see :mod:`jaxhybrid.kinematics.chain`).

All functions are pure and un-jitted; the caller jits. Inputs are validated by the eager
``*_checked`` wrappers. An unreachable target is not an error: the pass runs and reports the final
error and the smallest singular value met.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxhybrid._validate import as_finite_array, in_range, integer, positive, scalar
from jaxhybrid.errors import InvalidInputError
from jaxhybrid.kinematics.chain import ChainKinematics, chain_frames, fk_jacobian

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
    big = float(np.finfo(np.float32).max)  # the IK runs in float32: 1e300 would become inf
    d = in_range("damping", scalar("damping", damping), 0.0, big)
    e = in_range("singular_threshold", scalar("singular_threshold", singular_threshold), 0.0, big, low_open=True)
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


def _gram(jac):
    """The 6 entries of the symmetric J J^T from ``jac`` (3, D, *B): sums over the joint axis."""
    s = lambda a, b: jnp.sum(jac[a] * jac[b], axis=0)  # noqa: E731
    return s(0, 0), s(0, 1), s(0, 2), s(1, 1), s(1, 2), s(2, 2)


def _sym3_min_eig(a00, a01, a02, a11, a12, a22):
    """Smallest eigenvalue of a symmetric 3x3 matrix (trigonometric closed form)."""
    q = (a00 + a11 + a22) / 3.0
    b00, b11, b22 = a00 - q, a11 - q, a22 - q
    p2 = b00 * b00 + b11 * b11 + b22 * b22 + 2.0 * (a01 * a01 + a02 * a02 + a12 * a12)
    p = jnp.sqrt(jnp.maximum(p2 / 6.0, 0.0))
    # (near-)repeated eigenvalues, e.g. a stretched planar arm whose left-out rows were filled with
    # its one remaining eigenvalue: p^3 underflows (float32) and det_b / p^3 would be 0/0. All three
    # eigenvalues are then q to within 1e-6 q, and r = 0 keeps the formula finite.
    degenerate = p <= 1e-6 * jnp.maximum(jnp.abs(q), _TINY)
    p_safe = jnp.where(degenerate, 1.0, p)
    det_b = (b00 * (b11 * b22 - a12 * a12) - a01 * (a01 * b22 - a12 * a02) + a02 * (a01 * a12 - b11 * a02))
    r = jnp.where(degenerate, 0.0, jnp.clip(det_b / (2.0 * p_safe * p_safe * p_safe), -1.0, 1.0))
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


def _flat_norm2(rows, u):
    """:math:`\\|J^T u\\|^2` for rows (3, D, *B) (or 3 lists of D entries, the Pallas kernel's form)."""
    if isinstance(rows, (list, tuple)):
        g = [u[0] * x + u[1] * y + u[2] * z for x, y, z in zip(rows[0], rows[1], rows[2])]
        return _lsum([x * x for x in g])
    g = u[0][None] * rows[0] + u[1][None] * rows[1] + u[2][None] * rows[2]
    return jnp.sum(g * g, axis=0)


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

    ``rows``: J as a (3, D, *B) array (or 3 lists of D entries).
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
    s = _flat_norm2(rows, u)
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


def _dls_step(jac, r, v, dt, params: IKParams):
    """dq = v dt + J^+ (r - J v dt), sigma_min and the damping lambda^2 used.

    ``jac`` (3, D, *B), ``r`` (3, *B), ``v`` (D, *B); returns ``dq`` (D, *B) and (*B) entries.
    """
    vdt = v * dt
    w = r - jnp.sum(jac * vdt[None], axis=1)
    a00, a01, a02, a11, a12, a22 = gram = _task_gram(_gram(jac), jac, params)
    sigma, lam2 = _sigma_and_lambda2(gram, params)
    (c00, c01, c02, c11, c12, c22), det = _sym3_adjugate(a00 + lam2, a01, a02, a11 + lam2, a12, a22 + lam2)
    inv_det = 1.0 / det
    y0 = (c00 * w[0] + c01 * w[1] + c02 * w[2]) * inv_det
    y1 = (c01 * w[0] + c11 * w[1] + c12 * w[2]) * inv_det
    y2 = (c02 * w[0] + c12 * w[1] + c22 * w[2]) * inv_det
    dq = vdt + jac[0] * y0[None] + jac[1] * y1[None] + jac[2] * y2[None]
    return dq, sigma, lam2


#: Clamp-and-resolve passes of :func:`limited_step` (each pass can fix more joints at their limit).
LIMIT_PASSES = 3


def limited_step(jac, r, v, dt, params: IKParams, q, lower, upper, passes: int = LIMIT_PASSES):
    """:func:`_dls_step` with the joint limits enforced (clamp and re-solve), the task kept where the
    other joints can.

    A joint whose step would cross a limit is stopped at the limit; the task residual it leaves,
    ``r - J_S dq_S``, is re-solved by the damped least squares of the remaining joints (their columns
    only, their null-space velocity only); repeated ``passes`` times, since the re-solve can push
    another joint over. A final clip guarantees every joint within its limits; whatever task error
    is left is seen, and corrected, by the next closed-loop step. This is the saturation in the null
    space of Flacco, De Luca and Khatib (ICRA 2012) without its task scaling: the closed-loop IK of
    the next step takes the place of the scaled task. With no joint at a limit it is :func:`_dls_step`.

    The solves are one ``lax.fori_loop`` (1 + ``passes`` iterations, the first the unconstrained
    step), so the traced program holds a single damped least-squares solve.

    Args:
        jac: (3, D, *B) Jacobian rows; ``r`` (3, *B), ``v`` (D, *B), ``dt`` and ``params`` as in
            :func:`_dls_step`.
        q: (D, *B) the state.
        lower: (D,) lower limits (-inf where unlimited); ``upper`` (D,) the upper ones.

    Returns:
        ``(dq, sigma, lam2)``: the step (D, *B) with ``lower <= q + dq <= upper``, and the unconstrained
        step's sigma_min and damping.
    """
    zero = jnp.zeros(q.shape[1:], q.dtype)

    def solve(rows, r_free, v_free):
        dq, sigma, lam2 = _dls_step(rows, r_free, v_free, dt, params)
        return dq, (sigma, lam2)

    dq, (sigma, lam2) = clamp_and_resolve(solve, jac, r, v, q, lower, upper, (zero, zero), passes)
    return dq, sigma, lam2


def clamp_and_resolve(solve, rows, r, v, q, lower, upper, aux0, passes: int = LIMIT_PASSES):
    """The clamp-and-re-solve loop of :func:`limited_step`, for any task of joint-major ``rows``.

    ``solve(rows, r, v) -> (dq, aux)`` is the unconstrained step (rows (n, D, *B), residual (n, *B),
    null-space velocity (D, *B)); it is called with the held joints' columns and velocities zeroed and
    the residual they leave. ``aux0`` has the structure of ``aux``; the ``aux`` of the first
    (unconstrained) pass is returned. One ``lax.fori_loop`` of 1 + ``passes`` solves, then a clip.

    Returns:
        ``(dq, aux)`` with ``lower <= q + dq <= upper``.
    """
    shape = (-1,) + (1,) * (q.ndim - 1)
    lo = jnp.asarray(lower, q.dtype).reshape(shape) - q
    hi = jnp.asarray(upper, q.dtype).reshape(shape) - q

    def body(i, carry):
        fixed, dq_fixed, dq, aux = carry
        over = (dq < lo) | (dq > hi)
        dq_fixed = jnp.where(fixed, dq_fixed, jnp.where(over, jnp.clip(dq, lo, hi), 0.0))
        fixed = fixed | over
        free = (~fixed).astype(dq.dtype)
        dq_free, aux_new = solve(rows * free[None], r - jnp.sum(rows * dq_fixed[None], axis=1), v * free)
        aux = jax.tree.map(lambda a, b: jnp.where(i == 0, a, b), aux_new, aux)
        return fixed, dq_fixed, jnp.where(fixed, dq_fixed, dq_free), aux

    zero = jnp.zeros(q.shape, q.dtype)
    _, _, dq, aux = jax.lax.fori_loop(0, 1 + passes, body, (jnp.zeros(q.shape, bool), zero, zero, aux0))
    return jnp.clip(dq, lo, hi), aux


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
    a00, a01, a02, a11, a12, a22 = gram = _task_gram(_gram(jac), jac, params)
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
    _, jac = kin.fk_and_jacobian(q)
    dq, sigma, _ = _dls_step(jac, dxi, null_velocity, dt, params)
    return dq, sigma


def ik_increments(kin: ChainKinematics, q: jax.Array, dxi: jax.Array, null_velocity: jax.Array, dt,
                  params: IKParams) -> tuple[jax.Array, jax.Array]:
    """:func:`ik_increment` for M states at once on the chain backend: q (M, D), dxi (M, 3),
    null_velocity (M, D) -> dq (M, D), sigma (M,).

    Computed joint-major with the M states on the last axis (one chain walk for all of them).
    """
    dtype = jnp.result_type(q, dxi)
    q_t = q.astype(dtype).T
    _, jac = fk_jacobian(kin, q_t)
    dq, sigma, _ = _dls_step(jac, dxi.astype(dtype).T, null_velocity.astype(dtype).T, dt, params)
    return dq.T, sigma


def _violation(q, lower, upper):
    """Largest distance beyond a joint limit of joint-major ``q`` (D, *B)."""
    nb = q.ndim - 1
    lower = jnp.asarray(lower, dtype=q.dtype).reshape((-1,) + (1,) * nb)
    upper = jnp.asarray(upper, dtype=q.dtype).reshape((-1,) + (1,) * nb)
    return jnp.max(jnp.maximum(jnp.maximum(lower - q, q - upper), 0.0), axis=0)


def ik_pass(kin, q0, path, theta, nullspace, phase, dt, params: IKParams, *, feedback: bool = True,
            store_trajectory: bool = True, enforce_limits: bool = False) -> IKResult:
    """Follow a Cartesian path with eq.-6 IK and null-space motion ``nullspace.velocity(theta, s, q)``.

    Step n = 1..N-1 moves q[n-1] -> q[n] towards ``path[n]`` with null-space velocity evaluated at
    phase ``phase[n]`` and state q[n-1]. One ``lax.scan``; vmappable over theta, q0 and path.

    Args:
        kin: kinematics backend (chain or MJX).
        q0: (D,) start joints (``fk(q0)`` should be ``path[0]``).
        path: (N,3) Cartesian path, ``path[0]`` the start hand position.
        theta: (P,) null-space parameters, P = ``nullspace.num_params``.
        nullspace: parameterisation (static), e.g. :class:`~jaxhybrid.kinematics.nullspace.ConstantVelocity`.
        phase: (N,) DMP phase per step.
        dt: () :math:`\\delta_t`.
        params: :class:`IKParams`.
        feedback: closed-loop increments ``path[n] - fk(q[n-1])`` (default) or eq. 6's
            ``path[n] - path[n-1]``.
        store_trajectory: keep ``q`` (N, D); else ``q`` is ``None``.
        enforce_limits: keep every joint within ``kin.lower``/``kin.upper`` (:func:`limited_step`);
            ``False`` (the paper's eq. 6) only reports ``max_limit_violation``.

    Returns:
        :class:`IKResult`.
    """
    q0, path, phase = jnp.asarray(q0), jnp.asarray(path), jnp.asarray(phase)
    dtype = jnp.result_type(q0, path)
    q0, path = q0.astype(dtype), path.astype(dtype)

    def step(carry, xs):
        q, min_sigma, max_err2, max_viol, max_lam2 = carry
        target, prev_target, s = xs
        pos, jac = kin.fk_and_jacobian(q)
        err = pos - prev_target
        r = target - pos if feedback else target - prev_target
        v = nullspace.velocity(theta, s, q).astype(dtype)
        if enforce_limits:
            dq, sigma, lam2 = limited_step(jac, r, v, dt, params, q, kin.lower, kin.upper)
        else:
            dq, sigma, lam2 = _dls_step(jac, r, v, dt, params)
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


def ik_pass_batch(kin, q0, path, thetas, nullspace, phase, dt, params: IKParams, *,
                  feedback: bool = True) -> IKResult:
    """:func:`ik_pass` for H rollouts at once (no trajectory stored), same results as its vmap.

    With a :class:`~jaxhybrid.kinematics.chain.ChainKinematics` the batch sits on the last axis inside
    (joint-major (D, H) blocks, fastest on CPU and GPU); other backends fall back to ``vmap``.
    Pass ``kin`` through ``jax.jit`` as an argument: robots of the same joint layout then share
    the compiled program.

    Args:
        kin, nullspace, phase, dt, params, feedback: as in :func:`ik_pass`.
        q0: (D,) shared or (H, D) per-rollout start joints.
        path: (N, 3) shared or (H, N, 3) per-rollout paths.
        thetas: (H, P) null-space parameters.

    Returns:
        :class:`IKResult` with leading axis H and ``q = None``.
    """
    if getattr(kin, "backend", None) == "pallas":  # jaxhybrid.kinematics.pallas.PallasKinematics: the single-kernel rollout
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
    lower, upper = kin.lower, kin.upper

    def step(carry, xs):
        q, min_sigma, max_err2, max_viol, max_lam2 = carry
        target, prev_target, s = xs
        pos, jac = fk_jacobian(kin, q)
        err2 = jnp.sum((pos - _col(prev_target)) ** 2, axis=0)
        r = (_col(target) - pos) if feedback else jnp.broadcast_to(_col(target - prev_target), pos.shape)
        v = velocity(theta_t, s, q).astype(dtype)
        dq, sigma, lam2 = _dls_step(jac, r, v, dt, params)
        q_new = q + dq
        carry = (q_new, jnp.minimum(min_sigma, sigma), jnp.maximum(max_err2, err2),
                 jnp.maximum(max_viol, _violation(q_new, lower, upper)), jnp.maximum(max_lam2, lam2))
        return carry, None

    init = (q, jnp.full((num,), jnp.inf, dtype), jnp.zeros((num,), dtype), _violation(q, lower, upper),
            jnp.zeros((num,), dtype))
    (q, min_sigma, max_err2, max_viol, max_lam2), _ = jax.lax.scan(step, init, (path_t[1:], path_t[:-1], phase[1:]))
    ee = chain_frames(kin, q).ee_pos.T  # (H, 3)
    goal = path[:, -1] if path.ndim == 3 else path[-1][None, :]
    final_err2 = jnp.sum((ee - goal) ** 2, axis=-1)
    return IKResult(q_final=q.T, q=None, ee_final=ee, final_error=jnp.sqrt(final_err2),
                    max_error=jnp.sqrt(jnp.maximum(max_err2, final_err2)), min_sigma=min_sigma,
                    max_limit_violation=max_viol, max_damping=jnp.sqrt(max_lam2))


def _col(x):
    """A (3,) target against (3, H) entries, or a (3, H) target as it is."""
    return x[:, None] if x.ndim == 1 else x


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
