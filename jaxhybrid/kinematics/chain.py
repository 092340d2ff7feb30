"""Chain kinematics backend: forward kinematics and geometric position Jacobian in pure JAX.

The chain of a :class:`~jaxhybrid.kinematics.robot.Robot` is compiled once, on the host, from the MuJoCo
model (``body_pos``, ``body_quat``, ``jnt_pos``, ``jnt_axis``, ``qpos0``, ``site_pos``...): held
joints and fixed bodies are folded into constant transforms, and every chain joint gets a *joint
frame* whose z axis is the joint axis and whose origin is the joint anchor. Then

.. math:: T_{world,i}(q) = T_{world,i-1}(q)\\, M_{i-1}(q_{i-1})\\, C_i,\\qquad
          p_{ee} = T_{world,D-1}\\, M_{D-1}(q_{D-1})\\, c_{ee}

with :math:`M` a rotation about (hinge) or translation along (slide) the local z axis and
:math:`C_i` constant. The geometric position Jacobian column of joint i is
:math:`z_i \\times (p_{ee} - p_i)` for a hinge and :math:`z_i` for a slide (the :math:`J` of
Huang et al. 2018, eq. 6).

Everything is array arithmetic on a joint-major, batch-last layout: ``q`` has shape (D, *B) (B empty
for one configuration, (H,) for the batch-last block of :func:`jaxhybrid.kinematics.ik.ik_pass_batch`), and the
walk down the chain is a ``lax.scan`` over the D joints whose body handles one joint. The traced
program therefore has the same size for every robot (the joint count is a loop trip count), and the
chain's constants (``frame_rot``, ``frame_pos``, ``ee_local``, limits) are ordinary arrays, traced
when the kinematics object is passed through ``jax.jit`` as an argument: two robots with the same
joint layout (count and hinge/slide types) share one compiled program.
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

#: Constants smaller than this (in compiled transforms) are set to exactly 0.
_ZERO_TOL = 1e-14


@dataclasses.dataclass(frozen=True)
class ChainKinematics:
    """Serial-chain kinematics (pytree; array fields are leaves).

    Attributes:
        frame_rot: (D, 3, 3) rotation of joint frame i in joint frame i-1 after its motion
            (frame 0: in the world frame).
        frame_pos: (D, 3) origin (anchor) of joint frame i, same frames.
        ee_local: (3,) end-effector point in the last joint frame after its motion.
        lower, upper: (D,) joint limits.
        joint_types: (D,) static ``"hinge"`` / ``"slide"``.
        joint_names: (D,) static names (for messages).
    """

    frame_rot: np.ndarray
    frame_pos: np.ndarray
    ee_local: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    joint_types: tuple[str, ...] = dataclasses.field(metadata=dict(static=True))
    joint_names: tuple[str, ...] = dataclasses.field(metadata=dict(static=True))

    @property
    def num_dofs(self) -> int:
        """Number D of joints (static)."""
        return len(self.joint_types)

    @property
    def hinge_mask(self) -> np.ndarray:
        """(D,) static bool: joint i is a hinge (else a slide)."""
        return np.array([t == "hinge" for t in self.joint_types], dtype=bool)

    def fk(self, q: jax.Array) -> jax.Array:
        """End-effector position (3,) for one configuration ``q`` (D,); callers vmap."""
        q = jnp.asarray(q)
        _check_q_shape(q, self.num_dofs)
        return chain_frames(self, q).ee_pos

    def jacobian(self, q: jax.Array) -> jax.Array:
        """Geometric position Jacobian (3, D) at ``q`` (D,)."""
        return self.fk_and_jacobian(q)[1]

    def fk_and_jacobian(self, q: jax.Array) -> tuple[jax.Array, jax.Array]:
        """End-effector position (3,) and position Jacobian (3, D) at ``q`` (D,)."""
        q = jnp.asarray(q)
        _check_q_shape(q, self.num_dofs)
        return fk_jacobian(self, q)


jax.tree_util.register_dataclass(ChainKinematics)


def _check_q_shape(q, num_dofs: int):
    if q.shape != (num_dofs,):
        from jaxhybrid.errors import InvalidInputError

        raise InvalidInputError("q", f"expected shape ({num_dofs},), got {q.shape}")


def sincos(q):
    """``(sin q, cos q)`` with elementwise arithmetic only.

    XLA:CPU evaluates ``jnp.sin``/``jnp.cos`` through scalar library calls that it neither vectorises
    nor fuses; they were ~80 % of the IK pass's time (measured: 1.45 us -> 0.27 us per rollout-step
    at H = 16 with them replaced). Here: reduction to [-pi, pi], Taylor series of q/8 (degree 11/12),
    three double-angle steps. Max abs error 7.5e-15 in float64 and 1.2e-6 in float32 over
    |q| <= 20 (``jnp.sin``: 9.5e-7), checked in the tests.
    """
    q = q - (2.0 * np.pi) * jnp.round(q * (0.5 / np.pi))
    t = q * 0.125
    t2 = t * t
    s = t * (1 - t2 / 6 * (1 - t2 / 20 * (1 - t2 / 42 * (1 - t2 / 72 * (1 - t2 / 110)))))
    c = 1 - t2 / 2 * (1 - t2 / 12 * (1 - t2 / 30 * (1 - t2 / 56 * (1 - t2 / 90 * (1 - t2 / 132)))))
    for _ in range(3):
        s, c = 2.0 * s * c, (c - s) * (c + s)
    return s, c


class ChainFrames(NamedTuple):
    """The walk down the chain at joints ``q`` (D, *B), batch-last.

    Attributes:
        axes: (D, 3, *B) each joint's axis in the world frame.
        anchors: (D, 3, *B) each joint's anchor in the world frame.
        rot: (3, 3, *B) the last joint frame after its motion (world frame).
        pos: (3, *B) its origin.
        ee_pos: (3, *B) the end-effector point.
    """

    axes: jax.Array
    anchors: jax.Array
    rot: jax.Array
    pos: jax.Array
    ee_pos: jax.Array


def _rotate(rot, vec):
    """``rot @ vec`` for (3, 3, *B) and (3, *B) (or (3,) constants), as three broadcast products."""
    return rot[:, 0] * vec[0:1] + rot[:, 1] * vec[1:2] + rot[:, 2] * vec[2:3]


def _expand(x, ndim: int):
    """``x`` with ``ndim`` trailing unit axes (a per-joint constant against batch-last entries)."""
    return jnp.reshape(x, jnp.shape(x) + (1,) * ndim)


def joint_unroll():
    """How far the walk over the joints is unrolled: not at all on a CPU (the program then does not grow
    with D: compile time), fully on an accelerator, where each loop step is a kernel launch (on an H200 the
    rolled walk made the batched IK pass 8-12x slower than the earlier fully unrolled code; compared
    rolled against unrolled by ``experiments/benchmarks/bench_ik.py --unroll both``)."""
    return 1 if jax.default_backend() == "cpu" else True


def chain_frames(kin: ChainKinematics, q: jax.Array) -> ChainFrames:
    r"""Every joint's world axis and anchor and the end-effector point at ``q`` (D, *B).

    One ``lax.scan`` over the joints carries the previous joint frame after its motion (R, p):

    .. math:: R_i = R\,C^{rot}_i,\quad p_i = p + R\,C^{pos}_i,\quad
              R \leftarrow R_i\,\mathrm{Rot}_z(q_i)\ \text{(hinge)},\quad
              p \leftarrow p_i + q_i\, z_i\ \text{(slide)}

    The loop body is one joint's arithmetic, so the program does not grow with D.
    """
    dtype = q.dtype
    batch = q.shape[1:]
    nb = len(batch)
    rot_c = jnp.asarray(kin.frame_rot, dtype)
    pos_c = jnp.asarray(kin.frame_pos, dtype)
    hinge = jnp.asarray(kin.hinge_mask)
    sin, cos = sincos(q)

    def body(carry, xs):
        rot_m, pos_m = carry
        rc, pc, c, s, qi, h = xs
        rot = _matmul(rot_m, rc, nb)
        pos = pos_m + _rotate(rot_m, _expand(pc, nb))
        z = rot[:, 2]
        c = jnp.where(h, c, 1.0)[None]
        s = jnp.where(h, s, 0.0)[None]
        t = jnp.where(h, 0.0, qi)[None]
        x, y = rot[:, 0], rot[:, 1]
        rot_n = jnp.stack([c * x + s * y, c * y - s * x, z], axis=1)
        return (rot_n, pos + t * z), (z, pos)

    eye = jnp.broadcast_to(_expand(jnp.eye(3, dtype=dtype), nb), (3, 3) + batch)
    zero = jnp.zeros((3,) + batch, dtype)
    (rot, pos), (axes, anchors) = jax.lax.scan(body, (eye, zero), (rot_c, pos_c, cos, sin, q, hinge),
                                               unroll=joint_unroll())
    ee_pos = pos + _rotate(rot, _expand(jnp.asarray(kin.ee_local, dtype), nb))
    return ChainFrames(axes=axes, anchors=anchors, rot=rot, pos=pos, ee_pos=ee_pos)


def _matmul(a, b, nb: int):
    """``a @ b`` for a (3, 3, *B) frame and a (3, 3) constant, batch-last."""
    b = _expand(b, nb)
    return jnp.stack([a[:, 0] * b[0:1, c] + a[:, 1] * b[1:2, c] + a[:, 2] * b[2:3, c] for c in range(3)], axis=1)


def cross(a, b):
    """Cross product along axis 1 of two (K, 3, *B) stacks."""
    return jnp.stack([a[:, 1] * b[:, 2] - a[:, 2] * b[:, 1],
                      a[:, 2] * b[:, 0] - a[:, 0] * b[:, 2],
                      a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]], axis=1)


def position_rows(kin: ChainKinematics, axes, anchors, point) -> jax.Array:
    r"""(3, D, *B) geometric position Jacobian of ``point`` (3, *B) from the joint axes and anchors.

    Column i is :math:`z_i \times (p - a_i)` for a hinge and :math:`z_i` for a slide.
    """
    col = cross(axes, point[None] - anchors)
    hinge = _expand(jnp.asarray(kin.hinge_mask), axes.ndim - 1)
    return jnp.swapaxes(jnp.where(hinge, col, axes), 0, 1)


def fk_jacobian(kin: ChainKinematics, q: jax.Array) -> tuple[jax.Array, jax.Array]:
    """End-effector position (3, *B) and position Jacobian (3, D, *B) at ``q`` (D, *B)."""
    frames = chain_frames(kin, q)
    return frames.ee_pos, position_rows(kin, frames.axes, frames.anchors, frames.ee_pos)


# ---------------------------------------------------------------- host-side compilation


def _quat_to_mat(q) -> np.ndarray:
    w, x, y, z = np.asarray(q, dtype=float) / np.linalg.norm(q)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])


def _axis_angle(u, angle) -> np.ndarray:
    u = np.asarray(u, dtype=float)
    k = np.array([[0, -u[2], u[1]], [u[2], 0, -u[0]], [-u[1], u[0], 0]])
    return np.eye(3) + np.sin(angle) * k + (1 - np.cos(angle)) * k @ k


def _align_z(u) -> np.ndarray:
    """A rotation whose third column is the unit vector ``u`` (a signed permutation if u is an axis)."""
    u = np.asarray(u, dtype=float) / np.linalg.norm(u)
    helper = np.eye(3)[int(np.argmin(np.abs(u)))]
    e1 = helper - helper.dot(u) * u
    e1 /= np.linalg.norm(e1)
    return np.column_stack([e1, np.cross(u, e1), u])


def _homog(rot=None, pos=None) -> np.ndarray:
    t = np.eye(4)
    if rot is not None:
        t[:3, :3] = rot
    if pos is not None:
        t[:3, 3] = pos
    return t


def _clean(a: np.ndarray) -> np.ndarray:
    a = np.array(a, dtype=float)
    a[np.abs(a) < _ZERO_TOL] = 0.0
    return a


def chain_from_robot(robot) -> ChainKinematics:
    """Compile a :class:`~jaxhybrid.kinematics.robot.Robot`'s chain into a :class:`ChainKinematics` (host side)."""
    m = robot.model
    ee_body = int(m.site_bodyid[robot.ee_id]) if robot.ee_kind == "site" else robot.ee_id
    bodies = []
    b = ee_body
    while b > 0:
        bodies.append(b)
        b = int(m.body_parentid[b])
    active = {j: i for i, j in enumerate(robot.joint_ids)}
    acc = np.eye(4)  # transform accumulated since the last joint frame (after its motion)
    rots, poss = [], []
    for b in reversed(bodies):
        acc = acc @ _homog(_quat_to_mat(m.body_quat[b]), m.body_pos[b])
        for j in range(int(m.body_jntadr[b]), int(m.body_jntadr[b] + m.body_jntnum[b])):
            axis, anchor = np.array(m.jnt_axis[j], dtype=float), np.array(m.jnt_pos[j], dtype=float)
            hinge = int(m.jnt_type[j]) == 3
            q0 = float(m.qpos0[m.jnt_qposadr[j]])
            if j in active:
                align = _align_z(axis)
                frame = acc @ _homog(pos=anchor if hinge else None) @ _homog(align)
                rots.append(_clean(frame[:3, :3]))
                poss.append(_clean(frame[:3, 3]))
                # undo qpos0 (MuJoCo rotates by qpos - qpos0), the alignment and the anchor offset
                undo = _homog(_axis_angle([0, 0, 1], -q0)) if hinge else _homog(pos=[0, 0, -q0])
                acc = undo @ _homog(align.T) @ _homog(pos=-anchor if hinge else None)
            else:
                val = float(robot.qpos_held[m.jnt_qposadr[j]]) - q0
                if hinge:
                    acc = acc @ _homog(pos=anchor) @ _homog(_axis_angle(axis, val)) @ _homog(pos=-anchor)
                else:
                    acc = acc @ _homog(pos=axis * val)
    local = np.array(m.site_pos[robot.ee_id], dtype=float) if robot.ee_kind == "site" else np.zeros(3)
    ee_local = _clean((acc @ np.append(local, 1.0))[:3])
    return ChainKinematics(
        frame_rot=np.stack(rots), frame_pos=np.stack(poss), ee_local=ee_local,
        lower=np.asarray(robot.lower, dtype=float), upper=np.asarray(robot.upper, dtype=float),
        joint_types=tuple(robot.joint_types), joint_names=tuple(robot.joint_names))
