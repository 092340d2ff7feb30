"""End-effector pose (position + orientation) and the 6-row geometric Jacobian of a chain.

Extends :class:`~jaxhybrid.kinematics.chain.ChainKinematics` (which gives the position and the 3 position
rows) by the orientation of the end-effector frame (a site's frame, or a body's frame) and the
rotational rows of the Jacobian:

.. math:: R_{world,ee}(q) = R_{world,D-1}(q)\\, M_{D-1}(q_{D-1})\\, C_{ee},\\qquad
          J = \\begin{bmatrix} z_i \\times (p_{ee} - p_i) \\\\ z_i \\end{bmatrix} \\text{ (hinge)},\\quad
          \\begin{bmatrix} z_i \\\\ 0 \\end{bmatrix} \\text{ (slide)}

in MuJoCo's convention (``mj_jacSite``/``mj_jacBody``: rows 0-2 ``jacp``, rows 3-5 ``jacr``, the
angular velocity in the world frame). The constant :math:`C_{ee}` (the end-effector frame in the
last joint frame after its motion) is computed on the host, once, from MuJoCo C's forward
kinematics at one posture; it does not depend on q.

:func:`pose_frames` extends the chain walk of :func:`jaxhybrid.kinematics.chain.chain_frames` (the same
arithmetic, so the position and its rows are the chain backend's, tested) and works on joint-major
``q`` (D, *B) of any batch shape like it; the program does not grow with D.
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from jaxhybrid.kinematics.chain import ChainKinematics, _expand, _matmul, chain_frames, position_rows
from jaxhybrid.primitives.quaternion import matrix_entries_to_quat, positive_hemisphere


#: Entries of the derived end-effector rotation this close to 0 or +-1 are set to exactly that
#: (they come out of a float64 product of rotations with ~1e-16 round-off).
_SNAP_TOL = 1e-12


@dataclasses.dataclass(frozen=True)
class PoseKinematics:
    """Chain kinematics with the end-effector orientation (pytree; array fields are leaves).

    Attributes:
        chain: the position backend (its constants, limits and joint metadata).
        ee_rot: (3, 3) end-effector frame in the last joint frame after its motion.
    """

    chain: ChainKinematics
    ee_rot: np.ndarray

    @property
    def num_dofs(self) -> int:
        """Number D of joints (static)."""
        return self.chain.num_dofs

    @property
    def lower(self):
        return self.chain.lower

    @property
    def upper(self):
        return self.chain.upper

    def fk_pose(self, q: jax.Array) -> tuple[jax.Array, jax.Array]:
        """End-effector position (3,) and orientation (4,) wxyz with w >= 0 at ``q`` (D,)."""
        q = jnp.asarray(q)
        if q.shape != (self.num_dofs,):
            from jaxhybrid.errors import InvalidInputError

            raise InvalidInputError("q", f"expected shape ({self.num_dofs},), got {q.shape}")
        frames = pose_frames(self, q)
        pos, rot = frames.pos, frames.rot
        return pos, positive_hemisphere(jnp.stack(matrix_entries_to_quat([[rot[r, c] for c in range(3)] for r in range(3)])))

    def pose_jacobian(self, q: jax.Array) -> jax.Array:
        """(6, D) geometric Jacobian, rows: linear velocity (3), angular velocity (3), world frame."""
        return self.fk_pose_and_jacobian(q)[2]

    def fk_pose_and_jacobian(self, q: jax.Array) -> tuple[jax.Array, jax.Array, jax.Array]:
        """Position (3,), rotation matrix (3, 3) and Jacobian (6, D) at one ``q`` (D,); callers vmap."""
        q = jnp.asarray(q)
        if q.shape != (self.num_dofs,):
            from jaxhybrid.errors import InvalidInputError

            raise InvalidInputError("q", f"expected shape ({self.num_dofs},), got {q.shape}")
        return fk_pose_jacobian(self, q)


jax.tree_util.register_dataclass(PoseKinematics)


class PoseFrames(NamedTuple):
    """What the pose and the 6-row Jacobian are made from, joint-major and batch-last.

    Attributes:
        axes: (D, 3, *B) each joint's world axis.
        anchors: (D, 3, *B) each joint's world anchor.
        pos: (3, *B) the end-effector position.
        rot: (3, 3, *B) the end-effector rotation (world frame).
    """

    axes: jax.Array
    anchors: jax.Array
    pos: jax.Array
    rot: jax.Array


def pose_frames(pkin: PoseKinematics, q: jax.Array) -> PoseFrames:
    """The chain walk and the end-effector pose at joint-major ``q`` (D, *B).

    A loop that carries these arrays from step to step (instead of recomputing them in every
    consumer) evaluates the chain once per step; :func:`pose_jacobian_from_frames` assembles the
    rows from them.
    """
    f = chain_frames(pkin.chain, q)
    rot = _matmul(f.rot, jnp.asarray(pkin.ee_rot, q.dtype), q.ndim - 1)
    return PoseFrames(axes=f.axes, anchors=f.anchors, pos=f.ee_pos, rot=rot)


def pose_jacobian_from_frames(pkin: PoseKinematics, frames: PoseFrames) -> jax.Array:
    """The (6, D, *B) geometric Jacobian from :func:`pose_frames`' arrays (rows jacp, jacr)."""
    lin = position_rows(pkin.chain, frames.axes, frames.anchors, frames.pos)
    hinge = _expand(jnp.asarray(pkin.chain.hinge_mask), frames.axes.ndim - 1)
    ang = jnp.swapaxes(jnp.where(hinge, frames.axes, 0.0), 0, 1)
    return jnp.concatenate([lin, ang], axis=0)


