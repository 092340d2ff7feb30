"""Dynamic movement primitives (paper eq. 1) and their Euler rollout (the steps of eq. 7 / 10).

The transformation system, in the tau-scaled form, per dimension (diagonal gains):

.. math:: \\tau^2 \\ddot y = K^p (g - y) - \\tau K^v \\dot y + s f, \\qquad s = \\exp(-\\alpha t / \\tau)

discretised with the semi-implicit Euler scheme used throughout jaxhybrid, for n = 1..N-1:

.. math::
    \\ddot y_n = (K^p (g - y_{n-1}) - \\tau K^v \\dot y_{n-1} + s_n f_n) / \\tau^2, \\quad
    \\dot y_n = \\dot y_{n-1} + \\ddot y_n\\,\\Delta t, \\quad
    y_n = y_{n-1} + \\dot y_{n-1}\\Delta t + \\ddot y_n \\Delta t^2

with :math:`y_0` given, :math:`\\dot y_0` given or zero and :math:`\\ddot y_0 = 0`.
The scheme is linear in :math:`(y_0, g, \\dot y_0, f)`; :func:`affine_rollout` gives the closed form
coefficients once so that rollouts towards many goals are one broadcasted product.

Defaults of :func:`make_dmp_params` and why:

* ``alpha = 4``: the phase reaches :math:`s = e^{-4} \\approx 0.018` at :math:`t = \\tau`, i.e. the
  forcing term has faded to ~2 % at the end of a demonstration when ``tau`` is set to its duration,
  while keeping :math:`1/s` (which scales the extracted forcing) below ~55.
* ``kp = 400`` (so ``kv = 40``): in real time the spring has natural frequency
  :math:`\\sqrt{K^p}/\\tau = 20/\\tau`, a time constant of a twentieth of the movement. The
  homogeneous response has then decayed to ~1e-7 of the start offset at ``t = tau`` (with
  ``kp = 100`` it is still 6e-4, i.e. ~0.5 mm at the hand for a 1-rad joint move), so a rollout
  towards a *new* goal has converged by its last step -- the executed joint trajectory must.
  With ``dt = tau / (N-1)`` and N >= 100 the Euler step stays far inside its stability region.
* ``kv = 2 sqrt(kp)``: critical damping of the tau-scaled system (damping ratio
  :math:`K^v / (2\\sqrt{K^p}) = 1`), no overshoot.

Examples:
    >>> import jax.numpy as jnp
    >>> from jaxhybrid.primitives.dmp import make_dmp_params, rollout
    >>> params = make_dmp_params(2, tau=1.0, dt=0.01)
    >>> traj = rollout(params, jnp.zeros(2), jnp.ones(2), jnp.zeros((101, 2)))
    >>> traj.position.shape
    (101, 2)
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

from jaxhybrid._validate import integer, positive, scalar
from jaxhybrid.errors import InvalidInputError

Array = jax.Array

DEFAULT_ALPHA = 4.0
DEFAULT_KP = 400.0


class DMPParams(NamedTuple):
    """Parameters of a D-dimensional DMP (eq. 1), all arrays (traced, vmappable).

    Attributes:
        tau: () temporal scaling (seconds; the movement duration by convention).
        alpha: () phase decay rate.
        kp: (D,) stiffness gains.
        kv: (D,) damping gains (of the tau-scaled form).
        dt: () integration step (seconds).
    """

    tau: Array
    alpha: Array
    kp: Array
    kv: Array
    dt: Array


def make_dmp_params(dim: int, *, tau=7.0, alpha=DEFAULT_ALPHA, kp=DEFAULT_KP, kv=None, dt) -> DMPParams:
    """Build validated :class:`DMPParams` (eager).

    Args:
        dim: number of DMP dimensions D >= 1.
        tau: temporal scaling > 0 (the movement duration, in seconds).
        alpha: phase decay in (0, 40] (default 4: :math:`s(\\tau) \\approx 0.018`, see the module docstring).
        kp: stiffness > 0, scalar or (D,) (default 400, see the module docstring).
        kv: damping > 0, scalar or (D,); ``None`` gives the critically damped :math:`2\\sqrt{K^p}`.
        dt: integration step > 0 (seconds), at most ``tau``, and small enough for the Euler scheme
            to be stable with these gains (checked: spectral radius of the step map <= 1).

    Returns:
        The parameters, in the default float dtype.

    Raises:
        InvalidInputError: naming the offending field (e.g. ``dt`` larger than ``tau``).
    """
    dim = integer("dim", dim, minimum=1)
    for name, value in (("tau", tau), ("alpha", alpha), ("dt", dt)):
        scalar(name, value)
        positive(name, value)
    if float(alpha) > _MAX_ALPHA:
        raise InvalidInputError("alpha", f"= {float(alpha):g} makes the phase s(tau) = exp(-alpha) ~ {np.exp(-float(alpha)):.1e}: the "
                                         f"extracted forcing (divided by s) overflows float32; use alpha <= {_MAX_ALPHA:g} (default 4)")
    if float(dt) > float(tau):
        raise InvalidInputError("dt", f"is {float(dt):g} s, longer than the movement duration tau = {float(tau):g} s "
                                      "(a DMP needs many steps per movement; use dt = tau / (N - 1))")

    def gains(name, value):
        arr = positive(name, value)
        if arr.ndim > 1 or arr.size not in (1, dim):
            raise InvalidInputError(name, f"must be a scalar or have shape ({dim},), got shape {arr.shape}")
        return np.broadcast_to(arr.reshape(-1), (dim,))

    kp_arr = gains("kp", kp)
    kv_arr = 2.0 * np.sqrt(kp_arr) if kv is None else gains("kv", kv)
    _check_euler_stable(float(tau), float(dt), kp_arr, kv_arr)
    f = jnp.result_type(float)
    return DMPParams(
        tau=jnp.asarray(tau, f), alpha=jnp.asarray(alpha, f), kp=jnp.asarray(kp_arr, f), kv=jnp.asarray(kv_arr, f),
        dt=jnp.asarray(dt, f),
    )


_MAX_ALPHA = 40.0  # 1/s(tau) = e^40 ~ 2e17: far beyond any useful phase decay, still finite in float32


def _check_euler_stable(tau: float, dt: float, kp: np.ndarray, kv: np.ndarray) -> None:
    """Raise naming ``dt`` when the homogeneous Euler step map of some dimension grows (radius > 1)."""
    c_p, c_v = -kp / tau**2, -kv / tau
    for i, (a, b) in enumerate(zip(c_p, c_v)):
        step = np.array([[1.0 + a * dt * dt, dt + b * dt * dt], [a * dt, 1.0 + b * dt]])
        radius = float(np.max(np.abs(np.linalg.eigvals(step))))
        if radius > 1.0 + 1e-9:
            raise InvalidInputError("dt", f"= {dt:g} s makes the Euler rollout unstable for dimension {i} (kp = {kp[i]:g}, "
                                          f"kv = {kv[i]:g}, tau = {tau:g}: the step map grows by {radius:.3g} per step); use a "
                                          "smaller dt or smaller gains")


def phase(params: DMPParams, num_steps: int) -> Array:
    """Phase variable :math:`s_n = \\exp(-\\alpha n \\Delta t / \\tau)`, n = 0..N-1.

    Args:
        params: DMP parameters.
        num_steps: static N.

    Returns:
        (N,) phases, from 1 decreasing.
    """
    n = jnp.arange(num_steps, dtype=params.dt.dtype)
    return jnp.exp(-params.alpha * n * params.dt / params.tau)


class DMPTrajectory(NamedTuple):
    """A rolled-out trajectory.

    Attributes:
        position: (N, D) positions.
        velocity: (N, D) velocities.
        acceleration: (N, D) accelerations (row 0 is zero).
    """

    position: Array
    velocity: Array
    acceleration: Array


def _step_coefficients(params: DMPParams):
    """Per-dimension coefficients of one Euler step: acc = c_p*y + c_v*yd + c_g*g + c_f*(s f)."""
    inv_tau2 = 1.0 / jnp.square(params.tau)
    c_p = -params.kp * inv_tau2
    c_v = -params.kv / params.tau
    return c_p, c_v, -c_p, inv_tau2


def rollout(params: DMPParams, y0: Array, goal: Array, forcing: Array, yd0: Array | None = None) -> DMPTrajectory:
    """Integrate the DMP with the Euler scheme of the module docstring (a ``lax.scan``).

    Args:
        params: DMP parameters (D dimensions).
        y0: (D,) start position.
        goal: (D,) goal.
        forcing: (N, D) forcing values :math:`f_n`; ``forcing[0]`` is unused.
        yd0: (D,) start velocity, zero if ``None``.

    Returns:
        A :class:`DMPTrajectory` of N steps.
    """
    num_steps = forcing.shape[0]
    y0 = jnp.asarray(y0, forcing.dtype)
    yd0 = jnp.zeros_like(y0) if yd0 is None else jnp.asarray(yd0, forcing.dtype)
    c_p, c_v, c_g, c_f = _step_coefficients(params)
    dt = params.dt
    drive = (c_g * goal)[None, :] + c_f * phase(params, num_steps)[1:, None] * forcing[1:]  # (N-1, D)

    def step(carry, u):
        y, yd = carry
        acc = c_p * y + c_v * yd + u
        y_new = y + yd * dt + acc * (dt * dt)
        yd_new = yd + acc * dt
        return (y_new, yd_new), (y_new, yd_new)

    # Minimal carry and outputs, no unrolling: measured fastest on CPU (see bench_core.py). The
    # accelerations are recomputed after the scan with the very same arithmetic.
    _, (pos, vel) = lax.scan(step, (y0, yd0), drive)
    pos = jnp.concatenate([y0[None], pos], axis=0)
    vel = jnp.concatenate([yd0[None], vel], axis=0)
    acc = c_p[None, :] * pos[:-1] + c_v[None, :] * vel[:-1] + drive
    return DMPTrajectory(position=pos, velocity=vel, acceleration=jnp.concatenate([jnp.zeros_like(y0)[None], acc], axis=0))


def extract_forcing(
    params: DMPParams,
    positions: Array,
    goal: Array | None = None,
    velocities: Array | None = None,
    accelerations: Array | None = None,
) -> Array:
    """Forcing term that reproduces a demonstration.

    With ``velocities`` and ``accelerations`` both ``None``, finite differences consistent with the
    Euler scheme are used (:math:`\\dot y_n = (y_n - y_{n-1})/\\Delta t`, :math:`\\dot y_0 = 0`,
    :math:`\\ddot y_n = (\\dot y_n - \\dot y_{n-1})/\\Delta t`) and

    .. math:: f_n = (\\tau^2 \\ddot y_n - K^p (g - y_{n-1}) + \\tau K^v \\dot y_{n-1}) / s_n, \\quad f_0 := f_1,

    so that ``rollout(params, positions[0], goal, f)`` reproduces ``positions`` to round-off.
    If either derivative is given, the continuous form
    :math:`f_n = (\\tau^2 \\ddot y_n - K^p (g - y_n) + \\tau K^v \\dot y_n)/s_n` is used, the missing one
    obtained by ``jnp.gradient`` (central differences).

    Args:
        params: DMP parameters (D dimensions).
        positions: (N, D) demonstrated positions, N >= 2.
        goal: (D,) goal, ``positions[-1]`` if ``None``.
        velocities: optional (N, D) velocities.
        accelerations: optional (N, D) accelerations.

    Returns:
        (N, D) forcing values.
    """
    num_steps = positions.shape[0]
    goal = positions[-1] if goal is None else goal
    s = phase(params, num_steps)[:, None]
    tau, dt = params.tau, params.dt
    kp, kv, goal = params.kp[None, :], params.kv[None, :], goal[None, :]
    if velocities is None and accelerations is None:
        vel = jnp.concatenate([jnp.zeros_like(positions[:1]), jnp.diff(positions, axis=0) / dt], axis=0)
        acc = jnp.diff(vel, axis=0) / dt  # acc_n for n = 1..N-1
        f = (tau**2 * acc - kp * (goal - positions[:-1]) + tau * kv * vel[:-1]) / s[1:]
        return jnp.concatenate([f[:1], f], axis=0)
    vel = jnp.gradient(positions, dt, axis=0) if velocities is None else velocities
    acc = jnp.gradient(vel, dt, axis=0) if accelerations is None else accelerations
    return (tau**2 * acc - kp * (goal - positions) + tau * kv * vel) / s


class AffineRollout(NamedTuple):
    """Coefficients of a rolled-out quantity as an affine function of (y0, goal, yd0).

    ``value_n = start_n * y0 + goal_n * g + start_velocity_n * yd0 + offset_n`` elementwise per
    dimension (diagonal gains); see :func:`apply_affine`.

    Attributes:
        start: (N, D) coefficient of the start position.
        goal: (N, D) coefficient of the goal.
        start_velocity: (N, D) coefficient of the start velocity.
        offset: (N, D) contribution of the forcing term.
    """

    start: Array
    goal: Array
    start_velocity: Array
    offset: Array


class AffineTrajectory(NamedTuple):
    """Affine coefficients of position, velocity and acceleration (see :func:`affine_trajectory`)."""

    position: AffineRollout
    velocity: AffineRollout
    acceleration: AffineRollout


def affine_trajectory(params: DMPParams, forcing: Array) -> AffineTrajectory:
    """Closed-form coefficients of the whole :func:`rollout` as affine functions of (y0, g, yd0).

    By linearity, the four coefficient sets are the rollouts of the unit start, the unit goal, the
    unit start velocity (all without forcing) and of the forcing alone (from rest at zero), run as
    one vmapped scan.

    Args:
        params: DMP parameters (D dimensions).
        forcing: (N, D) forcing values (row 0 unused).

    Returns:
        An :class:`AffineTrajectory`, every field (N, D).
    """
    dim = forcing.shape[-1]
    ones, zeros = jnp.ones(dim, forcing.dtype), jnp.zeros(dim, forcing.dtype)
    y0s = jnp.stack([ones, zeros, zeros, zeros])
    goals = jnp.stack([zeros, ones, zeros, zeros])
    yd0s = jnp.stack([zeros, zeros, ones, zeros])
    scales = jnp.asarray([0.0, 0.0, 0.0, 1.0], forcing.dtype)

    def one(y0, g, yd0, scale):
        return rollout(params, y0, g, scale * forcing, yd0)

    traj = jax.vmap(one)(y0s, goals, yd0s, scales)
    return AffineTrajectory(*(AffineRollout(*field) for field in traj))


def affine_rollout(params: DMPParams, forcing: Array) -> AffineRollout:
    """Closed-form position coefficients of :func:`rollout` (see :func:`affine_trajectory`).

    Args:
        params: DMP parameters (D dimensions).
        forcing: (N, D) forcing values (row 0 unused).

    Returns:
        An :class:`AffineRollout`, every field (N, D).
    """
    return affine_trajectory(params, forcing).position


def apply_affine(aff: AffineRollout, y0: Array, goal: Array, yd0: Array | None = None) -> Array:
    """Evaluate affine rollout coefficients for given start, goal and start velocity.

    Args:
        aff: coefficients, fields (N, D).
        y0: (..., D) start positions.
        goal: (..., D) goals; leading axes of ``y0``, ``goal`` and ``yd0`` broadcast together.
        yd0: (..., D) start velocities, zero if ``None``.

    Returns:
        (..., N, D), e.g. goal (B, D) gives (B, N, D).
    """
    terms = [(aff.start, jnp.asarray(y0)), (aff.goal, jnp.asarray(goal))]
    if yd0 is not None:
        terms.append((aff.start_velocity, jnp.asarray(yd0)))
    rank = max(v.ndim for _, v in terms) + 1

    def lift(a):  # explicit leading axes (rank promotion may be set to "raise")
        return a.reshape((1,) * (rank - a.ndim) + a.shape)

    out = lift(aff.offset)
    for coef, value in terms:
        out = out + lift(coef) * lift(value[..., None, :])
    return out


def endpoint_goal(aff: AffineRollout, y0: Array, goal: Array, yd0: Array | None = None) -> Array:
    """Attractor that makes the finite-horizon rollout *end* exactly at ``goal``.

    A DMP only converges to its attractor as ``s -> 0``; after a finite horizon a GMR forcing term
    that does not vanish exactly at the end leaves a constant offset (measured on COMAN: ~2 mm at
    the hand, ~8 mrad in a joint, the same for every goal). Because a rollout is affine in its goal,
    the attractor that removes it is closed form: solve ``start_N y0 + goal_N g' + start_velocity_N
    yd0 + offset_N = goal`` for ``g'``. For a forcing term that vanishes at the end (the exact
    reproduction of a demo) ``g' = goal`` up to round-off.

    Args:
        aff: position coefficients (N, D) from :func:`affine_rollout`.
        y0, goal: (..., D); yd0: (..., D) or ``None``.

    Returns:
        (..., D) the attractor to pass to :func:`apply_affine` / :func:`rollout`.
    """
    y0, goal = jnp.asarray(y0), jnp.asarray(goal)
    rest = aff.offset[-1] + aff.start[-1] * y0
    if yd0 is not None:
        rest = rest + aff.start_velocity[-1] * jnp.asarray(yd0)
    return (goal - rest) / aff.goal[-1]
