"""Unit quaternions for orientations, in one convention: **wxyz** (scalar first, as MuJoCo).

A unit quaternion :math:`q = (w, x, y, z) = (\\cos\\tfrac{\\theta}{2}, \\sin\\tfrac{\\theta}{2}\\,u)` is
the rotation by angle :math:`\\theta` about the unit axis :math:`u`; :math:`q` and :math:`-q` are the
same rotation. Products are Hamilton products, :math:`q_a q_b` is "first :math:`q_b`, then
:math:`q_a`" (matrices :math:`R_a R_b`), the same as ``mju_mulQuat`` and SciPy's ``Ra * Rb``.

* :func:`quat_log` maps a quaternion to its **rotation vector** :math:`\\theta u` (the full angle,
  :math:`\\theta \\in [0, \\pi]`: the sign of ``q`` is chosen so that :math:`w \\ge 0` first), and
  :func:`quat_exp` maps a rotation vector back. They are inverse of each other on rotations of
  angle below :math:`\\pi`, and ``quat_exp`` returns unit quaternions to round-off (no renormalisation).
* :func:`quat_error` is :math:`\\log(q_a \\bar q_b)`, the rotation vector (world frame) that turns
  :math:`q_b` into :math:`q_a`, the orientation "difference" used by the DMP and the IK.
* :func:`from_xyzw` / :func:`to_xyzw` reorder explicitly; data in the other order (ROS, SciPy) must
  be declared as such: :func:`check_quaternion` takes the order as a required setting and never guesses.

Every function works on the last axis (``(..., 4)`` quaternions, ``(..., 3)`` rotation vectors,
``(..., 3, 3)`` matrices), so it can be called on one quaternion, on a batch, or under ``jit``/``vmap``.
Only elementwise arithmetic is used (no LAPACK), and every function has finite gradients at the
identity.

Examples:
    >>> import jax.numpy as jnp
    >>> q = quat_exp(jnp.array([0.0, 0.0, jnp.pi / 2]))          # 90 degrees about z
    >>> [round(float(v), 6) for v in q]
    [0.707107, 0.0, 0.0, 0.707107]
    >>> [round(float(v), 6) for v in quat_log(quat_multiply(q, q))]
    [0.0, 0.0, 3.141593]
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from jaxhybrid.errors import InvalidInputError

Array = jax.Array

#: Accepted component orders of quaternion data. jaxhybrid works in "wxyz" internally.
ORDERS = ("wxyz", "xyzw")

#: Largest accepted deviation of a quaternion's norm from 1 (the issue's "beyond 1e-6").
UNIT_TOL = 1e-6

# Below these squared norms the closed forms switch to their Taylor series (relative error < 1e-16).
_SMALL_ANGLE2 = 1e-6
_SMALL_VEC2 = 1e-8


def _parts(q):
    q = jnp.asarray(q)
    return q[..., 0], q[..., 1], q[..., 2], q[..., 3]


def quat_multiply(a: Array, b: Array) -> Array:
    """Hamilton product :math:`a b` ((..., 4) each, broadcast), i.e. rotation b then a."""
    a, b = jnp.asarray(a), jnp.asarray(b)
    shape = jnp.broadcast_shapes(a.shape, b.shape)
    a, b = jnp.broadcast_to(a, shape), jnp.broadcast_to(b, shape)
    return jnp.stack(quat_multiply_entries(_parts(a), _parts(b)), axis=-1)


def quat_multiply_entries(a, b) -> list:
    """:func:`quat_multiply` on 4 separate entries each (arrays of a common shape or floats)."""
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return [aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw]


def quat_conjugate(q: Array) -> Array:
    """Conjugate :math:`\\bar q = (w, -x, -y, -z)`, the inverse rotation of a unit quaternion."""
    q = jnp.asarray(q)
    return jnp.concatenate([q[..., :1], -q[..., 1:]], axis=-1)


def positive_hemisphere(q: Array) -> Array:
    """The representative of ``q``'s rotation with :math:`w \\ge 0` (sign flipped where w < 0)."""
    q = jnp.asarray(q)
    return jnp.where(q[..., :1] < 0, -q, q)


