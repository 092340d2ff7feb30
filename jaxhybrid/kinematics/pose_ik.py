"""6-D (position + orientation) differential IK with null-space exploration (eq. 6 on the full pose).

.. math:: q_t = q_{t-1} + J_W^+\\, W r_t + (I - J_W^+ J_W)\\, N(\\theta)\\, \\delta_t,\\qquad
          J_W = W J,\\ W = \\mathrm{diag}(1, 1, 1, w, w, w)

with :math:`J` the (6, D) geometric Jacobian (:mod:`jaxhybrid.kinematics.pose`) and the residual
:math:`r_t = (p^*_t - p(q_{t-1}),\\ \\log(q^*_t\\, \\bar q(q_{t-1})))`: the position error and the
**orientation error as the quaternion log** (the world-frame rotation vector taking the current hand
orientation to the target; :func:`jaxhybrid.primitives.quaternion.quat_error`), closed-loop as in
:func:`jaxhybrid.kinematics.ik.ik_pass` (``feedback=False`` gives eq. 6's open-loop increments). The weight
:math:`w` (``orientation_weight``, m/rad) says how many metres of position error one radian of
orientation error counts as. The damped pseudo-inverse is the one of :mod:`jaxhybrid.kinematics.ik`,
:math:`J_W^+ = J_W^T (J_W J_W^T + \\lambda^2 I)^{-1}` with damping only near singularities,
:math:`\\lambda^2 = (1 - (\\sigma_{min}/\\epsilon)^2)\\lambda_{max}^2` if :math:`\\sigma_{min} < \\epsilon`,
and rows of :math:`J_W` that are numerically zero (e.g. all rotational rows at ``w = 0``) are left out
of the task exactly as there (:data:`jaxhybrid.kinematics.ik.ZERO_ROW_TOL`).

How it differs from the 3-row fast path in :mod:`jaxhybrid.kinematics.ik` (which stays the path of
position-only tasks):

* the 6x6 system is solved by an elementwise Cholesky factorisation instead of the 3x3 adjugate;
* :math:`\\sigma_{min}` has no closed form for a 6x6 matrix: it is estimated by inverse iteration
  on :math:`J_W J_W^T`, warm-started from the previous step's vector (``PoseIKConfig.num_power_iter``
  iterations per step, Rayleigh quotient). The estimate is never below the true value and is
  accurate along smooth paths (tested against ``numpy.linalg.eigvalsh``); the damping follows it.

With ``orientation_weight = 0`` the pass is the position-only pass: a test holds it equal to
:func:`jaxhybrid.kinematics.ik.ik_pass` on COMAN, so the two cannot drift apart.

An orientation task needs 6 DoF: fewer is an error (:func:`check_pose_ik_inputs`), exactly 6 is a
:class:`NoNullSpaceWarning` (the null-space term has nothing left to move).

Every step is joint-major array arithmetic (the 6x6 factorisation on its 21 entries), so
:func:`pose_ik_pass_batch` keeps the H rollouts on the last axis like
:func:`jaxhybrid.kinematics.ik.ik_pass_batch`, and the program has the same size for any number of joints. All functions are pure and
un-jitted; the caller jits.
"""

from __future__ import annotations

import dataclasses
import warnings
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxhybrid._validate import as_finite_array, integer, positive, scalar
from jaxhybrid.errors import InvalidInputError, JaxHybridWarning
from jaxhybrid.kinematics.ik import LIMIT_PASSES, ZERO_ROW_TOL, _violation as _joint_violation, clamp_and_resolve
from jaxhybrid.kinematics.pose import PoseKinematics, fk_pose_jacobian, pose_frames, pose_jacobian_from_frames
from jaxhybrid.primitives.quaternion import check_quaternion, matrix_entries_to_quat, quat_log_entries, quat_multiply_entries

_TINY = 1e-30
#: The inverse iteration for sigma_min runs on J J^T + ((_SHIFT_FRACTION * epsilon)^2 + 16 eps tr) I
#: (eps: the float type's machine epsilon), which stays factorisable at an exact singularity.
_SHIFT_FRACTION = 1e-3


class NoNullSpaceWarning(JaxHybridWarning):
    """A full-pose task on a 6-DoF robot: the task uses every joint, no null space is left to explore."""


