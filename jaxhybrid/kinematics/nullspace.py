"""Null-space motion parameterisations N(theta) of Huang et al. 2018, eq. 6.

Each is a frozen, hashable dataclass (a static setting of the IK pass) with ``num_params`` and a
pure ``velocity(theta, s, q) -> (D,)`` joint velocity, where ``s`` is the DMP phase of the step
and ``q`` the current joint state. The IK projects it onto the null space of the Jacobian.

Examples:
    >>> import jax.numpy as jnp
    >>> ConstantVelocity(2).velocity(jnp.array([0.1, -0.2]), 0.5, jnp.zeros(2)).tolist()
    [0.10000000149011612, -0.20000000298023224]
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from jaxhybrid._validate import as_finite_array, integer, positive, scalar
from jaxhybrid.errors import InvalidInputError


def _check_dofs(num_dofs) -> int:
    return integer("num_dofs", num_dofs, minimum=1)


def _check_theta(theta: jax.Array, num_params: int, name: str) -> jax.Array:
    theta = jnp.asarray(theta)
    if theta.shape != (num_params,):  # trace-time check, free under jit
        raise InvalidInputError("theta", f"{name} expects shape ({num_params},), got {theta.shape}")
    return theta


@dataclasses.dataclass(frozen=True)
class ConstantVelocity:
    """theta is a constant joint velocity (D,): N(theta) = theta (the paper's reproduction default)."""

    num_dofs: int

    def __post_init__(self):
        object.__setattr__(self, "num_dofs", _check_dofs(self.num_dofs))

    @property
    def num_params(self) -> int:
        return self.num_dofs

    def velocity(self, theta: jax.Array, s: jax.Array, q: jax.Array) -> jax.Array:
        """(D,) joint velocity; ``s`` and ``q`` are unused."""
        del s, q
        return _check_theta(theta, self.num_params, "ConstantVelocity")


@dataclasses.dataclass(frozen=True)
class RBFVelocity:
    """Time-varying velocity: normalised radial-basis weights over the DMP phase.

    .. math:: N(\\theta, s) = \\sum_k \\psi_k(s) W_k / \\sum_k \\psi_k(s),\\quad
              \\psi_k(s) = \\exp(-(s - c_k)^2 / (2 w^2))

    with centres :math:`c_k` evenly spaced on [0, 1] and ``theta`` = W flattened, shape (K*D,)
    (row k = the velocity near centre k).

    Attributes:
        num_dofs: D.
        num_basis: K.
        width: w; default ``None`` = the centre spacing (0.5 for K = 1).
    """

    num_dofs: int
    num_basis: int
    width: float | None = None

    def __post_init__(self):
        object.__setattr__(self, "num_dofs", _check_dofs(self.num_dofs))
        object.__setattr__(self, "num_basis", integer("num_basis", self.num_basis, minimum=1))
        if self.width is not None:
            object.__setattr__(self, "width", float(positive("width", scalar("width", self.width))))

    @property
    def num_params(self) -> int:
        return self.num_basis * self.num_dofs

    def basis(self, s: jax.Array) -> jax.Array:
        """(K,) normalised basis activations at phase ``s`` ()."""
        k = self.num_basis
        centres = np.linspace(0.0, 1.0, k) if k > 1 else np.array([0.5])
        width = self.width if self.width is not None else (1.0 / (k - 1) if k > 1 else 0.5)
        psi = jnp.exp(-0.5 * ((jnp.asarray(s) - centres) / width) ** 2)
        return psi / jnp.sum(psi)

    def velocity(self, theta: jax.Array, s: jax.Array, q: jax.Array) -> jax.Array:
        """(D,) joint velocity at phase ``s``; ``q`` is unused."""
        del q
        w = _check_theta(theta, self.num_params, "RBFVelocity").reshape(self.num_basis, self.num_dofs)
        psi = self.basis(s)
        return jnp.sum(psi[:, None] * w, axis=0)


@dataclasses.dataclass(frozen=True)
class PostureAttractor:
    """Pull towards a preferred posture shifted by theta: N = gain * (q_preferred + theta - q).

    Attributes:
        num_dofs: D.
        gain: attraction gain (1/s), positive.
        q_preferred: (D,) preferred posture as a tuple (hashable).
    """

    num_dofs: int
    gain: float
    q_preferred: tuple

    def __post_init__(self):
        object.__setattr__(self, "num_dofs", _check_dofs(self.num_dofs))
        gain = float(positive("gain", scalar("gain", self.gain)))
        qp = as_finite_array("q_preferred", self.q_preferred, shape=(self.num_dofs,))
        object.__setattr__(self, "q_preferred", tuple(float(v) for v in qp))
        object.__setattr__(self, "gain", gain)

    @property
    def num_params(self) -> int:
        return self.num_dofs

    def velocity(self, theta: jax.Array, s: jax.Array, q: jax.Array) -> jax.Array:
        """(D,) joint velocity; ``s`` is unused."""
        del s
        theta = _check_theta(theta, self.num_params, "PostureAttractor")
        return self.gain * (jnp.asarray(self.q_preferred, dtype=theta.dtype) + theta - q)
