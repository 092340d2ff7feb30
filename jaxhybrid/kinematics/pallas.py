"""Single-kernel rollout of the batched IK pass (Pallas): one rollout per lane, the whole loop inside.

:func:`jaxhybrid.kinematics.ik.ik_pass_batch` on the chain backend is a ``lax.scan`` of a few dozen fused XLA
kernels per step; on a GPU each step then costs a few launches (~30 us) however small the batch.
Here the N-step loop runs *inside* one Pallas kernel (Triton on a CUDA GPU): every lane carries one
rollout's joint state in registers for the whole pass, and the chain's constant transforms are
baked into the kernel at trace time (exact zeros and ones folded away, as in
:mod:`jaxhybrid.kinematics.chain`). The arithmetic is the chain backend's, step for step: the same FK and
geometric Jacobian, the closed-form 3x3 damped least squares of :mod:`jaxhybrid.kinematics.ik`, the same
null-space velocities (:class:`~jaxhybrid.kinematics.nullspace.ConstantVelocity`,
:class:`~jaxhybrid.kinematics.nullspace.RBFVelocity`, :class:`~jaxhybrid.kinematics.nullspace.PostureAttractor`) and both
feedback modes. Results match the chain backend to float32 rounding (tested in
``tests/test_pallas_ik.py``).

Selecting it:

* ``kin = pallas_from_robot(robot)`` (or ``PallasKinematics.from_chain(robot.chain())``) gives a
  kinematics object with the chain's ``fk`` / ``jacobian`` / ``fk_and_jacobian`` (plain XLA, so
  gradients and single rollouts work as before) whose :func:`~jaxhybrid.kinematics.ik.ik_pass_batch` runs the
  kernel; everything that takes a kinematics backend (``hybrid.batch_cost``, the goal search) then
  uses the kernel for its IK pass with no other change.
* or call :func:`ik_pass_batch_pallas` directly.
* The hybrid cost's per-step increments of a position task run in a Pallas kernel too (by default a
  second kernel after the IK pass: :mod:`jaxhybrid.kinematics.pallas_cost`, :attr:`PallasKinematics.cost_kernel`).

A :class:`PallasKinematics` holds its constants as static (hashable) data, so it stays concrete when
passed through ``jax.jit`` as an argument. Under ``vmap`` (e.g. over goals) the call is not batched
into a grid of small kernels: a custom batching rule folds the mapped axis into the lane axis, so
1024 goals x 33 rollouts is one launch of 33792 lanes.

Platforms: on a CUDA GPU the kernel is compiled with Triton. Elsewhere (CPU) it runs in Pallas'
interpret mode -- correct but slow, meant for tests; ``interpret=None`` (default) picks that
automatically and warns once, ``interpret=False`` off a GPU raises :class:`InvalidInputError`.
The kernel is forward-only: it has no derivative rule (use the chain backend for gradients).
"""

from __future__ import annotations

import dataclasses
import functools
import warnings
from typing import Any, ClassVar

import jax
import jax.numpy as jnp
import numpy as np

from jaxhybrid.errors import InvalidInputError
from jaxhybrid.kinematics.ik import IKParams, IKResult, _sigma_and_lambda2, _sym3_adjugate, _task_gram
from jaxhybrid.kinematics.chain import ChainKinematics
from jaxhybrid.kinematics.nullspace import ConstantVelocity, PostureAttractor, RBFVelocity

__all__ = ["PallasKinematics", "pallas_from_robot", "ik_pass_batch_pallas", "make_kinematics", "BACKENDS"]

#: Kinematics backends that :func:`make_kinematics` knows.
BACKENDS = ("chain", "mjx", "pallas")

_SUPPORTED_NULLSPACES = (ConstantVelocity, RBFVelocity, PostureAttractor)

#: Values of :attr:`PallasKinematics.cost_kernel`.
COST_KERNELS = ("fused", "split", "xla")


def _tupleize(a) -> tuple:
    a = np.asarray(a, dtype=float)
    return tuple(_tupleize(x) for x in a) if a.ndim > 1 else tuple(float(x) for x in a)


def _check_pow2(field: str, value) -> int:
    if not isinstance(value, (int, np.integer)) or isinstance(value, bool) or value < 1 or value & (value - 1):
        raise InvalidInputError(field, f"must be a power of two >= 1, got {value!r}")
    return int(value)