def align_hemisphere(q: Array, reference: Array) -> Array:
    """``q`` or ``-q``, whichever has a non-negative dot product with ``reference`` (same rotation)."""
    q, reference = jnp.asarray(q), jnp.asarray(reference)
    dot = jnp.sum(q * reference, axis=-1, keepdims=True)
    return jnp.where(dot < 0, -q, q)


def make_continuous(quats: Array) -> Array:
    """Flip signs along a sequence (N, 4) so that consecutive quaternions lie in one hemisphere.

    Recorded orientation streams may jump between q and -q; the rotations are unchanged.
    """
    quats = jnp.asarray(quats)

    def step(prev, q):
        q = align_hemisphere(q, prev)
        return q, q

    _, rest = jax.lax.scan(step, quats[0], quats[1:])
    return jnp.concatenate([quats[:1], rest], axis=0)


def quat_exp(rotvec: Array) -> Array:
    """Exponential map: rotation vector :math:`\\theta u` (..., 3) -> unit quaternion (..., 4).

    .. math:: \\exp(r) = (\\cos\\tfrac{|r|}{2},\\ \\tfrac{\\sin(|r|/2)}{|r|}\\, r)
    """
    r = jnp.asarray(rotvec)
    angle2 = jnp.sum(r * r, axis=-1, keepdims=True)
    small = angle2 < _SMALL_ANGLE2
    angle = jnp.sqrt(jnp.where(small, 1.0, angle2))
    half = 0.5 * angle
    coef = jnp.where(small, 0.5 - angle2 / 48.0, jnp.sin(half) / angle)
    w = jnp.where(small, 1.0 - angle2 / 8.0 + angle2 * angle2 / 384.0, jnp.cos(half))
    return jnp.concatenate([w, coef * r], axis=-1)


def quat_log(q: Array) -> Array:
    """Logarithmic map: unit quaternion (..., 4) -> rotation vector (..., 3), angle in [0, pi].

    ``q`` and ``-q`` give the same result (the :math:`w \\ge 0` representative is used):

    .. math:: \\log(q) = 2\\,\\mathrm{atan2}(|v|, w)\\, v / |v|,\\qquad q = (w, v),\\ w \\ge 0
    """
    return jnp.stack(quat_log_entries(_parts(q)), axis=-1)


def quat_log_entries(q) -> list:
    """:func:`quat_log` on 4 separate entries (w, x, y, z) of a common shape; returns 3 entries.

    The kernel used inside the batched IK loop, where quaternions exist only as separate entries.
    """
    w, x, y, z = q
    sign = jnp.where(w < 0, -1.0, 1.0)
    w = w * sign
    n2 = x * x + y * y + z * z
    small = n2 < _SMALL_VEC2 * jnp.maximum(w * w, _SMALL_VEC2)
    n = jnp.sqrt(jnp.where(small, 1.0, n2))
    w_safe = jnp.where(small, w, 1.0)
    series = 2.0 / w_safe * (1.0 - n2 / (3.0 * w_safe * w_safe))
    coef = jnp.where(small, series, 2.0 * jnp.arctan2(n, w) / n) * sign
    return [coef * x, coef * y, coef * z]


def lift_rotvec(v: Array, near: Array) -> Array:
    """The rotation vector of the same rotation as ``v`` (..., 3) that is closest to ``near`` (..., 3).

    A rotation of angle theta about u has the rotation vectors (theta + 2 pi k) u for every integer k
    (k < 0 flips the axis); :func:`quat_log` returns the one with theta in [0, pi]. Choosing k so that
    the result is nearest to ``near`` gives a continuous lift along a sequence, which removes the
    cut at pi: rotations of more than 180 degrees keep continuous coordinates.

    Examples:
        >>> import jax.numpy as jnp
        >>> [round(float(x), 4) for x in lift_rotvec(jnp.array([0.0, 0.0, -3.0]), jnp.array([0.0, 0.0, 3.2]))]
        [0.0, 0.0, 3.2832]
    """
    v, near = jnp.asarray(v), jnp.asarray(near)
    theta = jnp.linalg.norm(v, axis=-1, keepdims=True)
    near_norm = jnp.linalg.norm(near, axis=-1, keepdims=True)
    tiny = 1e-12
    axis = jnp.where(theta > tiny, v / jnp.maximum(theta, tiny),
                     jnp.where(near_norm > tiny, near / jnp.maximum(near_norm, tiny), 0.0))
    k = jnp.round((jnp.sum(near * axis, axis=-1, keepdims=True) - theta) / (2.0 * jnp.pi))
    return v + (2.0 * jnp.pi) * k * axis