class PoseIKParams(NamedTuple):
    """Traced hyper-parameters of the 6-D IK.

    Attributes:
        damping: () :math:`\\lambda_{max}`, the damping at an exact singularity.
        singular_threshold: () :math:`\\epsilon`: damping acts when :math:`\\sigma_{min}(J_W) < \\epsilon`.
        orientation_weight: () :math:`w` (m/rad), the weight of the rotational rows; 0 gives the
            position-only task.
    """

    damping: jax.Array
    singular_threshold: jax.Array
    orientation_weight: jax.Array


def make_pose_ik_params(damping: float = 0.05, singular_threshold: float = 0.04,
                        orientation_weight: float = 0.5) -> PoseIKParams:
    """Validated :class:`PoseIKParams` (eager); damping defaults as :func:`jaxhybrid.kinematics.ik.make_ik_params`.

    The default ``orientation_weight = 0.5`` m/rad makes the rotational rows (of size ~1 per joint)
    comparable with the position rows of an arm of ~0.5 m reach.

    Examples:
        >>> round(make_pose_ik_params(orientation_weight=0.2).orientation_weight.item(), 6)
        0.2
    """
    d = positive("damping", scalar("damping", damping), allow_zero=True)
    e = positive("singular_threshold", scalar("singular_threshold", singular_threshold))
    w = positive("orientation_weight", scalar("orientation_weight", orientation_weight), allow_zero=True)
    f = jnp.result_type(float)
    return PoseIKParams(jnp.asarray(d, f), jnp.asarray(e, f), jnp.asarray(w, f))


@dataclasses.dataclass(frozen=True)
class PoseIKConfig:
    """Static settings of the 6-D pass.

    Attributes:
        num_power_iter: inverse-iteration steps per IK step for :math:`\\sigma_{min}` (>= 1).
        feedback: closed-loop residuals (default) or eq. 6's open-loop increments.
        enforce_limits: keep every joint within the chain's limits (:func:`limited_pose_step`).
    """

    num_power_iter: int = 1
    feedback: bool = True
    enforce_limits: bool = False

    def __post_init__(self):
        object.__setattr__(self, "num_power_iter", integer("num_power_iter", self.num_power_iter, minimum=1))
        for name in ("feedback", "enforce_limits"):
            if not isinstance(getattr(self, name), bool):
                raise InvalidInputError(name, f"must be a bool, got {getattr(self, name)!r}")


class PoseIKResult(NamedTuple):
    """Outcome of a 6-D IK pass (leading axis H on every field for :func:`pose_ik_pass_batch`).

    Attributes:
        q_final: (D,) joints after the last step.
        q: (N, D) joint trajectory with ``q[0] = q0`` (``None`` when not stored).
        ee_final: (3,) hand position at ``q_final``.
        quat_final: (4,) hand orientation (wxyz, w >= 0) at ``q_final``.
        final_error: () position error at the end (m).
        final_angle_error: () orientation error at the end (rad).
        max_error: () largest position error over the states q[0..N-1] (m).
        max_angle_error: () largest orientation error over the same states (rad).
        min_sigma: () smallest estimated :math:`\\sigma_{min}(J_W)` met.
        max_limit_violation: () largest excursion beyond a joint limit (0 if none).
        max_damping: () largest :math:`\\lambda` applied.
    """

    q_final: jax.Array
    q: Any
    ee_final: jax.Array
    quat_final: jax.Array
    final_error: jax.Array
    final_angle_error: jax.Array
    max_error: jax.Array
    max_angle_error: jax.Array
    min_sigma: jax.Array
    max_limit_violation: jax.Array
    max_damping: jax.Array


# ---------------------------------------------------------------- elementwise linear algebra


def _lsum(terms):
    out = terms[0]
    for t in terms[1:]:
        out = out + t
    return out


def _cholesky(a):
    """Lower Cholesky factor (nested lists) of a symmetric matrix given as ``a[i][j]``, i >= j used."""
    n = len(a)
    low = [[None] * n for _ in range(n)]
    for j in range(n):
        diag = a[j][j] - _lsum([low[j][k] * low[j][k] for k in range(j)]) if j else a[j][j]
        low[j][j] = jnp.sqrt(jnp.maximum(diag, _TINY))
        inv = 1.0 / low[j][j]
        for i in range(j + 1, n):
            off = a[i][j] - _lsum([low[i][k] * low[j][k] for k in range(j)]) if j else a[i][j]
            low[i][j] = off * inv
    return low