@dataclasses.dataclass(frozen=True)
class PallasKinematics:
    """A chain whose batched IK pass runs as one Pallas kernel (see the module docstring).

    All fields are static (hashable, no pytree leaves): the constants are always concrete at trace
    time. ``fk``, ``jacobian`` and ``fk_and_jacobian`` are the chain backend's (XLA).

    Attributes:
        frame_rot, frame_pos, ee_local, lower, upper, joint_types, joint_names: the
            :class:`~jaxhybrid.kinematics.chain.ChainKinematics` fields, as nested tuples of floats.
        block_lanes: rollouts per kernel program (a power of two; lanes of one Triton block).
        num_warps: warps per program (a power of two).
        interpret: ``None`` = interpret mode exactly when no GPU is the default backend (warns once);
            ``True`` forces it; ``False`` demands a GPU.
        cost_kernel: how :func:`jaxhybrid.methods.hybrid.batch_cost_parts` computes the cost of a
            position task with this backend (:mod:`jaxhybrid.kinematics.pallas_cost`): ``"split"``
            (default; the IK kernel, then a cost kernel with each lane's steps spread over
            ``cost_step_blocks`` programs), ``"fused"`` (the IK pass and the cost's per-step increments
            in one kernel, one launch) or ``"xla"`` (the kernel for the IK pass only, the cost as XLA).
        cost_step_blocks: programs per block of lanes of the ``"split"`` cost kernel (an integer >= 1).
    """

    frame_rot: tuple
    frame_pos: tuple
    ee_local: tuple
    lower_: tuple
    upper_: tuple
    joint_types: tuple
    joint_names: tuple
    block_lanes: int = 128
    num_warps: int = 4
    interpret: bool | None = None
    cost_kernel: str = "split"
    cost_step_blocks: int = 16

    #: Read by :func:`jaxhybrid.kinematics.ik.ik_pass_batch` to dispatch to the kernel.
    backend: ClassVar[str] = "pallas"

    def __post_init__(self):
        _check_pow2("block_lanes", self.block_lanes)
        _check_pow2("num_warps", self.num_warps)
        if self.interpret not in (None, True, False):
            raise InvalidInputError("interpret", f"must be None, True or False, got {self.interpret!r}")
        if self.cost_kernel not in COST_KERNELS:
            raise InvalidInputError("cost_kernel", f"must be one of {', '.join(COST_KERNELS)}, got {self.cost_kernel!r}")
        steps = self.cost_step_blocks
        if not isinstance(steps, (int, np.integer)) or isinstance(steps, bool) or steps < 1:
            raise InvalidInputError("cost_step_blocks", f"must be an integer >= 1, got {steps!r}")
        bad = [t for t in self.joint_types if t not in ("hinge", "slide")]
        if bad:
            raise InvalidInputError("joint_types", f"only hinge and slide joints are supported, got {bad}")

    @classmethod
    def from_chain(cls, chain: ChainKinematics, **options) -> "PallasKinematics":
        """Wrap a concrete :class:`~jaxhybrid.kinematics.chain.ChainKinematics` (host-side)."""
        if not isinstance(chain, ChainKinematics):
            raise InvalidInputError("chain", f"expected a ChainKinematics, got {type(chain).__name__}")
        fields = (chain.frame_rot, chain.frame_pos, chain.ee_local, chain.lower, chain.upper)
        if any(isinstance(x, jax.core.Tracer) for x in fields):
            raise InvalidInputError("chain", "its constants are traced; build the Pallas backend outside jit")
        return cls(_tupleize(chain.frame_rot), _tupleize(chain.frame_pos), _tupleize(chain.ee_local),
                   _tupleize(chain.lower), _tupleize(chain.upper), tuple(chain.joint_types),
                   tuple(chain.joint_names), **options)

    def replace(self, **changes) -> "PallasKinematics":
        """A copy with other kernel options (``block_lanes``, ``num_warps``, ``interpret``, ``cost_kernel``, ...)."""
        return dataclasses.replace(self, **changes)

    @property
    def chain(self) -> ChainKinematics:
        """The equivalent :class:`~jaxhybrid.kinematics.chain.ChainKinematics` (NumPy constants)."""
        return ChainKinematics(np.asarray(self.frame_rot), np.asarray(self.frame_pos), np.asarray(self.ee_local),
                               self.lower, self.upper, self.joint_types, self.joint_names)

    @property
    def num_dofs(self) -> int:
        return len(self.joint_types)

    @property
    def lower(self) -> np.ndarray:
        return np.asarray(self.lower_, dtype=float)

    @property
    def upper(self) -> np.ndarray:
        return np.asarray(self.upper_, dtype=float)

    def fk(self, q: jax.Array) -> jax.Array:
        return self.chain.fk(q)

    def jacobian(self, q: jax.Array) -> jax.Array:
        return self.chain.jacobian(q)

    def fk_and_jacobian(self, q: jax.Array) -> tuple[jax.Array, jax.Array]:
        return self.chain.fk_and_jacobian(q)

    def ik_pass_batch(self, q0, path, thetas, nullspace, phase, dt, params: IKParams, *, feedback: bool = True) -> IKResult:
        """:func:`ik_pass_batch_pallas` with this backend (what :func:`jaxhybrid.kinematics.ik.ik_pass_batch` calls)."""
        return ik_pass_batch_pallas(self, q0, path, thetas, nullspace, phase, dt, params, feedback=feedback)


