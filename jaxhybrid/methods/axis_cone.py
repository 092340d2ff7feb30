"""An axis-cone constraint on the adapted pose path, learned from the demonstrators' flags.

Some tasks are taught with an orientation constraint that holds only part of the time: the Sawyer
pouring demonstrators kept the object "upright within 15 degrees" while carrying it and flagged,
sample by sample, when they held it. A GMR mean orientation does not keep such a constraint: the
participants pour about different axes (some twist about the hand's z axis and never leave the
cone, others tilt it), and their average tilts the hand early. This module turns the constraint
into a property of the adapted Cartesian path that the IK then tracks:

* :func:`activation` -- where the constraint holds, :math:`w(t) \\in [0, 1]`: the (weighted)
  fraction of demonstrations that flagged it at that time-normalised sample, smoothed by a Gaussian
  of ``smoothing`` times the duration, and at full strength where at least half of them held it
  (:math:`w = \\min(1, 2 p)`), so a constraint that one demonstrator in ten flagged stays weak.
* :func:`limit_axis` -- the minimal (swing) rotation of each path orientation that brings its hand
  axis :math:`a_n = R(q_n) e` back towards the cone about the reference direction :math:`r`: the
  excess angle :math:`\\max(0, \\angle(a_n, r) - \\text{cone})` is removed in proportion to
  :math:`w_n`, about :math:`a_n \\times r`; the rotation about the axis itself is kept. The result
  is continuous in :math:`w` and in the path, and leaves samples inside the cone untouched.

The reference direction is the hand axis of the chordal mean of the demonstrations' first
orientations (the same reference :mod:`jaxhybrid.app.evaluate` scores the cone against): the data record
when the constraint held but not its reference.

Examples:
    >>> import jax.numpy as jnp
    >>> from jaxhybrid.primitives.quaternion import quat_exp
    >>> path = quat_exp(jnp.array([[0.0, 0.0, 0.0], [0.6, 0.0, 0.0], [0.6, 0.0, 0.9]]))  # 0, 34, 34 deg tilt
    >>> out = limit_axis(path, jnp.array([0.0, 0.0, 1.0]), jnp.array([0.0, 0.0, 1.0]), jnp.deg2rad(15.0),
    ...                  jnp.array([1.0, 1.0, 0.5]))
    >>> from jaxhybrid.methods.scores import axis_cone_fraction
    >>> float(axis_cone_fraction(out[:2], jnp.array([1.0, 0.0, 0.0, 0.0]), 2, 15.0 + 1e-3))
    1.0
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxhybrid.errors import InvalidInputError
from jaxhybrid.primitives.quaternion import quat_exp, quat_multiply, quat_to_matrix

__all__ = ["AxisCone", "ConeModel", "activation", "fit_cone", "limit_axis", "apply"]


@dataclasses.dataclass(frozen=True)
class AxisCone:
    """Static settings of an axis-cone constraint on a full-pose task.

    Attributes:
        flag: name of the demonstrations' per-sample flag (``Demonstrations.flags``) that says
            where the constraint held; ``None``: it holds everywhere.
        cone_deg: cone half-angle, degrees, in (0, 180).
        axis: the constrained hand axis, 0 (x), 1 (y) or 2 (z).
        smoothing: standard deviation of the Gaussian that smooths the flagged fraction, as a
            fraction of the duration, in [0, 0.5] (0: no smoothing).
        margin_deg: the path is brought ``margin_deg`` inside the cone, in [0, cone_deg): a path
            placed exactly on the boundary leaves it by any tracking error of the IK (measured
            0.01-0.1 degrees on the Sawyer), so half of its boundary samples would count as outside.
    """

    flag: str | None = None
    cone_deg: float = 15.0
    axis: int = 2
    smoothing: float = 0.02
    margin_deg: float = 1.0

    def __post_init__(self):
        if self.flag is not None and not isinstance(self.flag, str):
            raise InvalidInputError("cone.flag", f"must be a flag name or None, got {self.flag!r}")
        c = self.cone_deg
        if isinstance(c, bool) or not isinstance(c, (int, float)) or not np.isfinite(c) or not 0.0 < c < 180.0:
            raise InvalidInputError("cone.cone_deg", f"must be an angle in (0, 180) degrees, got {c!r}")
        if isinstance(self.axis, bool) or self.axis not in (0, 1, 2):
            raise InvalidInputError("cone.axis", f"must be 0 (x), 1 (y) or 2 (z), got {self.axis!r}")
        s = self.smoothing
        if isinstance(s, bool) or not isinstance(s, (int, float)) or not np.isfinite(s) or not 0.0 <= s <= 0.5:
            raise InvalidInputError("cone.smoothing", f"must be a fraction of the duration in [0, 0.5], got {s!r}")
        g = self.margin_deg
        if isinstance(g, bool) or not isinstance(g, (int, float)) or not np.isfinite(g) or not 0.0 <= g < c:
            raise InvalidInputError("cone.margin_deg", f"must be in [0, cone_deg = {c!r}) degrees, got {g!r}")


class ConeModel(NamedTuple):
    """The learned constraint: arrays only, carried in :class:`~jaxhybrid.methods.hybrid.HybridModel`."""

    weight: jax.Array  # (N,) activation w(t) in [0, 1]
    direction: jax.Array  # (3,) unit reference direction r (world frame)
    body_axis: jax.Array  # (3,) unit hand axis e (hand frame): a column of the identity
    half_angle: jax.Array  # () cone half-angle less the margin, rad


def activation(flags, num_samples: int, *, weights=None, smoothing: float = 0.02) -> np.ndarray:
    """Where the constraint holds, (N,) in [0, 1], from the demonstrations' flags (M, N).

    ``p`` = the ``weights``-weighted fraction of demonstrations with the flag set at each sample,
    smoothed by a Gaussian of ``smoothing * N`` samples (edges reflected); ``w = min(1, 2 p)``.
    Computed eagerly (NumPy): it is part of fitting, not of the traced rollout.
    """
    f = np.asarray(flags)
    if f.ndim != 2 or f.shape[1] != num_samples:
        raise InvalidInputError("cone.flag", f"expected flags of shape (M, {num_samples}), one per sample, got {f.shape}")
    f = f.astype(float)
    if not np.all(np.isfinite(f)) or f.min() < 0.0 or f.max() > 1.0:
        raise InvalidInputError("cone.flag", "flags must be booleans or numbers in [0, 1]")
    w = np.ones(f.shape[0]) if weights is None else np.asarray(weights, float)
    p = (w @ f) / w.sum()
    sigma = smoothing * num_samples
    if sigma > 0:
        from scipy.ndimage import gaussian_filter1d

        p = gaussian_filter1d(p, sigma, mode="reflect")
    return np.clip(2.0 * p, 0.0, 1.0)


def fit_cone(settings: AxisCone, quats, flags=None, *, dtype=None) -> ConeModel:
    """The :class:`ConeModel` of ``settings`` learned from demonstrations (eager).

    Args:
        settings: the constraint.
        quats: (M, N, 4) wxyz demonstrated hand orientations (the reference direction is the hand
            axis of the chordal mean of their first samples).
        flags: the demonstrations' flags, name -> (M, N) (``Demonstrations.flags``); needed when
            ``settings.flag`` names one.
        dtype: of the arrays (default: that of ``quats``).
    """
    from jaxhybrid.methods.scores import reference_from_first_samples

    q = np.asarray(quats, float)
    m, n = q.shape[:2]
    if settings.flag is None:
        weight = np.ones(n)
    else:
        if not flags or settings.flag not in flags:
            have = sorted(flags) if flags else []
            raise InvalidInputError("cone.flag", f"the demonstrations have no flag {settings.flag!r} (they have "
                                                 f"{have or 'none'}; load it with DemoSource(flag_keys=...))")
        f = np.asarray(flags[settings.flag])
        if f.shape[0] != m:
            raise InvalidInputError("cone.flag", f"has {f.shape[0]} demonstrations, the orientations {m}")
        weight = activation(f, n, smoothing=settings.smoothing)
    ref = np.asarray(reference_from_first_samples(jnp.asarray(q[:, 0])), float)
    e = np.eye(3)[settings.axis]
    direction = np.asarray(quat_to_matrix(jnp.asarray(ref)), float) @ e
    dt = dtype or jnp.asarray(quats).dtype
    return ConeModel(weight=jnp.asarray(weight, dt), direction=jnp.asarray(direction / np.linalg.norm(direction), dt),
                     body_axis=jnp.asarray(e, dt), half_angle=jnp.asarray(np.deg2rad(settings.cone_deg - settings.margin_deg), dt))


def limit_axis(quat, direction, body_axis, half_angle, weight):
    """Bring the hand axis of each orientation back towards the cone, in proportion to ``weight``.

    Args:
        quat: (N, 4) wxyz path orientations.
        direction: (3,) unit reference direction r, world frame.
        body_axis: (3,) unit hand-frame axis e (the hand axis is :math:`R(q) e`).
        half_angle: () cone half-angle, rad.
        weight: (N,) in [0, 1].

    Returns:
        (N, 4) orientations: :math:`\\exp(w_n \\max(0, \\phi_n - \\text{cone})\\, u_n) \\otimes q_n`
        with :math:`\\phi_n = \\angle(a_n, r)` and :math:`u_n = a_n \\times r / |a_n \\times r|`.
    """
    a = jnp.einsum("nij,j->ni", quat_to_matrix(quat), body_axis)
    cross = jnp.cross(a, jnp.broadcast_to(direction, a.shape))
    sin = jnp.linalg.norm(cross, axis=-1)
    phi = jnp.arctan2(sin, a @ direction)
    excess = weight * jnp.maximum(phi - half_angle, 0.0)
    safe = sin > 1e-9  # at phi = pi the swing axis is undefined: left unchanged (never met in a cone task)
    u = cross / jnp.where(safe, sin, 1.0)[:, None]
    rot = quat_exp(jnp.where(safe[:, None], excess[:, None] * u, 0.0))
    return quat_multiply(rot, quat)


def apply(cone: ConeModel | None, quat):
    """The constrained path orientations (``quat`` unchanged when there is no constraint)."""
    if cone is None:
        return quat
    return limit_axis(quat, cone.direction, cone.body_axis, cone.half_angle, cone.weight)