def _cho_solve(low, b):
    """Solve (L L^T) x = b for the factor of :func:`_cholesky`; b and x as lists of entries."""
    n = len(b)
    y = [None] * n
    for i in range(n):
        y[i] = ((b[i] - _lsum([low[i][k] * y[k] for k in range(i)])) if i else b[i]) / low[i][i]
    x = [None] * n
    for i in reversed(range(n)):
        x[i] = ((y[i] - _lsum([low[k][i] * x[k] for k in range(i + 1, n)])) if i < n - 1 else y[i]) / low[i][i]
    return x


def _gram_filled(rows, params):
    """(J_W J_W^T) as nested lists of entries with numerically zero rows left out (as in jaxhybrid.kinematics.ik).

    ``rows``: (n, D, *B); the Gram matrix is one sum over the joint axis.
    """
    n = rows.shape[0]
    full = jnp.sum(rows[:, None] * rows[None, :], axis=2)
    g = [[full[i, j] for j in range(n)] for i in range(n)]
    total = _lsum([g[i][i] for i in range(n)])
    zero = [(g[i][i] <= ZERO_ROW_TOL * total) & (total > 0) for i in range(n)]
    fill = jnp.maximum(total, params.singular_threshold ** 2)
    out = [[None] * n for _ in range(n)]
    for i in range(n):
        for j in range(n):
            out[i][j] = jnp.where(zero[i], fill, g[i][i]) if i == j else jnp.where(zero[i] | zero[j], 0.0, g[i][j])
    return out


def _min_eig_estimate(gram, u, num_iter: int, shift):
    """Inverse iteration from ``u``: (Rayleigh-quotient estimate of the smallest eigenvalue, new u).

    The iteration runs on ``gram + shift I`` (same eigenvectors; keeps the factorisation finite at
    an exact singularity, where float32 pivots would underflow), the quotient on ``gram`` itself.
    """
    n = len(u)
    low = _cholesky([[gram[i][j] + shift if i == j else gram[i][j] for j in range(n)] for i in range(n)])

    def iterate(u):
        z = _cho_solve(low, u)
        inv_norm = jax.lax.rsqrt(jnp.maximum(_lsum([x * x for x in z]), _TINY))
        return [x * inv_norm for x in z]

    if num_iter == 1:
        u = iterate(u)
    else:  # a loop, not an unrolled chain: the program does not grow with the iteration count
        u = jax.lax.fori_loop(0, num_iter, lambda _, u: iterate(u), list(u))
    au = [_lsum([gram[i][j] * u[j] for j in range(n)]) for i in range(n)]
    return jnp.maximum(_lsum([a * b for a, b in zip(au, u)]), 0.0), u


def pose_dls_step(rows, r, v, dt, params: PoseIKParams, u, num_power_iter: int = 1):
    """One damped least-squares step of the weighted 6-row task, joint-major arrays.

    ``dq = v dt + J_W^+ (r_W - J_W v dt)`` (:math:`= J_W^+ r_W + (I - J_W^+ J_W) v\\,dt`).

    Args:
        rows: (6, D, *B) the *weighted* Jacobian :math:`J_W`.
        r: (6, *B) the weighted residual :math:`W r`.
        v: (D, *B) the null-space joint velocity.
        dt: () step length.
        params: :class:`PoseIKParams`.
        u: 6 entries, the warm-start vector of the inverse iteration.
        num_power_iter: static number of inverse-iteration steps.

    Returns:
        ``(dq, sigma, lam2, u)``: (D, *B), the estimated :math:`\\sigma_{min}`, the damping
        :math:`\\lambda^2` used, and the new iteration vector.
    """
    vdt = v * dt
    w_arr = r - jnp.sum(rows * vdt[None], axis=1)
    w = [w_arr[k] for k in range(6)]
    gram = _gram_filled(rows, params)
    trace = _lsum([gram[i][i] for i in range(6)])
    eps = float(jnp.finfo(jnp.result_type(trace)).eps)
    shift = (_SHIFT_FRACTION * params.singular_threshold) ** 2 + 16.0 * eps * trace
    eig, u = _min_eig_estimate(gram, u, num_power_iter, shift)
    sigma = jnp.sqrt(jnp.maximum(eig, _TINY))
    ratio = sigma / params.singular_threshold
    lam2 = jnp.where(sigma < params.singular_threshold, (1.0 - ratio * ratio) * params.damping ** 2, 0.0)
    damped = [[gram[i][j] + lam2 if i == j else gram[i][j] for j in range(6)] for i in range(6)]
    low_d = _cholesky(damped)
    y = _cho_solve(low_d, w)
    dq = vdt + jnp.sum(rows * jnp.stack(y)[:, None], axis=0)
    return dq, sigma, lam2, u