def unwrap_rotvecs(vs: Array, *, reverse: bool = False) -> Array:
    """Continuous lift (N, 3) of a sequence of rotation vectors (N, 3) (:func:`lift_rotvec` step by
    step, from the first sample, or from the last one with ``reverse``; that end is kept as is)."""
    vs = jnp.asarray(vs)
    seq = vs[::-1] if reverse else vs

    def step(prev, v):
        y = lift_rotvec(v, prev)
        return y, y

    _, rest = jax.lax.scan(step, seq[0], seq[1:])
    out = jnp.concatenate([seq[:1], rest], axis=0)
    return out[::-1] if reverse else out


def quat_error(a: Array, b: Array) -> Array:
    """Rotation vector :math:`\\log(a \\bar b)` (..., 3), world frame: the rotation taking b to a.

    Its norm is :func:`quat_angle` ``(a, b)``; it does not depend on the signs of ``a`` and ``b``.
    """
    return quat_log(quat_multiply(a, quat_conjugate(b)))


def quat_angle(a: Array, b: Array) -> Array:
    """Angle (rad, in [0, pi]) of the rotation between orientations ``a`` and ``b`` (sign-blind)."""
    d = quat_multiply(a, quat_conjugate(b))
    n2 = jnp.sum(d[..., 1:] ** 2, axis=-1)
    n = jnp.where(n2 > 0, jnp.sqrt(jnp.where(n2 > 0, n2, 1.0)), 0.0)  # zero gradient, not NaN, at a = b
    return 2.0 * jnp.arctan2(n, jnp.abs(d[..., 0]))


def quat_rotate(q: Array, vec: Array) -> Array:
    """Rotate ``vec`` (..., 3) by the unit quaternion ``q`` (..., 4): :math:`R(q)\\, v`."""
    return jnp.einsum("...ij,...j->...i", quat_to_matrix(q), jnp.asarray(vec))


def quat_to_matrix(q: Array) -> Array:
    """Rotation matrix (..., 3, 3) of the unit quaternion ``q`` (..., 4) (``mju_quat2Mat``)."""
    w, x, y, z = _parts(q)
    rows = [[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]]
    return jnp.stack([jnp.stack(r, axis=-1) for r in rows], axis=-2)


def matrix_to_quat(mat: Array) -> Array:
    """Unit quaternion (..., 4), :math:`w \\ge 0`, of a rotation matrix (..., 3, 3).

    Shepperd's method: of the four algebraically equal formulas the one dividing by the largest
    of :math:`(1 + \\mathrm{tr} R, 1 + 2R_{00} - \\mathrm{tr} R, \\ldots)` is selected per entry,
    so there is no cancellation near 180 degrees.
    """
    m = jnp.asarray(mat)
    entries = matrix_entries_to_quat([[m[..., r, c] for c in range(3)] for r in range(3)])
    return positive_hemisphere(jnp.stack(entries, axis=-1))


