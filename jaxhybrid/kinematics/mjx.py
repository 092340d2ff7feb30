"""MJX kinematics backend: the same interface as :mod:`jaxhybrid.kinematics.chain`, through ``mujoco.mjx``.

Forward kinematics runs ``mjx.kinematics`` on the whole model (any tree; held joints at their
values). The position Jacobian is chosen by a static setting:

- ``"geometric"`` (default): :math:`z_i \\times (p_{ee} - p_i)` / :math:`z_i` from MJX's joint
  anchors and axes (``xanchor``, ``xaxis``), exact and cheap;
- ``"mjx"``: ``mjx.com_pos`` + ``mjx.jac`` (MJX's own ``mj_jac``);
- ``"jacfwd"``: ``jax.jacfwd`` of the position (slow to compile on CPU, see PERF-NOTES).

All three are differentiable. Much slower than the chain backend on CPU; use it for general trees
or as a cross-check.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
from mujoco import mjx

from jaxhybrid.errors import InvalidInputError

JACOBIAN_METHODS = ("geometric", "mjx", "jacfwd")


@dataclasses.dataclass(frozen=True)
class MjxKinematics:
    """Kinematics of a robot's chain through ``mujoco.mjx`` (pytree; array fields are leaves).

    Attributes:
        model: the ``mjx.Model``.
        data: an ``mjx.Data`` template.
        qpos_held: (nq,) qpos with the held joints at their values.
        lower, upper: (D,) joint limits.
        qpos_adr, dof_adr, joint_ids: static (D,) addresses / ids of the chain joints.
        joint_types: static (D,) ``"hinge"`` / ``"slide"``.
        ee_kind, ee_id, ee_body: static end-effector description.
        jacobian_method: static, one of :data:`JACOBIAN_METHODS`.
    """

    model: mjx.Model
    data: mjx.Data
    qpos_held: jax.Array
    lower: np.ndarray
    upper: np.ndarray
    qpos_adr: tuple[int, ...] = dataclasses.field(metadata=dict(static=True))
    dof_adr: tuple[int, ...] = dataclasses.field(metadata=dict(static=True))
    joint_ids: tuple[int, ...] = dataclasses.field(metadata=dict(static=True))
    joint_types: tuple[str, ...] = dataclasses.field(metadata=dict(static=True))
    ee_kind: str = dataclasses.field(metadata=dict(static=True))
    ee_id: int = dataclasses.field(metadata=dict(static=True))
    ee_body: int = dataclasses.field(metadata=dict(static=True))
    jacobian_method: str = dataclasses.field(default="geometric", metadata=dict(static=True))

    @property
    def num_dofs(self) -> int:
        """Number D of chain joints (static)."""
        return len(self.joint_types)

    def _data(self, q: jax.Array) -> mjx.Data:
        q = jnp.asarray(q)
        if q.shape != (self.num_dofs,):
            raise InvalidInputError("q", f"expected shape ({self.num_dofs},), got {q.shape}")
        qpos = jnp.asarray(self.qpos_held, dtype=q.dtype).at[jnp.array(self.qpos_adr)].set(q)
        return mjx.kinematics(self.model, self.data.replace(qpos=qpos))

    def _pos(self, d: mjx.Data) -> jax.Array:
        return d.site_xpos[self.ee_id] if self.ee_kind == "site" else d.xpos[self.ee_id]

    def fk(self, q: jax.Array) -> jax.Array:
        """End-effector position (3,) at ``q`` (D,)."""
        return self._pos(self._data(q))

    def jacobian(self, q: jax.Array) -> jax.Array:
        """Position Jacobian (3, D) at ``q`` (D,)."""
        return self.fk_and_jacobian(q)[1]

    def fk_and_jacobian(self, q: jax.Array) -> tuple[jax.Array, jax.Array]:
        """End-effector position (3,) and position Jacobian (3, D) at ``q`` (D,)."""
        if self.jacobian_method == "jacfwd":
            return self.fk(q), jax.jacfwd(self.fk)(jnp.asarray(q))
        d = self._data(q)
        pos = self._pos(d)
        if self.jacobian_method == "mjx":
            with jax.numpy_rank_promotion("allow"):  # mjx.jac relies on implicit rank promotion
                d = mjx.com_pos(self.model, d)
                jacp, _ = mjx.jac(self.model, d, pos, self.ee_body)
            return pos, jacp[jnp.array(self.dof_adr)].T
        ids = jnp.array(self.joint_ids)
        axes, anchors = d.xaxis[ids], d.xanchor[ids]
        hinge = jnp.array([t == "hinge" for t in self.joint_types])
        cols = jnp.where(hinge[:, None], jnp.cross(axes, pos[None, :] - anchors), axes)
        return pos, cols.T


jax.tree_util.register_dataclass(MjxKinematics)


def mjx_from_robot(robot, jacobian: str = "geometric") -> MjxKinematics:
    """Build the MJX backend of a :class:`~jaxhybrid.kinematics.robot.Robot` (host side)."""
    if jacobian not in JACOBIAN_METHODS:
        raise InvalidInputError("jacobian", f"unknown method {jacobian!r}; valid: {', '.join(JACOBIAN_METHODS)}")
    m = robot.model
    try:
        model = mjx.put_model(m)
    except NotImplementedError as exc:
        from jaxhybrid.errors import ModelError

        raise ModelError(f"mujoco.mjx does not support this model: {exc}") from None
    ee_body = int(m.site_bodyid[robot.ee_id]) if robot.ee_kind == "site" else robot.ee_id
    return MjxKinematics(
        model=model, data=mjx.make_data(model), qpos_held=jnp.asarray(robot.qpos_held),
        lower=np.asarray(robot.lower, dtype=float), upper=np.asarray(robot.upper, dtype=float),
        qpos_adr=tuple(robot.qpos_adr), dof_adr=tuple(robot.dof_adr), joint_ids=tuple(robot.joint_ids),
        joint_types=tuple(robot.joint_types), ee_kind=robot.ee_kind, ee_id=int(robot.ee_id),
        ee_body=ee_body, jacobian_method=jacobian)