def limited_pose_step(rows, r, v, dt, params: PoseIKParams, u, q, lower, upper, num_power_iter: int = 1,
                      passes: int = LIMIT_PASSES):
    """:func:`pose_dls_step` with the joint limits enforced: the 6-row form of
    :func:`jaxhybrid.kinematics.ik.limited_step` (a joint whose step would cross a limit is stopped there,
    the weighted task residual it leaves is re-solved by the others, ``passes`` times, one
    ``lax.fori_loop``, then a clip). With no joint at a limit it is :func:`pose_dls_step`.

    Args:
        rows, r, v, dt, params, u, num_power_iter: as in :func:`pose_dls_step`.
        q: (D, *B) the state; ``lower``/``upper`` (D,) the limits (-inf/inf where unlimited).

    Returns:
        ``(dq, sigma, lam2, u)`` of :func:`pose_dls_step`, with ``lower <= q + dq <= upper``; sigma, the
        damping and the new iteration vector are the unconstrained step's.
    """
    batch = q.shape[1:]
    zero = jnp.zeros(batch, q.dtype)

    def solve(rows_free, r_free, v_free):
        dq, sigma, lam2, u_new = pose_dls_step(rows_free, r_free, v_free, dt, params, u, num_power_iter)
        return dq, (sigma, lam2, u_new)

    aux0 = (zero, zero, [jnp.broadcast_to(x, batch).astype(q.dtype) for x in u])
    dq, (sigma, lam2, u) = clamp_and_resolve(solve, rows, r, v, q, lower, upper, aux0, passes)
    return dq, sigma, lam2, u


# ---------------------------------------------------------------- the pass


def _hand_quat(rot):
    return matrix_entries_to_quat(rot)


def _violation(pkin, q):
    return _joint_violation(q, pkin.chain.lower, pkin.chain.upper)


def _check_dofs_traced(pkin: PoseKinematics):
    if pkin.num_dofs < 6:
        raise InvalidInputError("kin", f"an orientation goal needs at least 6 DoF (3 position + 3 orientation), "
                                       f"this robot has {pkin.num_dofs}; use the position-only jaxhybrid.kinematics.ik.ik_pass")


