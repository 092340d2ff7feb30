"""Chain kinematics backend: forward kinematics and geometric position Jacobian in pure JAX.

The chain of a :class:`~jaxhybrid.robot.Robot` is compiled once, on the host, from the MuJoCo
model (``body_pos``, ``body_quat``, ``jnt_pos``, ``jnt_axis``, ``qpos0``, ``site_pos``...): held
joints and fixed bodies are folded into constant transforms, and every chain joint gets a *joint
frame* whose z axis is the joint axis and whose origin is the joint anchor. Then

.. math:: T_{world,i}(q) = T_{world,i-1}(q)\\, M_{i-1}(q_{i-1})\\, C_i,\\qquad
          p_{ee} = T_{world,D-1}\\, M_{D-1}(q_{D-1})\\, c_{ee}

with :math:`M` a rotation about (hinge) or translation along (slide) the local z axis and
:math:`C_i` constant. The geometric position Jacobian column of joint i is
:math:`z_i \\times (p_{ee} - p_i)` for a hinge and :math:`z_i` for a slide (the :math:`J` of
Huang et al. 2018, eq. 6).

Everything is written as elementwise scalar arithmetic on the joint entries, so the same code
serves a single configuration (``q`` of shape (D,)) and a batch-last block (``q`` of shape (D, H),
used by :func:`jaxhybrid.ik.ik_pass_batch`). When the constants are concrete at trace time (the
kinematics object is closed over rather than passed as a jit argument), multiplications by exact
zeros and ones are removed while tracing.
"""

from __future__ import annotations

import dataclasses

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

    def fk(self, q: jax.Array) -> jax.Array:
        """End-effector position (3,) for one configuration ``q`` (D,); callers vmap."""
        return self.fk_and_jacobian(q)[0]

    def jacobian(self, q: jax.Array) -> jax.Array:
        """Geometric position Jacobian (3, D) at ``q`` (D,)."""
        return self.fk_and_jacobian(q)[1]

    def fk_and_jacobian(self, q: jax.Array) -> tuple[jax.Array, jax.Array]:
        """End-effector position (3,) and position Jacobian (3, D) at ``q`` (D,)."""
        q = jnp.asarray(q)
        _check_q_shape(q, self.num_dofs)
        qs = [q[i] for i in range(self.num_dofs)]
        pos, jac = fk_jacobian_lists(self, qs)
        pos = jnp.stack([_materialize(x, qs[0]) for x in pos])
        jac = jnp.stack([jnp.stack([_materialize(x, qs[0]) for x in row]) for row in jac])
        return pos, jac


jax.tree_util.register_dataclass(ChainKinematics)


def _check_q_shape(q, num_dofs: int):
    if q.shape != (num_dofs,):
        from jaxhybrid.errors import InvalidInputError

        raise InvalidInputError("q", f"expected shape ({num_dofs},), got {q.shape}")


def _materialize(x, like: jax.Array) -> jax.Array:
    """A Python-float constant (folded at trace time) as an array of ``like``'s shape/dtype."""
    if isinstance(x, float):
        return jnp.full(like.shape, x, dtype=like.dtype)
    return jnp.broadcast_to(x, like.shape).astype(like.dtype)


# ---------------------------------------------------------------- elementwise scalar algebra
# Values are Python floats (trace-time constants) or arrays; exact 0 / 1 constants are folded.


def _mul(a, b):
    if isinstance(a, float):
        if a == 0.0:
            return 0.0
        if a == 1.0:
            return b
        if a == -1.0:
            return _neg(b)
    if isinstance(b, float):
        if b == 0.0:
            return 0.0
        if b == 1.0:
            return a
        if b == -1.0:
            return _neg(a)
    return a * b


def _neg(a):
    return -a


def _add(*terms):
    live = [t for t in terms if not (isinstance(t, float) and t == 0.0)]
    if not live:
        return 0.0
    out = live[0]
    for t in live[1:]:
        out = out + t
    return out


def _sub(a, b):
    return _add(a, _neg(b)) if not (isinstance(b, float) and b == 0.0) else a


def _values(arr):
    """Nested Python floats when ``arr`` is concrete (enables folding), else the traced array."""
    if isinstance(arr, jax.core.Tracer):
        return arr
    return np.asarray(arr, dtype=np.float64).tolist()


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


def chain_frames(kin: ChainKinematics, qs: list) -> tuple[list, list, list, list]:
    """The walk down the chain on per-joint entries, shared by every FK/Jacobian kernel.

    Returns:
        ``(axes, anchors, rot_last, pos_last)``: each joint's world axis and anchor (3 entries each),
        and the last joint frame after its motion (3x3 nested entries, 3 entries).
    """
    rot_c, pos_c = _values(kin.frame_rot), _values(kin.frame_pos)
    axes, anchors = [], []
    rot_m, pos_m = None, None  # frame i-1 after its motion
    for i, kind in enumerate(kin.joint_types):
        if rot_m is None:
            rot = [[rot_c[i][r][c] for c in range(3)] for r in range(3)]
            pos = [pos_c[i][r] for r in range(3)]
        else:
            rot = [[_add(*[_mul(rot_m[r][k], rot_c[i][k][c]) for k in range(3)]) for c in range(3)] for r in range(3)]
            pos = [_add(pos_m[r], *[_mul(rot_m[r][k], pos_c[i][k]) for k in range(3)]) for r in range(3)]
        axis = [rot[r][2] for r in range(3)]
        axes.append(axis)
        anchors.append(pos)
        if kind == "hinge":
            s, c = sincos(qs[i])
            rot_m = [[_add(_mul(c, rot[r][0]), _mul(s, rot[r][1])),
                      _sub(_mul(c, rot[r][1]), _mul(s, rot[r][0])), rot[r][2]] for r in range(3)]
            pos_m = pos
        else:
            rot_m = rot
            pos_m = [_add(pos[r], _mul(qs[i], axis[r])) for r in range(3)]
    return axes, anchors, rot_m, pos_m


def fk_jacobian_lists(kin: ChainKinematics, qs: list) -> tuple[list, list]:
    """FK and Jacobian on per-joint entries (the shared kernel of both batch layouts).

    Args:
        kin: the chain.
        qs: D arrays of a common (batch) shape, ``qs[i]`` the value of joint i.

    Returns:
        ``(pos, jac)``: pos a list of 3 entries, jac 3 lists of D entries (arrays of the batch
        shape, or Python floats for entries that are constant).
    """
    axes, anchors, rot_m, pos_m = chain_frames(kin, qs)
    ee_c = _values(kin.ee_local)
    p_ee = [_add(pos_m[r], *[_mul(rot_m[r][k], ee_c[k]) for k in range(3)]) for r in range(3)]
    jac = [[None] * kin.num_dofs for _ in range(3)]
    for i, kind in enumerate(kin.joint_types):
        z = axes[i]
        if kind == "hinge":
            d = [_sub(p_ee[r], anchors[i][r]) for r in range(3)]
            col = [_sub(_mul(z[1], d[2]), _mul(z[2], d[1])),
                   _sub(_mul(z[2], d[0]), _mul(z[0], d[2])),
                   _sub(_mul(z[0], d[1]), _mul(z[1], d[0]))]
        else:
            col = z
        for r in range(3):
            jac[r][i] = col[r]
    return p_ee, jac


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
    """Compile a :class:`~jaxhybrid.robot.Robot`'s chain into a :class:`ChainKinematics` (host side)."""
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