def fk_pose_jacobian(pkin: PoseKinematics, q: jax.Array) -> tuple[jax.Array, jax.Array, jax.Array]:
    """Position (3, *B), rotation (3, 3, *B) and 6-row Jacobian (6, D, *B) at ``q`` (D, *B)."""
    frames = pose_frames(pkin, q)
    return frames.pos, frames.rot, pose_jacobian_from_frames(pkin, frames)


# ---------------------------------------------------------------- host side


def _last_joint_rotation(kin: ChainKinematics, q: np.ndarray) -> np.ndarray:
    """Rotation of the last joint frame after its motion at ``q`` (float64 NumPy)."""
    rot_m = None
    for i, kind in enumerate(kin.joint_types):
        rot = np.asarray(kin.frame_rot[i], dtype=float) if rot_m is None else rot_m @ np.asarray(kin.frame_rot[i])
        if kind == "hinge":
            c, s = np.cos(q[i]), np.sin(q[i])
            rot_m = rot @ np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        else:
            rot_m = rot
    return rot_m


def reference_pose_and_jacobian(robot, q) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """MuJoCo C reference: position (3,), rotation matrix (3, 3) and (6, D) Jacobian, float64.

    ``mj_kinematics`` + ``mj_comPos`` + ``mj_jacSite`` / ``mj_jacBody`` (rows jacp, jacr) and
    ``site_xmat`` / ``xmat``.
    """
    m = robot.model
    d = mujoco.MjData(m)
    d.qpos[:] = robot.full_qpos(q)
    mujoco.mj_kinematics(m, d)
    mujoco.mj_comPos(m, d)
    jacp, jacr = np.zeros((3, m.nv)), np.zeros((3, m.nv))
    if robot.ee_kind == "site":
        mujoco.mj_jacSite(m, d, jacp, jacr, robot.ee_id)
        pos, mat = d.site_xpos[robot.ee_id].copy(), d.site_xmat[robot.ee_id].reshape(3, 3).copy()
    else:
        mujoco.mj_jacBody(m, d, jacp, jacr, robot.ee_id)
        pos, mat = d.xpos[robot.ee_id].copy(), d.xmat[robot.ee_id].reshape(3, 3).copy()
    return pos, mat, np.vstack([jacp, jacr])[:, list(robot.dof_adr)]


def pose_kinematics(robot, kin: ChainKinematics | None = None) -> PoseKinematics:
    """Build the :class:`PoseKinematics` of a :class:`~jaxhybrid.kinematics.robot.Robot` (host side, eager).

    Args:
        robot: the robot (MuJoCo model, end-effector site or body).
        kin: its chain backend, ``robot.chain()`` if ``None``.

    Examples:
        >>> from jaxhybrid.kinematics.robot import planar_arm
        >>> pkin = pose_kinematics(planar_arm(3))
        >>> pkin.pose_jacobian(np.zeros(3)).shape
        (6, 3)
    """
    kin = robot.chain() if kin is None else kin
    lo = np.where(np.isfinite(robot.lower), robot.lower, -1.0)
    hi = np.where(np.isfinite(robot.upper), robot.upper, 1.0)
    q = np.clip(np.asarray(robot.q_start, dtype=float), lo, hi)
    _, mat, _ = reference_pose_and_jacobian(robot, q)
    ee_rot = _last_joint_rotation(kin, q).T @ mat
    for exact in (0.0, 1.0, -1.0):  # exact constants fold away at trace time (see jaxhybrid.kinematics.chain)
        ee_rot[np.abs(ee_rot - exact) < _SNAP_TOL] = exact
    return PoseKinematics(chain=kin, ee_rot=ee_rot)