def _pass_core(pkin, q0, path_t, quats_t, phase, velocity_fn, dt, params, config, batch_shape, dtype,
               store_trajectory):
    """The scan shared by the single and the batched pass; entries have shape ``batch_shape``.

    The chain's frames (:func:`~jaxhybrid.kinematics.pose.pose_frames`) at the current joints
    travel in the scan carry: each step computes them once, for the next step. Computed inside the
    step instead, XLA:CPU fused the cheap chain arithmetic into every one of their ~150 consumers
    (the Gram entries, the Cholesky pivots, the residual), which doubled the step's arithmetic (measured
    on the Sawyer: 46k fused operations per step against 19k this way).

    ``path_t``: (N, 3[, H]) and ``quats_t``: (N, 4[, H]) with the batch (if any) on the last axis.
    """
    weight = params.orientation_weight.astype(dtype)
    row_weight = jnp.stack([jnp.ones((), dtype)] * 3 + [weight] * 3)

    def entries(x):  # (K, *batch) array -> K entries of the batch shape
        return [jnp.broadcast_to(x[k], batch_shape) for k in range(x.shape[0])]

    def sin2_half_angle(target_q, cur_q):  # |vec(target * conj(cur))|^2 = sin^2(angle / 2)
        conj = [cur_q[0], -cur_q[1], -cur_q[2], -cur_q[3]]
        d = quat_multiply_entries(target_q, conj)
        return d[1] * d[1] + d[2] * d[2] + d[3] * d[3]

    def step(carry, xs):
        q, frames, u, min_sigma, max_err2, max_sin2, max_viol, max_lam2 = carry
        target, prev_target, target_q, prev_target_q, s = xs
        pos = entries(frames.pos)
        rot = [entries(frames.rot[r]) for r in range(3)]
        jac = pose_jacobian_from_frames(pkin, frames)
        cur_q = _hand_quat(rot)
        err2 = _lsum([(pos[k] - prev_target[k]) ** 2 for k in range(3)])
        sin2 = sin2_half_angle([prev_target_q[k] for k in range(4)], cur_q)
        if config.feedback:
            r_pos = [target[k] - pos[k] for k in range(3)]
            conj = [cur_q[0], -cur_q[1], -cur_q[2], -cur_q[3]]
        else:
            r_pos = [jnp.broadcast_to(target[k] - prev_target[k], batch_shape) for k in range(3)]
            conj = [prev_target_q[0], -prev_target_q[1], -prev_target_q[2], -prev_target_q[3]]
        r_rot = quat_log_entries(quat_multiply_entries([target_q[k] for k in range(4)], conj))
        nb = len(batch_shape)
        rows = jac * row_weight.reshape((6,) + (1,) * (nb + 1))
        r = jnp.stack(r_pos + [jnp.broadcast_to(x * weight, batch_shape) for x in r_rot])
        v = velocity_fn(s, q)
        if config.enforce_limits:
            dq, sigma, lam2, u = limited_pose_step(rows, r, v, dt, params, u, q, pkin.chain.lower, pkin.chain.upper,
                                                   config.num_power_iter)
        else:
            dq, sigma, lam2, u = pose_dls_step(rows, r, v, dt, params, u, config.num_power_iter)
        q_new = q + dq
        carry = (q_new, pose_frames(pkin, q_new), u, jnp.minimum(min_sigma, sigma), jnp.maximum(max_err2, err2),
                 jnp.maximum(max_sin2, sin2), jnp.maximum(max_viol, _violation(pkin, q_new)),
                 jnp.maximum(max_lam2, lam2))
        return carry, (q_new if store_trajectory else None)

    u0 = [jnp.full(batch_shape, 1.0 / np.sqrt(6.0), dtype) for _ in range(6)]
    init = (q0, pose_frames(pkin, q0), u0, jnp.full(batch_shape, jnp.inf, dtype), jnp.zeros(batch_shape, dtype),
            jnp.zeros(batch_shape, dtype), _violation(pkin, q0), jnp.zeros(batch_shape, dtype))
    xs = (path_t[1:], path_t[:-1], quats_t[1:], quats_t[:-1], phase[1:])
    (q, frames, _, min_sigma, max_err2, max_sin2, max_viol, max_lam2), hist = jax.lax.scan(step, init, xs)
    pos, rot = entries(frames.pos), [entries(frames.rot[r]) for r in range(3)]
    quat = _hand_quat(rot)
    sign = jnp.where(quat[0] < 0, -1.0, 1.0)
    quat = [x * sign for x in quat]
    final_err2 = _lsum([(pos[k] - path_t[-1][k]) ** 2 for k in range(3)])
    final_sin2 = sin2_half_angle([quats_t[-1][k] for k in range(4)], quat)
    angle = lambda s2: 2.0 * jnp.arcsin(jnp.sqrt(jnp.clip(s2, 0.0, 1.0)))  # noqa: E731
    return dict(q=q, hist=hist, pos=pos, quat=quat, final_error=jnp.sqrt(final_err2),
                final_angle_error=angle(final_sin2), max_error=jnp.sqrt(jnp.maximum(max_err2, final_err2)),
                max_angle_error=angle(jnp.maximum(max_sin2, final_sin2)), min_sigma=min_sigma,
                max_limit_violation=max_viol, max_damping=jnp.sqrt(max_lam2))


