"""Probabilistic pose DMP: position and unit-quaternion orientation, one GMM on (s, f_pos, f_rot).

The orientation DMP runs in the **tangent space at the goal**. For a goal orientation :math:`g`, an
orientation :math:`q` has the coordinates

.. math:: y = \\log(q\\, \\bar g) \\in \\mathbb{R}^3,\\qquad q = \\exp(y)\\, g

(:func:`jaxhybrid.primitives.quaternion.quat_error`: the world-frame rotation vector that turns the goal into
:math:`q`; the goal itself is :math:`y = 0`). In these coordinates the orientation is an ordinary
3-D DMP (paper eq. 1, :mod:`jaxhybrid.primitives.dmp`) from :math:`y_0 = \\log(q_0 \\bar g)` towards 0, so the
pose is one 6-D DMP in :math:`(x, y)` and everything of the position pipeline is reused unchanged:
forcing extraction (:func:`jaxhybrid.primitives.dmp.extract_forcing`), the GMM by EM on the rows
:math:`(s_n, f^{pos}_n, f^{rot}_n)` and GMR at every phase (:func:`jaxhybrid.primitives.pdmp.fit_prob_dmp`),
the Euler rollout, and the closed-form attractor that makes the finite rollout end exactly on its
goal (:func:`jaxhybrid.primitives.dmp.endpoint_goal`).

Why this form:

* The rollout's orientation is :math:`\\exp(y_n) g`, a product of unit quaternions: it stays unit
  norm to round-off (1e-15 in float64) with no renormalisation, for any number of steps.
* :math:`q` and :math:`-q` are the same rotation: :math:`\\log` picks the :math:`w \\ge 0`
  representative, so goals :math:`g` and :math:`-g` give the same coordinates, and the goal is
  first aligned to the start's hemisphere so the output quaternions are the same numbers too.
* A demonstration's own forcing reproduces it to round-off; a new goal orientation is reached
  exactly (the attractor correction), up to the Euler scheme's round-off.

Rotations beyond 180 degrees: :math:`\\log` is discontinuous where the angle to the goal reaches
:math:`\\pi` (its axis flips). The demonstrations' coordinates are therefore **lifted continuously**
along each demo, backwards from its goal (:func:`jaxhybrid.primitives.quaternion.unwrap_rotvecs`: at every
sample the equivalent rotation vector :math:`(\\theta + 2\\pi k) u` nearest to the next sample's),
so a demo that turns the hand by 200 degrees has coordinates of norm 200 degrees at its start, and
:math:`\\exp` maps every lift to the same quaternion. A new start is lifted to the branch nearest the
demonstrations' start coordinates (``start_tangent_near`` of :func:`pose_rollout`; the hybrid model
keeps their mean). Real pouring demonstrations turn the wrist by 86-180 degrees (Sawyer set).
:func:`fit_prob_pose_dmp_checked` refuses demos whose consecutive samples are more than
:data:`MAX_STEP_ANGLE` apart (too coarse to lift).

Uncertainty: GMR gives the forcing covariance :math:`\\hat\\Sigma^f_n` (6x6, position-rotation
cross terms included). Treating the forcing at each step as an independent Gaussian (the view of
paper eq. 9), the Euler rollout is linear, and :func:`pose_path_covariance` propagates it exactly:
the (6, 6) covariance of :math:`(x_n, y_n)` at every step; its rotational block is in rad^2 about
the world axes at the goal (for small :math:`y` it is the orientation's covariance).

Examples:
    >>> import jax.numpy as jnp
    >>> from jaxhybrid.primitives.quaternion import quat_exp
    >>> g = quat_exp(jnp.array([0.0, 0.0, 0.5]))
    >>> y = orientation_coordinates(g[None], g)
    >>> [float(v) for v in y[0]]
    [0.0, 0.0, 0.0]
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxhybrid._validate import as_finite_array, integer
from jaxhybrid.primitives.dmp import DMPParams, affine_rollout, endpoint_goal, extract_forcing, rollout
from jaxhybrid.errors import InvalidInputError
from jaxhybrid.primitives.gmm import EMConfig, EMInfo
from jaxhybrid.primitives.pdmp import ProbDMP, fit_prob_dmp
from jaxhybrid.primitives.quaternion import (align_hemisphere, check_quaternion, lift_rotvec, make_continuous, quat_angle, quat_error,
                                  quat_exp, quat_multiply, unwrap_rotvecs)

Array = jax.Array

#: Largest accepted angle (rad) between consecutive demonstrated orientations: the continuous lift
#: of the tangent coordinates needs samples well within pi of each other.
MAX_STEP_ANGLE = 0.5 * np.pi


class PosePath(NamedTuple):
    """A rolled-out pose DMP (N steps).

    Attributes:
        position: (N, 3) positions.
        quat: (N, 4) unit quaternions, wxyz, in the start's hemisphere.
        tangent: (N, 3) orientation coordinates :math:`y_n = \\log(q_n \\bar g)` (rad).
        velocity: (N, 6) time derivative of :math:`(x, y)` from the Euler scheme.
        goal_quat: (4,) the goal orientation used (aligned to the start's hemisphere).
        attractor: (6,) the DMP attractor in :math:`(x, y)` (the goal, or the endpoint-exact one).
    """

    position: Array
    quat: Array
    tangent: Array
    velocity: Array
    goal_quat: Array
    attractor: Array


def orientation_coordinates(quats: Array, goal: Array) -> Array:
    """Tangent coordinates :math:`\\log(q \\bar g)` (..., 3) of orientations (..., 4) at ``goal`` (4,)."""
    return quat_error(quats, goal)


def orientation_from_coordinates(tangent: Array, goal: Array) -> Array:
    """Orientations :math:`\\exp(y) g` (..., 4) from tangent coordinates (..., 3) at ``goal`` (4,)."""
    return quat_multiply(quat_exp(tangent), goal)


def pose_coordinates(positions: Array, quats: Array) -> Array:
    """The 6-D DMP data of demonstrations: rows :math:`(x_n, \\log(q_n \\bar q_{N-1}))`.

    Args:
        positions: (M, N, 3) positions.
        quats: (M, N, 4) orientations, wxyz; each demo's goal is its last sample.

    Returns:
        (M, N, 6); the rotational part of every demo ends at 0 (its goal) and is lifted continuously
        backwards from there (module docstring), so it may exceed pi in norm.
    """
    tangent = jax.vmap(lambda q: unwrap_rotvecs(orientation_coordinates(q, q[-1]), reverse=True))(quats)
    return jnp.concatenate([positions, tangent], axis=-1)


def pose_coordinates_at(positions: Array, quats: Array, center: Array) -> Array:
    """The 6-D DMP data in **one fixed chart** at ``center`` (4,): rows :math:`(x_n, \\log(q_n \\bar c))`,
    lifted continuously forwards from each demo's first sample (so they may exceed pi in norm).

    The alternative to :func:`pose_coordinates` (a chart at each demo's own goal) used by the
    hybrid pipeline by default, with the chart at the demonstrations' mean start orientation: all
    demos are then expressed about the same axes, and the GMM averages comparable forcing terms
    even when the demonstrated goal orientations differ by up to 180 degrees (as in the Sawyer
    pouring set). Each demo's goal is then its last sample's coordinates, as for positions.

    Args:
        positions: (M, N, 3); quats: (M, N, 4) wxyz; center: (4,) wxyz chart centre.

    Returns:
        (M, N, 6).
    """
    center = jnp.asarray(center, quats.dtype)
    tangent = jax.vmap(lambda q: unwrap_rotvecs(quat_error(q, center)))(quats)
    return jnp.concatenate([positions, tangent], axis=-1)


def pose_forcing(params: DMPParams, positions: Array, quats: Array) -> Array:
    """(N, 6) forcing (position, rotation) that reproduces one demo ((N, 3), (N, 4)) exactly."""
    return extract_forcing(params, pose_coordinates(positions[None], quats[None])[0])


def fit_prob_pose_dmp(params: DMPParams, positions: Array, quats: Array, num_components: int = 4,
                      em_config: EMConfig = EMConfig(), reg=1e-4) -> tuple[ProbDMP, EMInfo]:
    """Fit the probabilistic pose DMP: one GMM on (s, f_pos, f_rot) by :func:`jaxhybrid.primitives.pdmp.fit_prob_dmp`.

    Pure and jittable (``num_components`` and ``em_config`` static).

    Args:
        params: 6-D DMP parameters (position gains first, then rotation gains).
        positions: (M, N, 3) time-aligned demos.
        quats: (M, N, 4) their orientations, wxyz (signs continuous within a demo, see
            :func:`jaxhybrid.primitives.quaternion.make_continuous`; the checked fit does it).
        num_components, em_config, reg: as in :func:`jaxhybrid.primitives.pdmp.fit_prob_dmp`.

    Returns:
        ``(pdmp, info)``: a 6-D :class:`~jaxhybrid.primitives.pdmp.ProbDMP` whose GMM has 7 dimensions,
        ``forcing_mean`` (N, 6) and ``forcing_cov`` (N, 6, 6).
    """
    return fit_prob_dmp(params, pose_coordinates(positions, quats), num_components, em_config, reg)


def pose_rollout(params: DMPParams, forcing: Array, start_pos: Array, start_quat: Array, goal_pos: Array,
                 goal_quat: Array, *, endpoint_exact: bool = True, start_tangent_near: Array | None = None) -> PosePath:
    """Roll the pose DMP out from a start pose towards a goal pose.

    Args:
        params: 6-D DMP parameters.
        forcing: (N, 6) forcing, e.g. ``pdmp.forcing_mean`` or :func:`pose_forcing` of a demo.
        start_pos: (3,) start position; start_quat: (4,) start orientation (wxyz).
        goal_pos: (3,) goal position; goal_quat: (4,) goal orientation (wxyz; its sign is irrelevant).
        endpoint_exact: static; shift the attractor so that the last step lands exactly on the goal
            (:func:`jaxhybrid.primitives.dmp.endpoint_goal`); else the attractor is the goal itself.
        start_tangent_near: optional (3,): lift the start's coordinates to the branch nearest these
            (e.g. the demonstrations' start coordinates, for motions turning more than 180 degrees);
            ``None`` keeps the principal branch (angle <= pi).

    Returns:
        A :class:`PosePath`. Vmappable over every array argument.
    """
    start_quat, goal_quat = jnp.asarray(start_quat), jnp.asarray(goal_quat)
    goal_quat = align_hemisphere(goal_quat, start_quat)
    y_rot = orientation_coordinates(start_quat, goal_quat)
    if start_tangent_near is not None:
        y_rot = lift_rotvec(y_rot, jnp.asarray(start_tangent_near, y_rot.dtype))
    y0 = jnp.concatenate([jnp.asarray(start_pos), y_rot]).astype(forcing.dtype)
    goal = jnp.concatenate([jnp.asarray(goal_pos, forcing.dtype), jnp.zeros(3, forcing.dtype)])
    attractor = endpoint_goal(affine_rollout(params, forcing), y0, goal) if endpoint_exact else goal
    traj = rollout(params, y0, attractor, forcing)
    tangent = traj.position[:, 3:]
    return PosePath(position=traj.position[:, :3], quat=orientation_from_coordinates(tangent, goal_quat),
                    tangent=tangent, velocity=traj.velocity, goal_quat=goal_quat, attractor=attractor)


def mean_pose_rollout(pdmp: ProbDMP, start_pos, start_quat, goal_pos, goal_quat, *, endpoint_exact: bool = True,
                      start_tangent_near=None) -> PosePath:
    """:func:`pose_rollout` with the GMR mean forcing (the most likely reproduction)."""
    return pose_rollout(pdmp.params, pdmp.forcing_mean, start_pos, start_quat, goal_pos, goal_quat,
                        endpoint_exact=endpoint_exact, start_tangent_near=start_tangent_near)


def pose_path_covariance(pdmp: ProbDMP) -> Array:
    """(N, 6, 6) covariance of :math:`(x_n, y_n)` from GMR's forcing covariance (module docstring).

    One Euler step is :math:`z_n = A z_{n-1} + B s_n f_n` on :math:`z = (y, \\dot y)` (12-D), with
    the forcing at each step an independent :math:`\\mathcal{N}(\\hat f_n, \\hat\\Sigma^f_n)`, so
    :math:`P_n = A P_{n-1} A^T + s_n^2 B \\hat\\Sigma^f_n B^T`, :math:`P_0 = 0` (start and goal given).
    """
    p = pdmp.params
    dim = p.kp.shape[0]
    dt = p.dt
    c_p, c_v, c_f = -p.kp / p.tau**2, -p.kv / p.tau, 1.0 / p.tau**2
    a = jnp.block([[jnp.diag(1.0 + c_p * dt * dt), jnp.diag(dt + c_v * dt * dt)],
                   [jnp.diag(c_p * dt), jnp.diag(1.0 + c_v * dt)]])
    b = jnp.concatenate([jnp.eye(dim) * (dt * dt * c_f), jnp.eye(dim) * (dt * c_f)], axis=0).astype(a.dtype)

    def step(cov, xs):
        s, sigma_f = xs
        cov = a @ cov @ a.T + (s * s) * (b @ sigma_f @ b.T)
        return cov, cov[:dim, :dim]

    cov0 = jnp.zeros((2 * dim, 2 * dim), a.dtype)
    _, covs = jax.lax.scan(step, cov0, (pdmp.phase[1:], pdmp.forcing_cov[1:]))
    return jnp.concatenate([jnp.zeros((1, dim, dim), a.dtype), covs], axis=0)


# ---------------------------------------------------------------- eager entry point


def check_pose_demos(positions, quats, *, quat_order: str) -> tuple[np.ndarray, np.ndarray]:
    """Validate pose demonstrations eagerly; return (M, N, 3) positions and continuous wxyz quaternions.

    Raises:
        InvalidInputError: naming ``positions``, ``quats`` or ``quats.order``: shapes, NaN, a
            quaternion not unit length, an order not stated, or consecutive samples of a demo more
            than :data:`MAX_STEP_ANGLE` apart.
    """
    positions = as_finite_array("positions", positions, ndim=3)
    if positions.shape[-1] != 3 or positions.shape[1] < 2:
        raise InvalidInputError("positions", f"expected shape (M, N, 3) with N >= 2, got {positions.shape}")
    quats = check_quaternion("quats", quats, quat_order)
    if quats.shape != positions.shape[:2] + (4,):
        raise InvalidInputError("quats", f"expected shape {positions.shape[:2] + (4,)} (one orientation per "
                                         f"position sample), got {quats.shape}")
    quats = np.stack([np.asarray(make_continuous(jnp.asarray(q))) for q in quats])
    steps = np.asarray(quat_angle(quats[:, 1:], quats[:, :-1]))
    if steps.size and np.any(steps > MAX_STEP_ANGLE):
        m, n = np.unravel_index(int(np.argmax(steps)), steps.shape)
        raise InvalidInputError("quats", f"demo {m} turns {np.degrees(steps[m, n]):.1f} degrees between samples {n} "
                                         f"and {n + 1}; the orientation coordinates are lifted continuously along each "
                                         f"demo, which needs consecutive samples less than "
                                         f"{np.degrees(MAX_STEP_ANGLE):.0f} degrees apart (resample more finely)")
    return positions, quats


_fit_jit = jax.jit(fit_prob_pose_dmp, static_argnames=("num_components", "em_config"))


def fit_prob_pose_dmp_checked(params: DMPParams, positions, quats, num_components: int = 4, *, quat_order: str,
                              em_config: EMConfig = EMConfig(), reg=1e-4) -> tuple[ProbDMP, EMInfo]:
    """:func:`fit_prob_pose_dmp` after :func:`check_pose_demos` (eager; ``quat_order`` is required)."""
    if params.kp.shape != (6,):
        raise InvalidInputError("params", f"a pose DMP has 6 dimensions (3 position, 3 rotation), got {params.kp.shape[0]}")
    positions, quats = check_pose_demos(positions, quats, quat_order=quat_order)
    num_components = integer("num_components", num_components, minimum=1)
    if positions.shape[0] * positions.shape[1] < num_components:
        raise InvalidInputError("num_components", f"{num_components} components for {positions.shape[0] * positions.shape[1]} samples")
    dtype = params.dt.dtype
    return _fit_jit(params, jnp.asarray(positions, dtype), jnp.asarray(quats, dtype), num_components=num_components,
                    em_config=em_config, reg=reg)


__all__ = ["MAX_STEP_ANGLE", "pose_coordinates_at", "PosePath", "check_pose_demos", "fit_prob_pose_dmp", "fit_prob_pose_dmp_checked",
           "mean_pose_rollout", "orientation_coordinates", "orientation_from_coordinates", "pose_coordinates",
           "pose_forcing", "pose_path_covariance", "pose_rollout"]