jax.tree_util.register_dataclass(PallasKinematics, data_fields=[],
                                 meta_fields=[f.name for f in dataclasses.fields(PallasKinematics)])


def pallas_from_robot(robot, **options) -> PallasKinematics:
    """The Pallas backend of a :class:`~jaxhybrid.kinematics.robot.Robot` (``options``: see :class:`PallasKinematics`)."""
    return PallasKinematics.from_chain(robot.chain(), **options)


def make_kinematics(robot, backend: str = "chain", **options):
    """A kinematics backend of ``robot`` by name: ``"chain"``, ``"mjx"`` or ``"pallas"``.

    Raises:
        InvalidInputError: ``backend`` unknown (the message lists the valid names).
    """
    if backend == "chain":
        return robot.chain(**options)
    if backend == "mjx":
        return robot.mjx(**options)
    if backend == "pallas":
        return pallas_from_robot(robot, **options)
    raise InvalidInputError("backend", f"unknown kinematics backend {backend!r}; valid: {', '.join(BACKENDS)}")


# ---------------------------------------------------------------- platform selection

_warned_interpret = False


def _resolve_interpret(interpret) -> bool:
    global _warned_interpret
    if interpret not in (None, True, False):
        raise InvalidInputError("interpret", f"must be None, True or False, got {interpret!r}")
    platform = jax.default_backend()
    if interpret is None:
        if platform == "gpu":
            return False
        if not _warned_interpret:
            warnings.warn(f"Pallas IK backend on '{platform}': running the kernel in Pallas interpret mode "
                          "(correct but slow; the chain backend is the fast path off a GPU)", stacklevel=4)
            _warned_interpret = True
        return True
    if not interpret and platform != "gpu":
        raise InvalidInputError("interpret", f"the compiled Pallas IK kernel needs a CUDA GPU, the default backend is "
                                f"'{platform}'; pass interpret=True (or None) or use the chain backend")
    return bool(interpret)


# ---------------------------------------------------------------- the per-lane arithmetic


# ---------------------------------------------------------------- trace-time constant folding
# Inside the kernel every lane runs scalar code: the chain's constants are Python floats at trace
# time and multiplications by exact 0 / 1 are removed while tracing (the kernel's own scalar algebra;
# the XLA backends use the joint-major arrays of jaxhybrid.kinematics.chain instead).


def _mul(a, b):
    for x, y in ((a, b), (b, a)):
        if isinstance(x, float):
            if x == 0.0:
                return 0.0
            if x == 1.0:
                return y
            if x == -1.0:
                return -y
    return a * b


def _add(*terms):
    live = [t for t in terms if not (isinstance(t, float) and t == 0.0)]
    if not live:
        return 0.0
    out = live[0]
    for t in live[1:]:
        out = out + t
    return out


def _sub(a, b):
    return a if isinstance(b, float) and b == 0.0 else _add(a, -b)