def pose_ik_pass(pkin: PoseKinematics, q0, path, quats, theta, nullspace, phase, dt, params: PoseIKParams,
                 config: PoseIKConfig = PoseIKConfig(), *, store_trajectory: bool = True) -> PoseIKResult:
    """Follow a Cartesian pose path (positions and wxyz orientations) with the 6-D IK.

    Step n = 1..N-1 moves q[n-1] -> q[n] towards ``(path[n], quats[n])`` with null-space velocity
    ``nullspace.velocity(theta, phase[n], q[n-1])``, as :func:`jaxhybrid.kinematics.ik.ik_pass`. One
    ``lax.scan``; vmappable over theta, q0, path and quats.

    Args:
        pkin: :class:`~jaxhybrid.kinematics.pose.PoseKinematics` with at least 6 DoF.
        q0: (D,) start joints.
        path: (N, 3) hand positions.
        quats: (N, 4) hand orientations, wxyz (their signs do not matter).
        theta: (P,) null-space parameters.
        nullspace: a parameterisation of :mod:`jaxhybrid.kinematics.nullspace` (static).
        phase: (N,) DMP phase per step.
        dt: () step length.
        params: :class:`PoseIKParams`.
        config: static :class:`PoseIKConfig`.
        store_trajectory: keep ``q`` (N, D).

    Returns:
        :class:`PoseIKResult`.
    """
    _check_dofs_traced(pkin)
    q0, path, quats, phase = jnp.asarray(q0), jnp.asarray(path), jnp.asarray(quats), jnp.asarray(phase)
    dtype = jnp.result_type(q0, path, quats)
    q0, path, quats = q0.astype(dtype), path.astype(dtype), quats.astype(dtype)
    velocity_fn = lambda s, q: nullspace.velocity(theta, s, q).astype(dtype)  # noqa: E731
    out = _pass_core(pkin, q0, path, quats, phase, velocity_fn, dt, params, config, (), dtype, store_trajectory)
    traj = jnp.concatenate([q0[None], out["hist"]], axis=0) if store_trajectory else None
    return PoseIKResult(q_final=out["q"], q=traj, ee_final=jnp.stack(out["pos"]),
                        quat_final=jnp.stack(out["quat"]), final_error=out["final_error"],
                        final_angle_error=out["final_angle_error"], max_error=out["max_error"],
                        max_angle_error=out["max_angle_error"], min_sigma=out["min_sigma"],
                        max_limit_violation=out["max_limit_violation"], max_damping=out["max_damping"])


def pose_ik_pass_batch(pkin: PoseKinematics, q0, path, quats, thetas, nullspace, phase, dt, params: PoseIKParams,
                       config: PoseIKConfig = PoseIKConfig()) -> PoseIKResult:
    """:func:`pose_ik_pass` for H rollouts at once, batch on the last axis inside (no trajectory).

    Same layout as :func:`jaxhybrid.kinematics.ik.ik_pass_batch`; close over ``pkin`` for the fastest code.

    Args:
        q0: (D,) shared or (H, D) per-rollout start joints.
        path: (N, 3) shared or (H, N, 3) per-rollout positions.
        quats: (N, 4) shared or (H, N, 4) per-rollout orientations (wxyz).
        thetas: (H, P) null-space parameters.
        Others: as in :func:`pose_ik_pass`.

    Returns:
        :class:`PoseIKResult` with leading axis H and ``q = None``.
    """
    _check_dofs_traced(pkin)
    thetas, q0, path, quats, phase = (jnp.asarray(a) for a in (thetas, q0, path, quats, phase))
    if thetas.ndim != 2:
        raise InvalidInputError("thetas", f"expected shape (H, P), got {thetas.shape}")
    num = thetas.shape[0]
    dtype = jnp.result_type(q0, path, quats)
    q = (q0.T if q0.ndim == 2 else jnp.broadcast_to(q0[:, None], (q0.shape[0], num))).astype(dtype)
    path_t = (jnp.transpose(path, (1, 2, 0)) if path.ndim == 3 else path).astype(dtype)
    quats_t = (jnp.transpose(quats, (1, 2, 0)) if quats.ndim == 3 else quats).astype(dtype)
    theta_t = thetas.T.astype(dtype)
    velocity = jax.vmap(nullspace.velocity, in_axes=(1, None, 1), out_axes=1)
    velocity_fn = lambda s, q: velocity(theta_t, s, q).astype(dtype)  # noqa: E731
    out = _pass_core(pkin, q, path_t, quats_t, phase, velocity_fn, dt, params, config, (num,), dtype, False)
    return PoseIKResult(q_final=out["q"].T, q=None, ee_final=jnp.stack(out["pos"], axis=-1),
                        quat_final=jnp.stack(out["quat"], axis=-1), final_error=out["final_error"],
                        final_angle_error=out["final_angle_error"], max_error=out["max_error"],
                        max_angle_error=out["max_angle_error"], min_sigma=out["min_sigma"],
                        max_limit_violation=out["max_limit_violation"], max_damping=out["max_damping"])