def matrix_entries_to_quat(m) -> list:
    """:func:`matrix_to_quat` on a nested 3x3 list of entries of a common shape: 4 entries, sign not fixed.

    The kernel used inside the batched IK loop, where the matrix exists only as separate entries.
    """
    trace = m[0][0] + m[1][1] + m[2][2]
    cands = [1.0 + trace, 1.0 + 2.0 * m[0][0] - trace, 1.0 + 2.0 * m[1][1] - trace, 1.0 + 2.0 * m[2][2] - trace]
    sw, sx, sy, sz = (0.5 * jnp.sqrt(jnp.maximum(c, 1e-30)) for c in cands)
    # each candidate: the divided component is s, the others come from the off-diagonal sums/differences
    qw = (sw, (m[2][1] - m[1][2]) * 0.25 / sw, (m[0][2] - m[2][0]) * 0.25 / sw, (m[1][0] - m[0][1]) * 0.25 / sw)
    qx = ((m[2][1] - m[1][2]) * 0.25 / sx, sx, (m[0][1] + m[1][0]) * 0.25 / sx, (m[0][2] + m[2][0]) * 0.25 / sx)
    qy = ((m[0][2] - m[2][0]) * 0.25 / sy, (m[0][1] + m[1][0]) * 0.25 / sy, sy, (m[1][2] + m[2][1]) * 0.25 / sy)
    qz = ((m[1][0] - m[0][1]) * 0.25 / sz, (m[0][2] + m[2][0]) * 0.25 / sz, (m[1][2] + m[2][1]) * 0.25 / sz, sz)
    use_w = (cands[0] >= cands[1]) & (cands[0] >= cands[2]) & (cands[0] >= cands[3])
    use_x = ~use_w & (cands[1] >= cands[2]) & (cands[1] >= cands[3])
    use_y = ~use_w & ~use_x & (cands[2] >= cands[3])
    return [jnp.where(use_w, a, jnp.where(use_x, b, jnp.where(use_y, c, d))) for a, b, c, d in zip(qw, qx, qy, qz)]


def from_xyzw(q: Array) -> Array:
    """Reorder (..., 4) quaternions from x, y, z, w (ROS, SciPy) to jaxhybrid's w, x, y, z."""
    q = jnp.asarray(q)
    return jnp.concatenate([q[..., 3:], q[..., :3]], axis=-1)


def to_xyzw(q: Array) -> Array:
    """Reorder (..., 4) quaternions from w, x, y, z to x, y, z, w."""
    q = jnp.asarray(q)
    return jnp.concatenate([q[..., 1:], q[..., :1]], axis=-1)


# ---------------------------------------------------------------- eager validation


def check_order(field: str, order) -> str:
    """Validate an explicit component-order setting: ``"wxyz"`` or ``"xyzw"`` (never guessed)."""
    if not isinstance(order, str) or order not in ORDERS:
        raise InvalidInputError(field, f"must be one of {ORDERS} (the component order of the quaternion data, "
                                       f"stated explicitly), got {order!r}")
    return order


def check_quaternion(field: str, q, order: str, *, tol: float = UNIT_TOL) -> np.ndarray:
    """Validate quaternion data eagerly and return it as float64 NumPy, in **wxyz** order.

    Args:
        field: name of the argument, for messages.
        q: (..., 4) quaternions.
        order: their component order, ``"wxyz"`` or ``"xyzw"``; required (a wrong order is not
            detectable from unit quaternions, so it is a stated setting).
        tol: largest accepted :math:`|\\,\\|q\\| - 1|`.

    Raises:
        InvalidInputError: naming ``field`` (wrong size, NaN/inf, not unit length) or
            ``field + ".order"`` (order not stated or unknown).
    """
    check_order(f"{field}.order", order)
    if isinstance(q, jax.core.Tracer):
        raise InvalidInputError(field, "must be concrete (validate quaternions eagerly, before jit)")
    try:
        arr = np.asarray(q, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InvalidInputError(field, f"cannot be read as a numeric array ({exc})") from None
    if arr.ndim == 0 or arr.shape[-1] != 4:
        raise InvalidInputError(field, f"a quaternion has 4 components (last axis), got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        bad = int(np.count_nonzero(~np.all(np.isfinite(arr), axis=-1)))
        raise InvalidInputError(field, f"{bad} quaternion(s) contain NaN/inf")
    dev = np.abs(np.linalg.norm(arr, axis=-1) - 1.0)
    if np.any(dev > tol):
        idx = np.unravel_index(int(np.argmax(dev)), dev.shape)
        raise InvalidInputError(field, f"{int(np.count_nonzero(dev > tol))} quaternion(s) are not unit length "
                                       f"(worst |norm - 1| = {float(dev[idx]):.3g} at index {tuple(int(i) for i in idx)}, "
                                       f"tolerance {tol:g})")
    if order == "xyzw":
        arr = np.concatenate([arr[..., 3:], arr[..., :3]], axis=-1)
    return arr