def _sincos(q):
    """:func:`jaxhybrid.kinematics.chain.sincos` with ``floor(x + 1/2)`` for ``round`` (which Triton lacks)
    and the series' divisions by constants written as products with reciprocals (a float32 division
    is a multi-instruction sequence on a GPU; the results differ by at most an ulp)."""
    q = q - (2.0 * np.pi) * jnp.floor(q * (0.5 / np.pi) + 0.5)
    t = q * 0.125
    t2 = t * t
    r = lambda k: 1.0 / k  # noqa: E731
    s = t * (1 - t2 * r(6) * (1 - t2 * r(20) * (1 - t2 * r(42) * (1 - t2 * r(72) * (1 - t2 * r(110))))))
    c = 1 - t2 * r(2) * (1 - t2 * r(12) * (1 - t2 * r(30) * (1 - t2 * r(56) * (1 - t2 * r(90) * (1 - t2 * r(132))))))
    for _ in range(3):
        s, c = 2.0 * s * c, (c - s) * (c + s)
    return s, c


def _fk_jac(consts, qs):
    """FK and Jacobian on per-joint lane vectors (the chain backend's recursion, constants folded).

    ``consts`` = (rot, pos, ee, joint_types) as nested Python floats; returns pos (3 entries) and
    jac (3 lists of D entries), entries arrays or Python floats.
    """
    rot_c, pos_c, ee_c, kinds = consts
    axes, anchors = [], []
    rot_m = pos_m = None
    for i, kind in enumerate(kinds):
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
            s, c = _sincos(qs[i])
            rot_m = [[_add(_mul(c, rot[r][0]), _mul(s, rot[r][1])), _sub(_mul(c, rot[r][1]), _mul(s, rot[r][0])),
                      rot[r][2]] for r in range(3)]
            pos_m = pos
        else:
            rot_m = rot
            pos_m = [_add(pos[r], _mul(qs[i], axis[r])) for r in range(3)]
    p_ee = [_add(pos_m[r], *[_mul(rot_m[r][k], ee_c[k]) for k in range(3)]) for r in range(3)]
    jac = [[None] * len(kinds) for _ in range(3)]
    for i, kind in enumerate(kinds):
        z = axes[i]
        if kind == "hinge":
            d = [_sub(p_ee[r], anchors[i][r]) for r in range(3)]
            col = [_sub(_mul(z[1], d[2]), _mul(z[2], d[1])), _sub(_mul(z[2], d[0]), _mul(z[0], d[2])),
                   _sub(_mul(z[0], d[1]), _mul(z[1], d[0]))]
        else:
            col = z
        for r in range(3):
            jac[r][i] = col[r]
    return p_ee, jac


def _dot(a, b):
    return _add(*[_mul(x, y) for x, y in zip(a, b)])


def _dls_lists(jac, r, v, dt, params: IKParams, like):
    """:func:`jaxhybrid.kinematics.ik._dls_step` on per-joint lists: dq (D entries), sigma_min and lambda^2."""
    j0, j1, j2 = jac
    vdt = [vi * dt for vi in v]
    w = [_sub(r[k], _dot(jac[k], vdt)) for k in range(3)]
    gram = [_dot(j0, j0), _dot(j0, j1), _dot(j0, j2), _dot(j1, j1), _dot(j1, j2), _dot(j2, j2)]
    gram = [g + like if isinstance(g, float) else g for g in gram]
    a00, a01, a02, a11, a12, a22 = gram = _task_gram(tuple(gram), jac, params)
    sigma, lam2 = _sigma_and_lambda2(gram, params)
    (c00, c01, c02, c11, c12, c22), det = _sym3_adjugate(a00 + lam2, a01, a02, a11 + lam2, a12, a22 + lam2)
    inv_det = 1.0 / det
    y0 = (c00 * w[0] + c01 * w[1] + c02 * w[2]) * inv_det
    y1 = (c01 * w[0] + c11 * w[1] + c12 * w[2]) * inv_det
    y2 = (c02 * w[0] + c12 * w[1] + c22 * w[2]) * inv_det
    dq = [_add(vdt[i], _mul(j0[i], y0), _mul(j1[i], y1), _mul(j2[i], y2)) for i in range(len(v))]
    return dq, sigma, lam2