def pose_ik_increments(pkin: PoseKinematics, q_prev, r_pos, r_rot, null_vel, dt, params: PoseIKParams,
                       num_power_iter: int = 8) -> tuple[jax.Array, jax.Array]:
    """The 6-D IK increments of K independent states at once (the cost's eq.-8 IK steps).

    The full-pose counterpart of :func:`jaxhybrid.kinematics.ik.ik_increments`: for each state k,

    .. math:: dq_k = J_W^+ W r_k + (I - J_W^+ J_W)\\, v_k\\, \\delta_t,\\qquad J_W = W J(q_k),\\quad
              W = \\mathrm{diag}(1, 1, 1, w, w, w)

    with the damped pseudo-inverse and the damping rule of the pass (:func:`pose_dls_step`), all
    states in one elementwise computation (no scan). There is no previous step to warm-start the
    inverse iteration for :math:`\\sigma_{min}` from, so it starts from the fixed vector
    :math:`(1, \\dots, 1)/\\sqrt 6` and runs ``num_power_iter`` iterations; the Rayleigh quotient is
    never below the true :math:`\\sigma_{min}^2`, so the damping is never above the exact rule's.
    Measured over 3,000 random postures each (float64, ``orientation_weight`` 0.5, default damping),
    the largest error of :math:`\\lambda^2` against the rule applied to ``numpy.linalg.eigvalsh``, as
    a fraction of :math:`\\lambda_{max}^2`, was 2e-3 (Sawyer) and 2e-9 (COMAN) after 4 iterations,
    4e-10 and 3e-13 after 8 (the default). 8 iterations cost 4 % more than 4; ``jnp.linalg.eigvalsh``
    of the 6x6 Gram (exact) made the call 3.5x slower (float32, 32 x 699 Sawyer states).

    Fed the states of a :func:`pose_ik_pass` trajectory and that pass's residuals, it gives the
    pass's own increments ``q[n] - q[n-1]`` (exactly where no damping acts; near a singularity up
    to the difference between the warm-started and the cold-started estimate of
    :math:`\\sigma_{min}`). With ``orientation_weight = 0`` it is :func:`jaxhybrid.kinematics.ik.ik_increments`.

    Args:
        pkin: :class:`~jaxhybrid.kinematics.pose.PoseKinematics` with at least 6 DoF.
        q_prev: (K, D) joint states.
        r_pos: (K, 3) position residuals (m), unweighted (e.g. ``path[n] - fk(q[n-1])``).
        r_rot: (K, 3) orientation residuals, rotation vectors in the world frame (rad), unweighted
            (e.g. ``quat_error(quats[n], hand_quat(q[n-1]))``); the weight is applied here.
        null_vel: (K, D) null-space joint velocities.
        dt: () step length :math:`\\delta_t`.
        params: :class:`PoseIKParams`.
        num_power_iter: static number of inverse iterations (>= 1) for :math:`\\sigma_{min}`.

    Returns:
        ``(dq, sigma)``: (K, D) increments and (K,) the estimated :math:`\\sigma_{min}(J_W)`.
        Vmappable (over rollouts, seeds, folds) and differentiable in every array argument.
    """
    _check_dofs_traced(pkin)
    num_power_iter = integer("num_power_iter", num_power_iter, minimum=1)
    q_prev, r_pos, r_rot, null_vel = (jnp.asarray(a) for a in (q_prev, r_pos, r_rot, null_vel))
    dofs = pkin.num_dofs
    for name, arr, width in (("q_prev", q_prev, dofs), ("r_pos", r_pos, 3), ("r_rot", r_rot, 3),
                             ("null_vel", null_vel, dofs)):
        if arr.ndim != 2 or arr.shape[1] != width or arr.shape[0] != q_prev.shape[0]:
            raise InvalidInputError(name, f"expected shape (K, {width}) with K = {q_prev.shape[0] if q_prev.ndim else '?'}"
                                          f" (the states of q_prev), got {arr.shape}")
    dtype = jnp.result_type(q_prev, r_pos, r_rot)
    batch = q_prev.shape[:1]
    weight = params.orientation_weight.astype(dtype)
    _, _, jac = fk_pose_jacobian(pkin, q_prev.astype(dtype).T)
    row_weight = jnp.stack([jnp.ones((), dtype)] * 3 + [weight] * 3)
    rows = jac * row_weight[:, None, None]
    r = jnp.concatenate([r_pos.astype(dtype).T, r_rot.astype(dtype).T * weight], axis=0)
    u0 = [jnp.full(batch, 1.0 / np.sqrt(6.0), dtype) for _ in range(6)]
    dq, sigma, _, _ = pose_dls_step(rows, r, null_vel.astype(dtype).T, dt, params, u0, num_power_iter)
    return dq.T, sigma


