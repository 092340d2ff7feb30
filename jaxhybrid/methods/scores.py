"""Orientation scores of full-pose tasks: goal angle, path RMS angle, axis-cone fraction.

Pure functions of **wxyz** unit quaternions (:mod:`jaxhybrid.primitives.quaternion`'s convention), jittable
and vmappable; the caller jits. Every score is blind to the sign of a quaternion (q and -q are one
rotation). Shapes are checked at trace time (free under jit) and name the argument; called on
concrete arrays, the values are checked too (unit norm, no NaN), with
:func:`jaxhybrid.primitives.quaternion.check_quaternion`. Under ``jit``/``vmap`` values are not checked:
validate data once, eagerly, when it is loaded (:func:`jaxhybrid.demos.loading.load_demos` does).

* :func:`goal_angle_error_deg` -- angle between the final and the goal orientation.
* :func:`path_angle_rms_deg` -- RMS over samples of the angle between executed and reference
  orientations, :math:`\\sqrt{\\tfrac1N \\sum_n \\angle(q_n, r_n)^2}`.
* :func:`axis_cone_fraction` -- fraction of samples whose hand axis (a column of the rotation
  matrix) lies within ``max_deg`` of the reference's same axis: the Sawyer "upright within 15
  degrees" score (``axis=2``, the hand's z axis).
* :func:`reference_from_first_samples` -- the chordal L2 mean of the demonstrations' first
  orientations: the eigenvector of the largest eigenvalue of :math:`\\sum_m q_m q_m^T`
  (Markley et al. 2007), sign-blind by construction.

Examples:
    >>> import jax.numpy as jnp
    >>> from jaxhybrid.primitives.quaternion import quat_exp
    >>> q = quat_exp(jnp.array([[0.0, 0.0, 0.1], [0.3, 0.0, 0.0]]))     # 5.7 and 17.2 deg off
    >>> float(axis_cone_fraction(q, jnp.array([1.0, 0.0, 0.0, 0.0])))   # z axis: only the 2nd tilts it
    0.5
    >>> round(float(goal_angle_error_deg(q[0], -q[0])), 6)
    0.0
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from jaxhybrid.errors import InvalidInputError
from jaxhybrid.primitives.quaternion import check_quaternion, quat_angle, quat_to_matrix

__all__ = ["goal_angle_error_deg", "path_angle_rms_deg", "axis_cone_fraction", "reference_from_first_samples"]

Array = jax.Array


def _check(field: str, q, ndim: int) -> Array:
    """Shape check (always) and value check (concrete input only) of wxyz quaternions."""
    shape = jnp.shape(q)
    if len(shape) != ndim or shape[-1] != 4:
        want = {1: "(4,)", 2: "(N, 4)", 3: "(M, N, 4)"}[ndim]
        raise InvalidInputError(field, f"expected {want} wxyz quaternions, got shape {tuple(shape)}")
    if not isinstance(q, jax.core.Tracer):
        check_quaternion(field, np.asarray(q), "wxyz")
    return jnp.asarray(q)


def goal_angle_error_deg(quat_final: Array, goal_quat: Array) -> Array:
    """Angle (degrees, in [0, 180]) between the final orientation and the goal orientation.

    Args:
        quat_final: (4,) wxyz orientation reached (e.g. the FK of the executed final posture).
        goal_quat: (4,) wxyz goal orientation.

    Returns:
        () angle in degrees; q and -q give the same value.
    """
    a = _check("quat_final", quat_final, 1)
    b = _check("goal_quat", goal_quat, 1)
    return jnp.rad2deg(quat_angle(a, b))


def path_angle_rms_deg(quats: Array, ref_quats: Array) -> Array:
    """RMS over the N samples of the angle (degrees) between executed and reference orientations.

    .. math:: \\mathrm{rms} = \\sqrt{\\tfrac{1}{N} \\textstyle\\sum_n \\angle(q_n, r_n)^2}

    Args:
        quats: (N, 4) executed wxyz orientations.
        ref_quats: (N, 4) reference wxyz orientations at the same samples.

    Returns:
        () RMS angle in degrees (vmap over a leading axis for several rollouts).
    """
    q = _check("quats", quats, 2)
    r = _check("ref_quats", ref_quats, 2)
    if q.shape != r.shape:
        raise InvalidInputError("ref_quats", f"shape {tuple(r.shape)} differs from quats {tuple(q.shape)}")
    angle = quat_angle(q, r)
    return jnp.rad2deg(jnp.sqrt(jnp.mean(angle * angle)))


def _check_axis(axis) -> int:
    if isinstance(axis, bool) or not isinstance(axis, (int, np.integer)) or not 0 <= int(axis) <= 2:
        raise InvalidInputError("axis", f"must be 0, 1 or 2 (x, y or z column of the rotation matrix), got {axis!r}")
    return int(axis)


def axis_cone_fraction(quats: Array, reference_quat: Array, axis: int = 2, max_deg=15.0, mask=None) -> Array:
    """Fraction of samples whose hand ``axis`` is within ``max_deg`` of the reference's same axis.

    The hand axis of sample n is column ``axis`` of :math:`R(q_n)` (its x, y or z axis in the
    world frame); the sample counts when the angle between it and column ``axis`` of
    :math:`R(q_{ref})` is at most ``max_deg``. Rotations about that axis do not matter.

    Args:
        quats: (N, 4) wxyz orientations.
        reference_quat: (4,) wxyz reference orientation.
        axis: 0, 1 or 2 (static).
        max_deg: cone half-angle in degrees, in (0, 180] (may be traced).
        mask: optional (N,) bool or 0/1 weights: the fraction over the masked samples only (e.g.
            the samples where a demonstrator flagged the constraint). An all-zero mask gives NaN.

    Returns:
        () fraction in [0, 1].
    """
    q = _check("quats", quats, 2)
    ref = _check("reference_quat", reference_quat, 1)
    k = _check_axis(axis)
    if not isinstance(max_deg, jax.core.Tracer):
        m = np.asarray(max_deg, dtype=float)
        if m.shape != () or not np.isfinite(m) or not 0.0 < float(m) <= 180.0:
            raise InvalidInputError("max_deg", f"must be a number of degrees in (0, 180], got {max_deg!r}")
    hand = quat_to_matrix(q)[:, :, k]
    target = quat_to_matrix(ref)[:, k]
    cos = hand @ target
    sin = jnp.linalg.norm(jnp.cross(hand, jnp.broadcast_to(target, hand.shape)), axis=-1)
    inside = jnp.arctan2(sin, cos) <= jnp.deg2rad(max_deg)
    if mask is None:
        return jnp.mean(inside.astype(hand.dtype))
    if jnp.shape(mask) != (q.shape[0],):
        raise InvalidInputError("mask", f"expected ({q.shape[0]},), one entry per sample, got shape {tuple(jnp.shape(mask))}")
    w = jnp.asarray(mask).astype(hand.dtype)
    return jnp.sum(w * inside) / jnp.sum(w)


def reference_from_first_samples(quats: Array) -> Array:
    """Chordal L2 mean of the demonstrations' first orientations, (4,) wxyz with w >= 0.

    The mean minimising :math:`\\sum_m \\|R(q) - R(q_m)\\|_F^2` is the unit eigenvector of the
    largest eigenvalue of :math:`\\sum_m q_m q_m^T` (``jnp.linalg.eigh``); flipping the sign of any
    :math:`q_m` does not change it.

    Args:
        quats: (M, N, 4) wxyz demonstration orientations (sample 0 of each demo is used), or
            (M, 4) first samples.

    Returns:
        (4,) reference orientation.
    """
    nd = len(jnp.shape(quats))
    q = _check("quats", quats, 3 if nd == 3 else 2)
    first = q[:, 0] if nd == 3 else q
    _, vecs = jnp.linalg.eigh(first.T @ first)
    v = vecs[:, -1]
    return jnp.where(v[0] < 0, -v, v)