def _velocity(nullspace, theta, s, q, dtype):
    """Null-space velocity (D lane vectors) of ``nullspace`` at phase ``s`` and state ``q``."""
    d = nullspace.num_dofs
    if type(nullspace) is ConstantVelocity:
        return list(theta)
    if type(nullspace) is PostureAttractor:
        return [nullspace.gain * (nullspace.q_preferred[i] + theta[i] - q[i]) for i in range(d)]
    # RBFVelocity: normalised Gaussian bumps over the phase (same formula as RBFVelocity.basis)
    k = nullspace.num_basis
    centres = np.linspace(0.0, 1.0, k) if k > 1 else np.array([0.5])
    width = nullspace.width if nullspace.width is not None else (1.0 / (k - 1) if k > 1 else 0.5)
    inv_width = 1.0 / width
    psi = [jnp.exp(-0.5 * ((s - float(c)) * inv_width) ** 2) for c in centres]
    total = psi[0]
    for p in psi[1:]:
        total = total + p
    psi = [p / total for p in psi]
    out = []
    for i in range(d):
        acc = psi[0] * theta[i]
        for b in range(1, k):
            acc = acc + psi[b] * theta[b * d + i]
        out.append(acc)
    return out


def _violation(q, lower, upper):
    out = None
    for qi, lo, up in zip(q, lower, upper):
        vi = jnp.maximum(jnp.maximum(lo - qi, qi - up), 0.0)
        out = vi if out is None else jnp.maximum(out, vi)
    return out


@dataclasses.dataclass(frozen=True)
class _Static:
    kin: PallasKinematics
    nullspace: Any
    feedback: bool
    interpret: bool


def _consts(kin: PallasKinematics) -> tuple:
    """The chain constants that :func:`_fk_jac` folds in at trace time."""
    return kin.frame_rot, kin.frame_pos, kin.ee_local, kin.joint_types


def _read_lanes(st: _Static, lane_ref):
    """Per-lane inputs of one block (rows as packed by :func:`_pack_inputs`): q0 (D), theta (P), dt, IKParams."""
    d, p = st.kin.num_dofs, st.nullspace.num_params
    q = [lane_ref[i, :] for i in range(d)]
    theta = [lane_ref[d + j, :] for j in range(p)]
    dt, damping, threshold = (lane_ref[d + p + k, :] for k in range(3))
    return q, theta, dt, IKParams(damping, threshold)


def _seq_loader(seq_ref, per_lane_seq: bool):
    """``load(n)`` -> [path_n (3 entries), phase_n]: per-lane rows or shared scalars."""

    def load(n):
        if per_lane_seq:
            return [seq_ref[4 * n + k, :] for k in range(4)]
        return [seq_ref[4 * n + k] for k in range(4)]

    return load


def _ik_loop(st: _Static, num_steps: int, q, theta, dt, params: IKParams, load, zero):
    """The IK pass of one block of lanes, steps 1..N-1 (a ``fori_loop``; the kernel's loop).

    Returns (q_final (D lane vectors), min_sigma, max_err2, max_viol, max_lam2).
    """
    kin, ns = st.kin, st.nullspace
    d, dtype = kin.num_dofs, zero.dtype
    consts = _consts(kin)
    lower, upper = kin.lower_, kin.upper_

    def body(n, carry):
        q, prev, min_sigma, max_err2, max_viol, max_lam2 = carry
        tx, ty, tz, s = load(n)
        target = (tx, ty, tz)
        pos, jac = _fk_jac(consts, list(q))
        pos = [x + zero if isinstance(x, float) else x for x in pos]
        err2 = sum((pos[k] - prev[k]) ** 2 for k in range(3))
        r = [target[k] - pos[k] for k in range(3)] if st.feedback else [target[k] - prev[k] for k in range(3)]
        v = _velocity(ns, theta, s, q, dtype)
        dq, sigma, lam2 = _dls_lists(jac, r, v, dt, params, zero)
        q_new = tuple(q[i] + dq[i] for i in range(d))
        return (q_new, target, jnp.minimum(min_sigma, sigma), jnp.maximum(max_err2, err2),
                jnp.maximum(max_viol, _violation(q_new, lower, upper)), jnp.maximum(max_lam2, lam2))

    prev0 = tuple(load(0)[:3])
    init = (tuple(q), prev0, jnp.full(zero.shape, jnp.inf, dtype), zero, _violation(q, lower, upper), zero)
    q, _, min_sigma, max_err2, max_viol, max_lam2 = jax.lax.fori_loop(1, num_steps, body, init)
    return q, min_sigma, max_err2, max_viol, max_lam2