# ---------------------------------------------------------------- eager validation


def check_pose_ik_inputs(pkin: PoseKinematics, q0, path, quats, theta, nullspace, phase, dt, *,
                         quat_order: str, batched: bool = False):
    """Validate 6-D IK inputs eagerly and return NumPy arrays (quaternions converted to wxyz).

    Raises:
        InvalidInputError: naming the field: fewer than 6 DoF (``kin``), bad quaternions
            (``quats``, ``quats.order``), shapes, NaN, mismatched sizes.

    Warns:
        NoNullSpaceWarning: exactly 6 DoF.
    """
    if not isinstance(pkin, PoseKinematics):
        raise InvalidInputError("kin", f"expected a PoseKinematics (jaxhybrid.kinematics.pose.pose_kinematics(robot)), "
                                       f"got {type(pkin).__name__}")
    _check_dofs_traced(pkin)
    if pkin.num_dofs == 6:
        warnings.warn("the robot has exactly 6 DoF: a full-pose task uses them all, so there is no null space left "
                      "to explore (theta has no effect on the IK pass)", NoNullSpaceWarning, stacklevel=3)
    dofs = pkin.num_dofs
    if getattr(nullspace, "num_dofs", dofs) != dofs:
        raise InvalidInputError("nullspace", f"has num_dofs={nullspace.num_dofs}, the robot has {dofs}")
    q0 = as_finite_array("q0", q0)
    if q0.shape != (dofs,) and not (batched and q0.ndim == 2 and q0.shape[1] == dofs):
        raise InvalidInputError("q0", f"expected shape ({dofs},){' or (H, %d)' % dofs if batched else ''}, got {q0.shape}")
    path = as_finite_array("path", path)
    if path.ndim not in ((2, 3) if batched else (2,)) or path.shape[-1] != 3 or path.shape[-2] < 2:
        raise InvalidInputError("path", f"expected shape (N, 3){' or (H, N, 3)' if batched else ''} with N >= 2, "
                                        f"got {path.shape}")
    quats = check_quaternion("quats", quats, quat_order)
    if quats.shape[:-1] != path.shape[:-1]:
        raise InvalidInputError("quats", f"expected shape {path.shape[:-1] + (4,)} (one orientation per path "
                                         f"sample), got {quats.shape}")
    nparams = nullspace.num_params
    theta = as_finite_array("thetas" if batched else "theta", theta, shape=(None, nparams) if batched else (nparams,))
    if batched:
        for name, arr, shared in (("q0", q0, q0.ndim == 1), ("path", path, path.ndim == 2)):
            if not shared and arr.shape[0] != theta.shape[0]:
                raise InvalidInputError(name, f"leading axis {arr.shape[0]} != H = {theta.shape[0]} of thetas")
    phase = as_finite_array("phase", phase, shape=(path.shape[-2],))
    dt = positive("dt", scalar("dt", dt))
    return q0, path, quats, theta, phase, dt


def pose_ik_pass_checked(pkin, q0, path, quats, theta, nullspace, phase, dt, params: PoseIKParams | None = None,
                         config: PoseIKConfig = PoseIKConfig(), *, quat_order: str, **kwargs) -> PoseIKResult:
    """:func:`pose_ik_pass` after :func:`check_pose_ik_inputs` (eager; ``quat_order`` is required)."""
    q0, path, quats, theta, phase, dt = check_pose_ik_inputs(pkin, q0, path, quats, theta, nullspace, phase, dt,
                                                             quat_order=quat_order)
    return pose_ik_pass(pkin, q0, path, quats, theta, nullspace, phase, dt, params or make_pose_ik_params(), config,
                        **kwargs)


def pose_ik_pass_batch_checked(pkin, q0, path, quats, thetas, nullspace, phase, dt,
                               params: PoseIKParams | None = None, config: PoseIKConfig = PoseIKConfig(), *,
                               quat_order: str) -> PoseIKResult:
    """:func:`pose_ik_pass_batch` after :func:`check_pose_ik_inputs` (eager; ``quat_order`` is required)."""
    q0, path, quats, thetas, phase, dt = check_pose_ik_inputs(pkin, q0, path, quats, thetas, nullspace, phase, dt,
                                                              quat_order=quat_order, batched=True)
    return pose_ik_pass_batch(pkin, q0, path, quats, thetas, nullspace, phase, dt, params or make_pose_ik_params(),
                              config)