def _store_rows(out_ref, rows, zero):
    for i, row in enumerate(rows):
        out_ref[i, :] = (row + zero if isinstance(row, float) else row).astype(zero.dtype)


def _make_kernel(st: _Static, num_steps: int, per_lane_seq: bool, dtype):
    consts, bh = _consts(st.kin), st.kin.block_lanes

    def kernel(lane_ref, seq_ref, out_ref):
        q, theta, dt, params = _read_lanes(st, lane_ref)
        zero = jnp.zeros((bh,), dtype)
        q, min_sigma, max_err2, max_viol, max_lam2 = _ik_loop(st, num_steps, q, theta, dt, params,
                                                              _seq_loader(seq_ref, per_lane_seq), zero)
        pos, _ = _fk_jac(consts, list(q))
        _store_rows(out_ref, list(q) + pos + [min_sigma, max_err2, max_viol, max_lam2], zero)

    return kernel


def _pallas_call(st: _Static, lane_in, seq, num_steps: int):
    from jax.experimental import pallas as pl

    kin = st.kin
    bh = kin.block_lanes
    rows_in, lanes = lane_in.shape
    per_lane = seq.ndim == 2
    dtype = lane_in.dtype
    rows_out = kin.num_dofs + 7
    kernel = _make_kernel(st, num_steps, per_lane, dtype)
    seq_spec = (pl.BlockSpec((seq.shape[0], bh), lambda i: (0, i)) if per_lane
                else pl.BlockSpec((seq.shape[0],), lambda i: (0,)))
    kwargs = {}
    if not st.interpret:
        from jax.experimental.pallas import triton as pl_triton

        kwargs["compiler_params"] = pl_triton.CompilerParams(num_warps=kin.num_warps, num_stages=1)
    return pl.pallas_call(
        kernel,
        out_shape=jax.ShapeDtypeStruct((rows_out, lanes), dtype),
        grid=(lanes // bh,),
        in_specs=[pl.BlockSpec((rows_in, bh), lambda i: (0, i)), seq_spec],
        out_specs=pl.BlockSpec((rows_out, bh), lambda i: (0, i)),
        interpret=st.interpret,
        name="ik_pass_rollout",
        **kwargs,
    )(lane_in, seq)


def _pack_inputs(st: _Static, q0, path, thetas, phase, dt, damping, threshold):
    """The kernel's inputs: per-lane rows (D + P + 3, lanes) and the path + phase sequence, shared
    (4N,) or per lane (4N, lanes); lanes = H padded to whole blocks (edge copies)."""
    kin = st.kin
    d, bh = kin.num_dofs, kin.block_lanes
    h, num_steps = thetas.shape[0], path.shape[-2]
    dtype = thetas.dtype
    lanes = -(-h // bh) * bh

    def rows(x, base_ndim, width):  # -> (width, H)
        if x.ndim == base_ndim:
            x = jnp.broadcast_to(x.reshape((width,) if base_ndim else (1,))[None], (h, width))
        return x.reshape(h, width).T

    lane_in = jnp.concatenate([rows(q0, 1, d), thetas.T] + [rows(x, 0, 1) for x in (dt, damping, threshold)], axis=0)
    lane_in = jnp.pad(lane_in.astype(dtype), ((0, 0), (0, lanes - h)), mode="edge")
    if path.ndim == 3 or phase.ndim == 2:
        path_l = path if path.ndim == 3 else jnp.broadcast_to(path[None], (h,) + path.shape)
        phase_l = phase if phase.ndim == 2 else jnp.broadcast_to(phase[None], (h,) + phase.shape)
        seq = jnp.concatenate([path_l, phase_l[..., None]], axis=-1).reshape(h, 4 * num_steps).T
        seq = jnp.pad(seq.astype(dtype), ((0, 0), (0, lanes - h)), mode="edge")
    else:
        seq = jnp.concatenate([path, phase[:, None]], axis=-1).reshape(4 * num_steps).astype(dtype)
    return lane_in, seq


def _impl(st: _Static, q0, path, thetas, phase, dt, damping, threshold):
    """Unbatched call: q0 (D,)|(H,D), path (N,3)|(H,N,3), thetas (H,P), phase (N,)|(H,N), scalars ()|(H,)."""
    d, h, num_steps = st.kin.num_dofs, thetas.shape[0], path.shape[-2]
    lane_in, seq = _pack_inputs(st, q0, path, thetas, phase, dt, damping, threshold)
    out = _pallas_call(st, lane_in, seq, num_steps)[:, :h]
    q_final, ee = out[:d].T, out[d:d + 3].T
    min_sigma, max_err2, max_viol, max_lam2 = out[d + 3], out[d + 4], out[d + 5], out[d + 6]
    goal = path[:, -1] if path.ndim == 3 else path[-1][None, :]
    final_err2 = jnp.sum((ee - goal) ** 2, axis=-1)
    return (q_final, ee, jnp.sqrt(final_err2), jnp.sqrt(jnp.maximum(max_err2, final_err2)), min_sigma, max_viol,
            jnp.sqrt(max_lam2))


@functools.lru_cache(maxsize=64)
def _batched_fn(st: _Static):
    """The call for one static configuration, with a vmap rule that folds mapped axes into the lanes."""

    @jax.custom_batching.custom_vmap
    def f(q0, path, thetas, phase, dt, damping, threshold):
        return _impl(st, q0, path, thetas, phase, dt, damping, threshold)

    @f.def_vmap
    def rule(axis_size, in_batched, *args):
        out = f(*_fold_lanes(axis_size, in_batched, args))
        out = tuple(x.reshape((axis_size, -1) + x.shape[1:]) for x in out)
        return out, tuple(True for _ in out)

    return f


def _fold_lanes(b: int, in_batched, args) -> tuple:
    """The vmap rule's fold of a mapped axis of size ``b`` into the lanes, for the seven arguments
    (q0, path, thetas, phase, dt, damping, threshold) of :func:`_impl`: shared stays shared, everything
    else becomes per-lane with leading axis B*H."""
    q0, path, thetas, phase, dt, damping, threshold = args
    bq0, bpath, bth, bphase, bdt, bdamp, bthr = in_batched
    h = thetas.shape[1] if bth else thetas.shape[0]

    def lanes(x, batched, base_ndim):
        if not batched and x.ndim == base_ndim:
            return x
        if not batched:  # per-rollout (H, ...): the same for every mapped index
            x = jnp.broadcast_to(x[None], (b,) + x.shape)
        elif x.ndim == base_ndim + 1:  # (B, ...): one value per mapped index, shared by its H rollouts
            x = jnp.broadcast_to(x[:, None], (b, h) + x.shape[1:])
        return x.reshape((b * h,) + x.shape[2:])

    return (lanes(q0, bq0, 1), lanes(path, bpath, 2), lanes(thetas, bth, 1) if bth else
            jnp.broadcast_to(thetas[None], (b,) + thetas.shape).reshape((b * h,) + thetas.shape[1:]),
            lanes(phase, bphase, 1), lanes(dt, bdt, 0), lanes(damping, bdamp, 0), lanes(threshold, bthr, 0))


# ---------------------------------------------------------------- public entry point


def _check_nullspace(nullspace, dofs: int):
    if type(nullspace) not in _SUPPORTED_NULLSPACES:
        raise InvalidInputError("nullspace", f"the Pallas IK backend supports {', '.join(c.__name__ for c in _SUPPORTED_NULLSPACES)}"
                                f"; got {type(nullspace).__name__} (use the chain backend for others)")
    if nullspace.num_dofs != dofs:
        raise InvalidInputError("nullspace", f"has num_dofs={nullspace.num_dofs}, the robot has {dofs}")


def _shape_check(name, x, allowed):
    if x.shape not in allowed:
        raise InvalidInputError(name, f"expected shape {' or '.join(str(a) for a in allowed)}, got {x.shape}")


def ik_pass_batch_pallas(kin, q0, path, thetas, nullspace, phase, dt, params: IKParams, *, feedback: bool = True,
                         interpret: bool | None = None) -> IKResult:
    """:func:`jaxhybrid.kinematics.ik.ik_pass_batch` as one Pallas kernel (same arguments, same results).

    Args:
        kin: a :class:`PallasKinematics`, or a concrete :class:`~jaxhybrid.kinematics.chain.ChainKinematics`
            (wrapped with default kernel options).
        q0: (D,) shared or (H, D) per-rollout start joints.
        path: (N, 3) shared or (H, N, 3) per-rollout Cartesian paths.
        thetas: (H, P) null-space parameters.
        nullspace: ConstantVelocity, RBFVelocity or PostureAttractor (static).
        phase: (N,) DMP phase per step.
        dt: () step length; ``params``: :class:`~jaxhybrid.kinematics.ik.IKParams` (scalars).
        feedback: closed-loop (default) or eq.-6 open-loop increments.
        interpret: overrides ``kin.interpret`` (``None``: interpret mode exactly off a GPU).

    Returns:
        :class:`~jaxhybrid.kinematics.ik.IKResult` with leading axis H and ``q = None``. Vmappable (mapped axes
        become extra lanes of the same launch); not differentiable.

    Raises:
        InvalidInputError: an unsupported ``nullspace``, bad shapes, a non-bool ``feedback``, a
            traced ``kin``, or ``interpret=False`` where no GPU is present -- before any tracing.
    """
    kin, interp, args = _checked_args(kin, q0, path, thetas, nullspace, phase, dt, params, feedback, interpret)
    st = _Static(kin, nullspace, bool(feedback), interp)
    out = _batched_fn(st)(*args)
    q_final, ee, final_error, max_error, min_sigma, max_viol, max_damping = out
    return IKResult(q_final=q_final, q=None, ee_final=ee, final_error=final_error, max_error=max_error,
                    min_sigma=min_sigma, max_limit_violation=max_viol, max_damping=max_damping)


def _checked_args(kin, q0, path, thetas, nullspace, phase, dt, params, feedback, interpret):
    """The eager checks of :func:`ik_pass_batch_pallas` (before any tracing).

    Returns (kin as a :class:`PallasKinematics`, interpret mode, (q0, path, thetas, phase, dt, damping,
    threshold) as arrays of one float dtype).
    """
    if isinstance(kin, ChainKinematics):
        kin = PallasKinematics.from_chain(kin)
    if not isinstance(kin, PallasKinematics):
        raise InvalidInputError("kin", f"expected a PallasKinematics or ChainKinematics, got {type(kin).__name__}")
    if not isinstance(feedback, (bool, np.bool_)):
        raise InvalidInputError("feedback", f"must be a bool (static), got {feedback!r}")
    if not isinstance(params, IKParams):
        raise InvalidInputError("params", f"expected IKParams (make_ik_params()), got {type(params).__name__}")
    interp = _resolve_interpret(kin.interpret if interpret is None else interpret)
    d = kin.num_dofs
    _check_nullspace(nullspace, d)
    thetas, q0, path, phase = jnp.asarray(thetas), jnp.asarray(q0), jnp.asarray(path), jnp.asarray(phase)
    if thetas.ndim != 2 or thetas.shape[1] != nullspace.num_params or thetas.shape[0] < 1:
        raise InvalidInputError("thetas", f"expected shape (H, {nullspace.num_params}) with H >= 1, got {thetas.shape}")
    h = thetas.shape[0]
    _shape_check("q0", q0, [(d,), (h, d)])
    if path.ndim not in (2, 3) or path.shape[-1] != 3 or path.shape[-2] < 2 or (path.ndim == 3 and path.shape[0] != h):
        raise InvalidInputError("path", f"expected shape (N, 3) or ({h}, N, 3) with N >= 2, got {path.shape}")
    n = path.shape[-2]
    _shape_check("phase", phase, [(n,)])
    dt = jnp.asarray(dt)
    _shape_check("dt", dt, [()])
    damping, threshold = jnp.asarray(params.damping), jnp.asarray(params.singular_threshold)
    _shape_check("params.damping", damping, [()])
    _shape_check("params.singular_threshold", threshold, [()])
    dtype = jnp.result_type(q0, path)
    if dtype not in (jnp.float32, jnp.float64):
        raise InvalidInputError("q0", f"the Pallas IK backend computes in float32 or float64, got {dtype}")
    cast = lambda x: x.astype(dtype)  # noqa: E731
    return kin, interp, tuple(cast(x) for x in (q0, path, thetas, phase, dt, damping, threshold))
