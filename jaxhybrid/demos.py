"""Demonstrations in task (Cartesian) and joint space: loading, validation, time normalisation.

All functions here are eager, host-side data preparation (NumPy, float64); the resulting arrays
are handed to the jitted core. Every check runs here, before anything is compiled.

Loading a demonstration set
---------------------------
:func:`load_demos` reads a set described by a :class:`DemoSource` (plain settings, the same ones
as the ``demos`` configuration group): npz, CSV (one file per demonstration) or HDF5 (one group
per demonstration), with a key mapping that says where the time stamps, joints and Cartesian
positions are stored (:mod:`jaxhybrid.demo_files` documents the key syntax and the plain HDF5
layout written by :func:`save_hdf5`). The Cartesian demonstrations are either read from the file
or computed from the joints through the robot's forward kinematics (``cartesian="fk"``).

Time stamps: the file's own stamps are used (real recordings arrive with jitter and gaps), shifted
so that every demonstration starts at t = 0. Without a time key, ``dt`` gives a uniform grid.

Resampling and time normalisation: with ``num_steps = N`` every demonstration is linearly
interpolated (in time, on its own stamps) onto N points equally spaced between its first and
last sample. *Time normalisation* then maps each demonstration linearly onto the common interval
[0, ``duration``]: sample n of every demonstration gets the time ``n * duration / (N - 1)``.
This is a linear (uniform) time normalisation, not dynamic time warping: a demonstration that
is slow at the start and fast at the end keeps that profile. The values are the same with and
without normalisation; only the time stamps change (with normalisation off, demonstration i keeps
its own duration T_i: ``n * T_i / (N - 1)``). ``time_normalisation="auto"`` (the default) turns it
on when the recorded durations differ by more than 1 % (max / min > 1.01) or when ``duration``
is set. With normalisation
off and durations that differ by more than 20 % (max / min > 1.2), a ``UserWarning`` says so.
:attr:`Demonstrations.durations` always holds the recorded durations.

Lower-level functions (kept from earlier versions): :func:`make_demonstrations` (arrays in,
resampled on each demonstration's own time, time stamps not shifted), :func:`resample`, and the
npz/CSV readers and writers:

* **npz** (:func:`save_npz` / :func:`load_npz`): keys ``time`` (M, N), ``cartesian`` (M, N, C) and
  ``joints`` (M, N, D), optionally ``names`` (M,) and ``durations`` (M,). Demonstrations of
  different lengths may instead be stored as per-demo keys ``time_0, cartesian_0, joints_0,
  time_1, ...`` (then ``num_steps`` is needed when loading).
* **CSV** (:func:`save_csv` / :func:`load_csv`): one file per demonstration, comma-separated, one
  header row then one row per sample. The time column is ``t`` (configurable); by default
  columns named ``q0, q1, ...`` (``q`` + integer) are the joint values, ordered by that integer,
  and every other column is a Cartesian coordinate, in file order (e.g. ``t,x,y,z,q0,...,q6``).
  Columns can instead be chosen by name, and mapped to joint names. :func:`save_csv` writes
  ``t,c0..c{C-1},q0..q{D-1}``.

All writers write atomically (a temporary file in the same folder, then ``os.replace``), so a
failed write never leaves a half-written file.

Examples:
    Your own robot and demonstrations (here a planar arm, demos written in the plain HDF5 layout):

    >>> import tempfile, numpy as np
    >>> from jaxhybrid.demos import DemoSource, Demonstrations, load_demos, save_hdf5
    >>> from jaxhybrid.robot import planar_arm
    >>> robot = planar_arm(3)
    >>> q = [np.linspace([0.1, 0.4, 0.4], [0.6, 0.2, 0.9], n) for n in (40, 55)]
    >>> t = [np.linspace(0.0, 2.0, 40), np.linspace(0.0, 2.6, 55)]
    >>> folder = tempfile.mkdtemp()
    >>> _ = save_hdf5(Demonstrations(t, [np.zeros((len(a), 3)) for a in q], q), f"{folder}/demos.h5")
    >>> demos = load_demos(DemoSource(path=f"{folder}/demos.h5", cartesian="fk", num_steps=100), robot)
    >>> demos.names, demos.joints.shape, demos.time[:, -1].round(2), demos.durations.round(2)
    (('demo_000', 'demo_001'), (2, 100, 3), array([2.3, 2.3]), array([2. , 2.6]))

    Arrays in memory:

    >>> from jaxhybrid.demos import make_demonstrations
    >>> t = [np.linspace(0, 1, 5), np.linspace(0, 2, 7)]
    >>> demos = make_demonstrations(t, [np.zeros((5, 3)), np.zeros((7, 3))],
    ...                             [np.zeros((5, 2)), np.zeros((7, 2))], num_steps=10)
    >>> demos.cartesian.shape, demos.joints.shape, demos.durations
    ((2, 10, 3), (2, 10, 2), array([1., 2.]))
"""

from __future__ import annotations

import dataclasses
import logging
import warnings
from collections.abc import Mapping
from contextlib import ExitStack
from pathlib import Path
from typing import Any, Dict, NamedTuple, Optional, Tuple

import numpy as np

from jaxhybrid import demo_files as _files
from jaxhybrid._validate import as_finite_array, in_range, scalar
from jaxhybrid.demo_files import atomic_write, natural_key, resolve_path, save_hdf5
from jaxhybrid.errors import InvalidInputError
from jaxhybrid.quaternion import check_order, check_quaternion

_log = logging.getLogger("jaxhybrid.demos")

__all__ = [
    "Demonstrations",
    "DemoSource",
    "load_demos",
    "fk_positions",
    "fk_orientations",
    "continuous_signs",
    "resample_quats",
    "make_demonstrations",
    "resample",
    "load_npz",
    "save_npz",
    "load_csv",
    "save_csv",
    "save_hdf5",
    "resolve_path",
    "NORMALISE_ABOVE",
    "WARN_ABOVE",
]

NORMALISE_ABOVE = 1.01
"""``time_normalisation="auto"`` turns normalisation on when max/min recorded duration exceeds this."""
WARN_ABOVE = 1.2
"""With normalisation off, a warning is emitted when max/min recorded duration exceeds this."""

_FLOAT32_MAX = float(np.finfo(np.float32).max)


class Demonstrations(NamedTuple):
    """M time-aligned demonstrations recorded in both spaces (NumPy float64 arrays).

    Attributes:
        time: (M, N) time stamps, seconds.
        cartesian: (M, N, C) task-space positions.
        joints: (M, N, D) joint positions.
        names: one name per demonstration (``()`` when built positionally without names).
        durations: (M,) recorded duration of each demonstration in seconds, before any time
            normalisation (``None`` when unknown).
        quats: (M, N, 4) hand orientations, unit quaternions in **wxyz** order, signs continuous
            along each demonstration (``None`` for position-only demonstrations).
        flags: per-sample flags, name -> (M, N) array (bool as recorded, or float), e.g.
            ``{"upright": ...}`` for the Sawyer set (``None`` when the source has none).

    Host-side container: ``names`` holds strings, so hand the array fields (not the tuple) to
    jitted code.
    """

    time: np.ndarray
    cartesian: np.ndarray
    joints: np.ndarray
    names: tuple = ()
    durations: np.ndarray | None = None
    quats: np.ndarray | None = None
    flags: dict | None = None

    @property
    def num_demos(self) -> int:
        """Number M of demonstrations."""
        return int(np.shape(self.time)[0])

    def take(self, indices) -> Demonstrations:
        """The demonstrations at ``indices`` (ints, or names), in that order, with their names and durations.

        Examples:
            >>> d = Demonstrations(np.zeros((3, 4)), np.zeros((3, 4, 3)), np.zeros((3, 4, 2)), ("a", "b", "c"))
            >>> d.take([2, 0]).names, d.take(["b"]).joints.shape
            (('c', 'a'), (1, 4, 2))
        """
        m = self.num_demos
        idx = []
        for i in np.atleast_1d(np.asarray(indices, dtype=object)).tolist():
            if isinstance(i, str):
                if i not in self.names:
                    raise InvalidInputError("indices", f"no demonstration {i!r}; names: {', '.join(self.names)}")
                idx.append(self.names.index(i))
            elif isinstance(i, (int, np.integer)) and not isinstance(i, bool) and -m <= int(i) < m:
                idx.append(int(i) % m)
            else:
                raise InvalidInputError("indices", f"{i!r} is not a demonstration index in [0, {m}) or a name")
        return Demonstrations(
            np.asarray(self.time)[idx], np.asarray(self.cartesian)[idx], np.asarray(self.joints)[idx],
            tuple(self.names[i] for i in idx) if self.names else (),
            None if self.durations is None else np.asarray(self.durations)[idx],
            None if self.quats is None else np.asarray(self.quats)[idx],
            None if self.flags is None else {k: np.asarray(v)[idx] for k, v in self.flags.items()})


@dataclasses.dataclass(frozen=True)
class DemoSource:
    """Where a demonstration set is stored and how to prepare it (plain settings, YAML-friendly).

    Attributes:
        path: a file, a directory (every file of the format in it; one demo per CSV file) or a
            glob pattern; ``pkg://package/relative/path`` names a file shipped inside a package.
        format: ``"auto"`` (from the suffix), ``"npz"``, ``"csv"`` or ``"hdf5"``.
        group: HDF5 group holding one sub-group per demonstration (``""`` = the root), e.g.
            ``"participants"`` or ``"data"``.
        include: names of the demonstrations to keep, in this order (default: all, sorted
            naturally). With several HDF5 / npz files, names are ``<file stem>/<demo>``; a CSV
            demo is named after its file stem.
        keys: field -> key, for ``time``, ``joints``, ``cartesian`` and ``quats`` (syntax in
            :mod:`jaxhybrid.demo_files`, e.g. ``{"time": "states[0]", "joints": "states[1:8]"}``).
            Defaults: HDF5 ``t``/``q``/``x``; npz ``time``/``joints``/``cartesian``; CSV ``t``,
            the ``q0, q1, ...`` columns, and every other column (less the orientation and flag
            columns). An empty key means "absent". ``quats`` (no default: orientations are read
            only when asked for) selects 4 values per sample, e.g. ``"ee_quat_xyzw"`` or, in a
            CSV, ``"qx,qy,qz,qw"``.
        quat_order: component order of the file's quaternions, ``"wxyz"`` or ``"xyzw"`` (ROS,
            SciPy). Required with ``keys.quats``: a swapped unit quaternion is still a unit
            quaternion, so the order is never guessed. They are stored as wxyz.
        flag_keys: per-sample flags to load, name -> key (same syntax, one value per sample),
            e.g. ``{"upright": "constraints[0]"}``. Boolean datasets stay boolean; anything else
            is read as float.
        joint_columns: optional mapping file column -> robot joint name. A column is a name (CSV
            header, or an entry of the HDF5 ``joint_names`` attribute) or a position (int)
            within the selected joint columns; for CSV without ``keys.joints`` the mapping's own
            columns are the joint columns. The joints are reordered to ``robot.joint_names``
            (every robot joint must be mapped); without a robot, to the mapping's order.
        cartesian: ``"file"`` (read it with ``keys.cartesian``) or ``"fk"`` (the robot's forward
            kinematics of the joints, after resampling, so both spaces agree exactly).
        dt: sample period in s, used when there is no time key.
        num_steps: resample every demonstration to this many samples; ``None`` keeps the recorded
            samples (all demonstrations must then have the same length).
        time_normalisation: ``"auto"``, ``True`` or ``False`` (see the module docstring).
        duration: common duration in s after normalisation (default: the mean recorded duration;
            setting it turns ``"auto"`` normalisation on).
        min_demos: fewer demonstrations than this is an error.
        data_root: folder that a relative ``path`` is resolved against (``""``: the current
            folder); a missing file is then reported with this setting named.

    The same settings in YAML (a ``demos`` configuration group entry), e.g. robosuite's layout::

        path: ${data_root}/robosuite-panda-teleop/lift.hdf5
        group: data
        keys: {time: "states[0]", joints: "states[1:8]"}
        cartesian: fk
        num_steps: 200
    """

    path: str = ""
    format: str = "auto"
    group: str = ""
    include: Tuple[str, ...] = ()
    keys: Dict[str, Any] = dataclasses.field(default_factory=dict)
    joint_columns: Dict[Any, str] = dataclasses.field(default_factory=dict)
    cartesian: str = "file"
    dt: Optional[float] = None
    num_steps: Optional[int] = None
    time_normalisation: Any = "auto"
    duration: Optional[float] = None
    min_demos: int = 1
    data_root: str = ""
    quat_order: Optional[str] = None
    flag_keys: Dict[str, Any] = dataclasses.field(default_factory=dict)

    @classmethod
    def from_dict(cls, settings) -> DemoSource:
        """Build from a mapping (e.g. an OmegaConf ``DictConfig``); lists become tuples.

        Raises:
            InvalidInputError: an unknown setting (the message lists the valid ones).
        """
        valid = {f.name for f in dataclasses.fields(cls)}
        plain = _plain(settings)
        if not isinstance(plain, dict):
            raise InvalidInputError("demos", f"expected a mapping of settings, got {type(settings).__name__}")
        unknown = sorted(set(plain) - valid)
        if unknown:
            raise InvalidInputError(f"demos.{unknown[0]}", f"unknown setting; valid ones: {', '.join(sorted(valid))}")
        if plain.get("include") is not None:
            plain["include"] = tuple(str(n) for n in plain["include"])
        for name in ("keys", "joint_columns", "flag_keys"):
            if name in plain and plain[name] is None:
                plain[name] = {}
        if plain.get("path") is not None:
            plain["path"] = str(plain["path"])
        return cls(**plain)

    def __hash__(self):  # keys / joint_columns are dicts: hash a frozen view of them
        return hash(tuple(_frozen(getattr(self, f.name)) for f in dataclasses.fields(self)))

    def replace(self, **changes) -> DemoSource:
        """A copy with some settings changed."""
        return dataclasses.replace(self, **changes)


def _frozen(value):
    if isinstance(value, Mapping):
        return tuple(sorted(((str(k), _frozen(v)) for k, v in value.items())))
    if isinstance(value, (list, tuple)):
        return tuple(_frozen(v) for v in value)
    return value


def _plain(value):
    """Convert OmegaConf containers / lists to plain dicts and tuples."""
    try:
        from omegaconf import DictConfig, ListConfig, OmegaConf
    except ImportError:  # pragma: no cover - omegaconf is optional
        pass
    else:
        if isinstance(value, (DictConfig, ListConfig)):
            value = OmegaConf.to_container(value, resolve=True)
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        value = {f.name: getattr(value, f.name) for f in dataclasses.fields(value)}
    if isinstance(value, Mapping):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return tuple(_plain(v) for v in value)
    return value


# ---------------------------------------------------------------------------------------------
# array-level helpers (kept API)


def _check_num_steps(num_steps) -> int:
    if isinstance(num_steps, bool) or not isinstance(num_steps, (int, np.integer)) or num_steps < 3:
        raise InvalidInputError("num_steps", f"must be an integer >= 3, got {num_steps!r}")
    return int(num_steps)


def _check_time(field: str, time) -> np.ndarray:
    t = as_finite_array(field, time, ndim=1)
    if t.size < 3:
        raise InvalidInputError(field, f"needs at least 3 samples, got {t.size}")
    if np.any(np.diff(t) <= 0):
        raise InvalidInputError(field, f"time stamps must be strictly increasing (first bad index {int(np.argmax(np.diff(t) <= 0)) + 1})")
    return t


def _interp_columns(u_new: np.ndarray, u: np.ndarray, values: np.ndarray) -> np.ndarray:
    cols = values.reshape(u.size, -1)
    out = np.stack([np.interp(u_new, u, cols[:, j]) for j in range(cols.shape[1])], axis=-1)
    return out.reshape((u_new.size,) + values.shape[1:])


def continuous_signs(quats) -> np.ndarray:
    """Flip signs along a sequence (L, 4) so that consecutive quaternions have a dot product >= 0.

    The float64 NumPy twin of :func:`jaxhybrid.quaternion.make_continuous` (same rule: each sample
    joins the hemisphere of the previous, already aligned one); the rotations are unchanged.
    """
    q = np.asarray(quats, dtype=np.float64)
    dots = np.sum(q[1:] * q[:-1], axis=-1)
    signs = np.concatenate([[1.0], np.cumprod(np.where(dots < 0, -1.0, 1.0))])
    return q * signs[:, None]


def _slerp_columns(u_new: np.ndarray, u: np.ndarray, quats: np.ndarray) -> np.ndarray:
    """Slerp between the neighbouring samples of sign-continuous unit quaternions (L, 4) at ``u_new``."""
    i = np.clip(np.searchsorted(u, u_new, side="right") - 1, 0, u.size - 2)
    f = np.clip((u_new - u[i]) / (u[i + 1] - u[i]), 0.0, 1.0)[:, None]
    a, b = quats[i], quats[i + 1]
    b = np.where(np.sum(a * b, axis=-1, keepdims=True) < 0, -b, b)
    cos = np.clip(np.sum(a * b, axis=-1, keepdims=True), -1.0, 1.0)
    theta = np.arccos(cos)
    sin = np.sin(theta)
    small = sin < 1e-9
    safe = np.where(small, 1.0, sin)
    wa = np.where(small, 1.0 - f, np.sin((1.0 - f) * theta) / safe)
    wb = np.where(small, f, np.sin(f * theta) / safe)
    out = wa * a + wb * b
    return out / np.linalg.norm(out, axis=-1, keepdims=True)


def _resample_flag(u_new: np.ndarray, u: np.ndarray, flag: np.ndarray) -> np.ndarray:
    """A boolean flag takes the value of the nearest sample (in normalised time); a float flag is linear."""
    if flag.dtype == np.bool_:
        nearest = np.rint(np.interp(u_new, u, np.arange(u.size, dtype=float))).astype(int)
        return flag[nearest]
    return np.interp(u_new, u, flag)


def resample_quats(time, quats, num_steps: int, order: str) -> tuple[np.ndarray, np.ndarray]:
    """Resample one demonstration's orientations onto ``num_steps`` points, on the sphere (slerp).

    Like :func:`resample` (points equally spaced between the first and last time stamp), but
    each new orientation is the spherical linear interpolation between its two neighbouring
    samples, after making the signs continuous; a linear blend of quaternions would leave the
    sphere and speed up the rotation in the middle of each interval.

    Args:
        time: (L,) strictly increasing time stamps, L >= 3.
        quats: (L, 4) unit quaternions in ``order``.
        num_steps: number of output samples N >= 3.
        order: ``"wxyz"`` or ``"xyzw"`` (required).

    Returns:
        ``(new_time, new_quats)``: (N,) and (N, 4) **wxyz**, signs continuous.

    Examples:
        >>> t = np.array([0.0, 1.0, 2.0])
        >>> q = np.array([[1.0, 0, 0, 0], [np.cos(0.25), 0, 0, np.sin(0.25)], [np.cos(0.5), 0, 0, np.sin(0.5)]])
        >>> np.round(resample_quats(t, q, 5, "wxyz")[1][1], 6)   # a quarter of the way: 0.25 rad about z
        array([0.992198, 0.      , 0.      , 0.124675])
    """
    t = _check_time("time", time)
    q = check_quaternion("quats", quats, order)
    if q.ndim != 2 or q.shape[0] != t.size:
        raise InvalidInputError("quats", f"expected shape ({t.size}, 4), got {q.shape}")
    n = _check_num_steps(num_steps)
    u_new = np.linspace(0.0, 1.0, n)
    u = (t - t[0]) / (t[-1] - t[0])
    return t[0] + u_new * (t[-1] - t[0]), _slerp_columns(u_new, u, continuous_signs(q))


def resample(time, values, num_steps: int) -> tuple[np.ndarray, np.ndarray]:
    """Linearly resample one demonstration onto ``num_steps`` points of its normalised time.

    Args:
        time: (L,) strictly increasing time stamps, L >= 3.
        values: (L,) or (L, C) samples.
        num_steps: number of output samples N >= 3.

    Returns:
        ``(new_time, new_values)``: (N,) and (N,) or (N, C).

    Raises:
        InvalidInputError: naming the offending field.
    """
    t = _check_time("time", time)
    v = as_finite_array("values", values)
    if v.ndim not in (1, 2) or v.shape[0] != t.size:
        raise InvalidInputError("values", f"expected shape ({t.size},) or ({t.size}, C), got {v.shape}")
    n = _check_num_steps(num_steps)
    u_new = np.linspace(0.0, 1.0, n)
    u = (t - t[0]) / (t[-1] - t[0])
    return t[0] + u_new * (t[-1] - t[0]), _interp_columns(u_new, u, v)


def _as_list(field: str, seq) -> list:
    if isinstance(seq, np.ndarray) or hasattr(seq, "__array__"):
        arr = np.asarray(seq)
        return [arr[i] for i in range(arr.shape[0])] if arr.ndim >= 1 else []
    try:
        return list(seq)
    except TypeError:
        raise InvalidInputError(field, f"must be a sequence of per-demonstration arrays, got {type(seq).__name__}") from None


def _check_names(names, m: int) -> tuple[str, ...]:
    if names is None:
        return tuple(f"demo_{i:03d}" for i in range(m))
    names = tuple(str(n) for n in names)
    if len(names) != m:
        raise InvalidInputError("names", f"has {len(names)} entries for {m} demonstrations")
    if len(set(names)) != m:
        raise InvalidInputError("names", f"names must be distinct, got {list(names)}")
    return names


def make_demonstrations(times, cartesian, joints, num_steps: int | None = None, names=None, *, quats=None,
                        quat_order: str | None = None, flags=None) -> Demonstrations:
    """Validate demonstrations given in both spaces and resample them to a common length.

    Each demonstration is resampled on its own time (stamps are not shifted, durations are kept:
    no time normalisation; :func:`load_demos` does that).

    Args:
        times: M time-stamp vectors (L_i,), as a list or an (M, L) array.
        cartesian: M arrays (L_i, C).
        joints: M arrays (L_i, D).
        num_steps: common length N; ``None`` keeps the recorded samples (all L_i must then be equal).
        names: M distinct demonstration names (default ``demo_000, demo_001, ...``).
        quats: optional M arrays (L_i, 4) of hand orientations (unit quaternions in
            ``quat_order``); resampled by slerp, stored wxyz with continuous signs.
        quat_order: ``"wxyz"`` or ``"xyzw"``; required with ``quats``.
        flags: optional mapping name -> M arrays (L_i,) of per-sample flags (bool: nearest
            sample when resampled; float: linear).

    Returns:
        The :class:`Demonstrations` (``durations`` = last minus first time stamp).

    Raises:
        InvalidInputError: naming the offending field (e.g. ``cartesian[2]``).
    """
    t_list, c_list, q_list = _as_list("times", times), _as_list("cartesian", cartesian), _as_list("joints", joints)
    m = len(t_list)
    if m == 0:
        raise InvalidInputError("times", "no demonstrations given")
    for name, lst in (("cartesian", c_list), ("joints", q_list)):
        if len(lst) != m:
            raise InvalidInputError(name, f"has {len(lst)} demonstrations but times has {m}")
    names = _check_names(names, m)
    if num_steps is not None:
        num_steps = _check_num_steps(num_steps)
    ts, cs, qs = [], [], []
    for i in range(m):
        t = _check_time(f"times[{i}]", t_list[i])
        c = as_finite_array(f"cartesian[{i}]", c_list[i], ndim=2)
        q = as_finite_array(f"joints[{i}]", q_list[i], ndim=2)
        for name, arr, ref in (("cartesian", c, cs), ("joints", q, qs)):
            if arr.shape[0] != t.size:
                raise InvalidInputError(f"{name}[{i}]", f"has {arr.shape[0]} samples but times[{i}] has {t.size}")
            if ref and arr.shape[1] != ref[0].shape[1]:
                raise InvalidInputError(f"{name}[{i}]", f"has {arr.shape[1]} columns, demonstration 0 has {ref[0].shape[1]}")
        ts.append(t), cs.append(c), qs.append(q)
    rs = _orientations_of(quats, quat_order, ts)
    fs = _flags_of(flags, ts)
    lengths = {t.size for t in ts}
    if num_steps is None:
        if len(lengths) > 1:
            raise InvalidInputError("num_steps", f"demonstrations have different lengths {sorted(lengths)}; give num_steps to resample")
        time = np.stack(ts)
        return Demonstrations(time, np.stack(cs), np.stack(qs), names, time[:, -1] - time[:, 0],
                              None if rs is None else np.stack(rs), _stack_flags(fs))
    out_t, out_c, out_q = [], [], []
    out_r = None if rs is None else []
    out_f = None if fs is None else {k: [] for k in fs}
    u_new = np.linspace(0.0, 1.0, num_steps)
    for i, (t, c, q) in enumerate(zip(ts, cs, qs)):
        nt, nc = resample(t, c, num_steps)
        _, nq = resample(t, q, num_steps)
        out_t.append(nt), out_c.append(nc), out_q.append(nq)
        u = (t - t[0]) / (t[-1] - t[0])
        if out_r is not None:
            out_r.append(_slerp_columns(u_new, u, rs[i]))
        for k in out_f or {}:
            out_f[k].append(_resample_flag(u_new, u, fs[k][i]))
    time = np.stack(out_t)
    return Demonstrations(time, np.stack(out_c), np.stack(out_q), names, time[:, -1] - time[:, 0],
                          None if out_r is None else np.stack(out_r), _stack_flags(out_f))


def _orientations_of(quats, order, ts: list) -> list | None:
    if quats is None:
        return None
    if order is None:
        raise InvalidInputError("quat_order", "quats are given but not their component order: set quat_order to "
                                              "'wxyz' or 'xyzw'; it is never guessed")
    check_order("quat_order", order)
    r_list = _as_list("quats", quats)
    if len(r_list) != len(ts):
        raise InvalidInputError("quats", f"has {len(r_list)} demonstrations but times has {len(ts)}")
    return [_check_quats(f"quats[{i}]", f"demo {i}", r, order, t.size) for i, (r, t) in enumerate(zip(r_list, ts))]


def _flags_of(flags, ts: list) -> dict | None:
    if flags is None:
        return None
    if not isinstance(flags, Mapping):
        raise InvalidInputError("flags", f"must be a mapping name -> per-demonstration arrays, got {type(flags).__name__}")
    out = {}
    for k, seq in flags.items():
        lst = _as_list(f"flags.{k}", seq)
        if len(lst) != len(ts):
            raise InvalidInputError(f"flags.{k}", f"has {len(lst)} demonstrations but times has {len(ts)}")
        out[str(k)] = [_check_flag(f"flags.{k}", f"demo {i}", f, t.size) for i, (f, t) in enumerate(zip(lst, ts))]
    return out


def _stack_flags(flags: dict | None) -> dict | None:
    return None if not flags else {k: np.stack(v) for k, v in flags.items()}


# ---------------------------------------------------------------------------------------------
# npz and CSV (kept API)


DUPLICATE_RTOL = 1e-3
"""Default relative tolerance of :func:`find_duplicate_demos` (a fraction of the data's extent)."""


def find_duplicate_demos(demos: Demonstrations, rtol: float = DUPLICATE_RTOL) -> list[tuple[int, int, float]]:
    """Pairs of demonstrations that are identical or near-identical in both spaces.

    Demos i < j are near-identical when, in the Cartesian and in the joint space alike, no sample
    differs by more than ``rtol`` times the extent of that space over the whole set (the largest
    peak-to-peak range of a coordinate; 1 if the set does not move at all). ``rtol = 0`` finds
    exact copies only. A duplicated demo adds no information but counts twice in the GMM fits.

    Args:
        demos: :class:`Demonstrations` (M, N) in both spaces.
        rtol: relative tolerance (>= 0).

    Returns:
        ``[(i, j, d), ...]``, ``d`` the larger of the two relative distances (0 for exact copies).

    Examples:
        >>> import numpy as np
        >>> t = np.linspace(0.0, 1.0, 5)
        >>> x = [np.outer(t, [1.0, 0.0, 0.0]) * s for s in (1.0, 1.0, 2.0)]
        >>> q = [np.outer(t, [0.5, 0.2]) * s for s in (1.0, 1.0, 2.0)]
        >>> find_duplicate_demos(make_demonstrations([t] * 3, x, q))
        [(0, 1, 0.0)]
    """
    tol = float(in_range("rtol", scalar("rtol", rtol), 0.0))
    found = []
    arrays = [np.asarray(demos.cartesian, float), np.asarray(demos.joints, float)]
    scales = []
    for arr in arrays:
        extent = float(np.max(np.ptp(arr.reshape(-1, arr.shape[-1]), axis=0))) if arr.size else 0.0
        scales.append(extent if extent > 0 else 1.0)
    m = arrays[0].shape[0]
    for i in range(m):
        for j in range(i + 1, m):
            d = max(float(np.max(np.abs(a[i] - a[j]))) / sc for a, sc in zip(arrays, scales))
            if d <= tol:
                found.append((i, j, d))
    return found


def save_npz(demos: Demonstrations, path) -> Path:
    """Write demonstrations to ``path`` (keys ``time``, ``cartesian``, ``joints``, ``names``, ``durations``;
    ``quats_wxyz`` and ``flag.<name>`` when the demos carry orientations and flags).

    ``.npz`` is appended when missing. The write is atomic. Returns the path written.
    """
    path = Path(path)
    if path.suffix != ".npz":
        path = path.with_name(path.name + ".npz")
    arrays = {"time": np.asarray(demos.time), "cartesian": np.asarray(demos.cartesian), "joints": np.asarray(demos.joints)}
    names = tuple(getattr(demos, "names", ()) or ())
    if names:
        arrays["names"] = np.array([str(n) for n in names], dtype=str)
    if getattr(demos, "durations", None) is not None:
        arrays["durations"] = np.asarray(demos.durations, dtype=np.float64)
    if getattr(demos, "quats", None) is not None:
        arrays["quats_wxyz"] = np.asarray(demos.quats)  # the order is in the key: never guessed on reading
    for name, f in (getattr(demos, "flags", None) or {}).items():
        arrays[f"flag.{name}"] = np.asarray(f)
    with atomic_write(path) as tmp:
        with open(tmp, "wb") as fh:
            np.savez(fh, **arrays)
    return path


def load_npz(path, num_steps: int | None = None) -> Demonstrations:
    """Read demonstrations written by :func:`save_npz` (or per-demo keys, see the module docstring).

    Raises:
        InvalidInputError: ``path`` unreadable or missing keys; bad content as in :func:`make_demonstrations`.
    """
    try:
        with open(path, "rb") as fh:  # our own handle: closed even when numpy fails half-way (damaged zip)
            archive = np.load(fh, allow_pickle=False)
            if not hasattr(archive, "files"):
                raise InvalidInputError("path", f"{path} holds a single array, not an npz archive")
            with archive:
                data = {k: archive[k] for k in archive.files}  # read everything while the file is open
    except InvalidInputError:
        raise
    except Exception as exc:  # OSError, BadZipFile, EOFError, ValueError (pickled object arrays refused)
        raise InvalidInputError("path", f"cannot read {path} as npz ({exc})") from None
    keys = set(data)
    if {"time", "cartesian", "joints"} <= keys:
        names = [str(n) for n in data["names"]] if "names" in keys else None
        flags = {k[len("flag."):]: data[k] for k in sorted(keys) if k.startswith("flag.")} or None
        quats = data.get("quats_wxyz")
        demos = make_demonstrations(data["time"], data["cartesian"], data["joints"], num_steps, names=names,
                                    quats=quats, quat_order=None if quats is None else "wxyz", flags=flags)
        if "durations" in keys:
            durations = as_finite_array("durations", data["durations"], shape=(demos.time.shape[0],))
            demos = demos._replace(durations=durations)
        return demos
    m = 0
    while f"time_{m}" in keys:
        m += 1
    if m == 0:
        raise InvalidInputError("path", f"{path} has neither keys time/cartesian/joints nor time_0..., found {sorted(keys)}")
    for name in ("cartesian", "joints"):
        missing = [f"{name}_{i}" for i in range(m) if f"{name}_{i}" not in keys]
        if missing:
            raise InvalidInputError("path", f"{path} lacks keys {missing}")
    return make_demonstrations(
        [data[f"time_{i}"] for i in range(m)],
        [data[f"cartesian_{i}"] for i in range(m)],
        [data[f"joints_{i}"] for i in range(m)],
        num_steps,
    )


def save_csv(demos: Demonstrations, directory, prefix: str = "demo") -> list[Path]:
    """Write one CSV per demonstration (``{prefix}_{i:03d}.csv``); returns the paths.

    All files are first written to temporary files; they replace the targets only once every one
    of them is complete (a failure leaves the folder as it was).
    """
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    c, d = np.shape(demos.cartesian[0])[-1], np.shape(demos.joints[0])[-1]
    header = ["t"] + [f"c{j}" for j in range(c)] + [f"q{j}" for j in range(d)]
    paths = [directory / f"{prefix}_{i:03d}.csv" for i in range(len(demos.time))]
    with ExitStack() as stack:  # every file is written to a temporary first; all replaced at the end
        temps = [stack.enter_context(atomic_write(path)) for path in paths]
        for i, tmp in enumerate(temps):
            rows = np.concatenate([np.asarray(demos.time[i])[:, None], demos.cartesian[i], demos.joints[i]], axis=1)
            np.savetxt(tmp, rows, delimiter=",", header=",".join(header), comments="", fmt="%.17g")
    return paths


def load_csv(paths, num_steps: int | None = None, *, time_column: str = "t", joint_columns=None,
             cartesian_columns=None, joint_names=None) -> Demonstrations:
    """Read one CSV file per demonstration (format in the module docstring).

    Args:
        paths: list of file paths (in demonstration order); the names are the file stems.
        num_steps: common length N, needed if the files have different lengths.
        time_column: name of the time column (seconds).
        joint_columns: the joint columns: a sequence of column names (in joint order) or a
            mapping column name -> joint name (ordered as ``joint_names`` when given, else in
            mapping order). Default: the ``q0, q1, ...`` columns.
        cartesian_columns: sequence of Cartesian column names (default: every other column).
        joint_names: joint order for a ``joint_columns`` mapping (e.g. ``robot.joint_names``).

    Raises:
        InvalidInputError: naming the offending field (``paths[i]`` for file problems).
    """
    paths = [paths] if isinstance(paths, (str, Path)) else list(paths)
    if not paths:
        raise InvalidInputError("paths", "no files given")
    keys: dict = {"time": time_column}
    if isinstance(joint_columns, Mapping):
        mapping = {str(k): str(v) for k, v in joint_columns.items()}
        if joint_names is not None:
            missing = [n for n in joint_names if n not in mapping.values()]
            if missing:
                raise InvalidInputError("joint_columns", f"joints {missing} are not mapped; mapping: {mapping}")
            inverse = {v: k for k, v in mapping.items()}
            keys["joints"] = tuple(inverse[n] for n in joint_names)
        else:
            keys["joints"] = tuple(mapping)
    elif joint_columns is not None:
        keys["joints"] = tuple(str(k) for k in joint_columns)
    if cartesian_columns is not None:
        keys["cartesian"] = tuple(str(k) for k in cartesian_columns)
    times, carts, joints, header0 = [], [], [], None
    for i, path in enumerate(paths):
        path = Path(path)
        try:
            header, _ = _files.read_csv_table(f"paths[{i}]", path)
            if header0 is None:
                header0 = header
            elif header != header0:
                raise InvalidInputError(f"paths[{i}]", f"{path}: columns {header} differ from those of paths[0] {header0}")
            (raw,) = _files.read_csv([path], keys, want_cartesian=True, need_time=True, joint_columns={})
        except InvalidInputError as exc:
            if exc.field.startswith("paths["):
                raise
            raise InvalidInputError(f"paths[{i}]", str(exc)) from None
        times.append(raw.time), carts.append(raw.cartesian), joints.append(raw.joints)
    return make_demonstrations(times, carts, joints, num_steps, names=[Path(p).stem for p in paths])


# ---------------------------------------------------------------------------------------------
# load_demos


def _check_values(field: str, raw, what: str, arr: np.ndarray, ndim: int) -> np.ndarray:
    where = f"{raw.file} demo {raw.name!r}"
    if arr.ndim == 1 and ndim == 2:
        arr = arr[:, None]
    if arr.ndim != ndim:
        raise InvalidInputError(field, f"{where}: {what} must have {ndim} dimension(s) (samples{', columns' if ndim == 2 else ''}), got shape {arr.shape}")
    bad = ~np.isfinite(arr)
    if bad.any():
        idx = np.argwhere(bad)[0]
        col = f", column {int(idx[1])}" if arr.ndim == 2 else ""
        raise InvalidInputError(field, f"{where}: {what} has {int(bad.sum())} NaN/inf value(s); first at row {int(idx[0])}{col} (value {arr[tuple(idx)]})")
    big = np.abs(arr) > _FLOAT32_MAX
    if big.any():
        idx = np.argwhere(big)[0]
        col = f", column {int(idx[1])}" if arr.ndim == 2 else ""
        raise InvalidInputError(field, f"{where}: {what} exceeds the float32 range (|x| > {_FLOAT32_MAX:.3g}) at row {int(idx[0])}{col} (value {arr[tuple(idx)]:.6g})")
    return arr


def _check_quats(field: str, where: str, quats, order: str, n: int) -> np.ndarray:
    """Validated (n, 4) wxyz quaternions of one demonstration, signs made continuous."""
    arr = np.asarray(quats)
    if arr.shape != (n, 4):
        raise InvalidInputError(field, f"{where}: orientations must be (samples, 4) = ({n}, 4), got shape {arr.shape}")
    try:
        wxyz = check_quaternion(field, arr, order)
    except InvalidInputError as exc:
        raise InvalidInputError(exc.field, f"{where}: {str(exc).split(': ', 1)[1]}") from None
    return continuous_signs(wxyz)


def _check_flag(field: str, where: str, flag, n: int) -> np.ndarray:
    """One demonstration's (n,) flag: bool kept, anything else float64 and finite."""
    arr = np.asarray(flag)
    if arr.ndim == 2 and arr.shape[1] == 1:
        arr = arr[:, 0]
    if arr.shape != (n,):
        raise InvalidInputError(field, f"{where}: a flag has one value per sample ({n},), got shape {arr.shape}")
    if arr.dtype == np.bool_:
        return arr
    arr = arr.astype(np.float64)
    bad = ~np.isfinite(arr)
    if bad.any():
        raise InvalidInputError(field, f"{where}: {int(bad.sum())} NaN/inf value(s); first at row {int(np.argmax(bad))}")
    return arr


def _source_of(source) -> DemoSource:
    if isinstance(source, DemoSource):
        return source
    if isinstance(source, (str, Path)):
        return DemoSource(path=str(source))
    if isinstance(source, Mapping) or hasattr(source, "keys"):
        return DemoSource.from_dict(source)
    raise InvalidInputError("source", f"expected a DemoSource, a mapping of its settings or a path, got {type(source).__name__}")


def _normalisation_flag(value):
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    text = str(value).strip().lower()
    if text == "auto":
        return "auto"
    if text in ("true", "on", "yes", "1"):
        return True
    if text in ("false", "off", "no", "0", "none"):
        return False
    raise InvalidInputError("time_normalisation", f"must be 'auto', true or false, got {value!r}")


def _check_settings(src: DemoSource) -> None:
    if src.format not in ("auto", "npz", "csv", "hdf5"):
        raise InvalidInputError("format", f"must be one of auto, npz, csv, hdf5; got {src.format!r}")
    if src.cartesian not in ("file", "fk"):
        raise InvalidInputError("cartesian", f"must be 'file' or 'fk', got {src.cartesian!r}")
    if src.num_steps is not None:
        _check_num_steps(src.num_steps)
    for name in ("dt", "duration"):
        val = getattr(src, name)
        if val is None:
            continue
        try:
            ok = not isinstance(val, bool) and np.isfinite(float(val)) and float(val) > 0
        except (TypeError, ValueError):
            ok = False
        if not ok:
            raise InvalidInputError(name, f"must be a positive number of seconds, got {val!r}")
    if not isinstance(src.keys, Mapping):
        raise InvalidInputError("keys", f"must be a mapping field -> key, got {type(src.keys).__name__}")
    unknown = sorted(set(src.keys) - {"time", "joints", "cartesian", "quats"})
    if unknown:
        raise InvalidInputError(f"keys.{unknown[0]}", "unknown field; the fields are time, joints, cartesian, quats")
    if _files.key_or_none(dict(src.keys), "quats", None) is not None:
        if src.quat_order is None:
            raise InvalidInputError("quat_order", f"keys.quats = {src.keys['quats']!r} is given but not the component "
                                                  "order of those quaternions: set quat_order to 'wxyz' or 'xyzw' (ROS, SciPy); "
                                                  "it is never guessed")
        check_order("quat_order", src.quat_order)
    elif src.quat_order is not None:
        check_order("quat_order", src.quat_order)
    if not isinstance(src.flag_keys, Mapping):
        raise InvalidInputError("flag_keys", f"must be a mapping flag name -> key, got {type(src.flag_keys).__name__}")
    for name, key in src.flag_keys.items():
        if not str(name) or _files.key_or_none({"k": key}, "k", None) is None:
            raise InvalidInputError(f"flag_keys.{name}", f"needs a non-empty name and key, got {name!r}: {key!r}")
    if not isinstance(src.joint_columns, Mapping):
        raise InvalidInputError("joint_columns", f"must be a mapping column -> joint name, got {type(src.joint_columns).__name__}")
    if isinstance(src.min_demos, bool) or not isinstance(src.min_demos, (int, np.integer)) or src.min_demos < 1:
        raise InvalidInputError("min_demos", f"must be a positive integer, got {src.min_demos!r}")
    if isinstance(src.include, str):
        raise InvalidInputError("include", f"must be a list of demo names, got the string {src.include!r}")
    _normalisation_flag(src.time_normalisation)


def _read_raw(src: DemoSource) -> list:
    suffixes = {"npz": (".npz",), "csv": (".csv", ".txt"), "hdf5": _files.HDF5_SUFFIXES}
    want_x = src.cartesian == "file"
    need_time = src.dt is None
    fmt = src.format
    known = tuple(x for v in suffixes.values() for x in v)
    path = src.path
    if src.data_root and not str(path).startswith(_files.PACKAGE_PREFIX) and not Path(str(path)).expanduser().is_absolute():
        path = str(Path(str(src.data_root)).expanduser() / str(path))
    try:
        paths = _files.expand_paths(path, suffixes.get(fmt, known))
    except InvalidInputError as exc:
        if src.data_root and exc.field == "path":
            root = Path(str(src.data_root)).expanduser()
            hint = "" if root.is_dir() else " (that folder does not exist)"
            raise InvalidInputError("path", f"{exc.args[0].split(': ', 1)[1]}; data_root = {str(src.data_root)!r}{hint}: "
                                    "set data_root to the folder that holds the data") from None
        raise
    formats = [fmt if fmt != "auto" else _files.detect_format(p) for p in paths]
    if len(set(formats)) > 1:
        raise InvalidInputError("format", f"{src.path}: files of several formats {sorted(set(formats))}; set format")
    fmt = formats[0]
    keys = dict(src.keys)
    if fmt == "csv":
        return _files.read_csv(paths, keys, want_x, need_time, dict(src.joint_columns), dict(src.flag_keys))
    per_file = []
    for p in paths:
        if fmt == "hdf5":
            per_file.append(_files.read_hdf5(p, src.group, keys, want_x, need_time, dict(src.flag_keys)))
        else:
            per_file.append(_files.read_npz(p, keys, want_x, need_time, dict(src.flag_keys)))
    if len(paths) > 1:  # several files: "<file stem>/<demo>"
        for p, raws in zip(paths, per_file):
            for r in raws:
                r.name = f"{p.stem}/{r.name}"
    return [r for raws in per_file for r in raws]


def _map_joints(raws: list, src: DemoSource, robot) -> None:
    mapping = dict(src.joint_columns)
    robot_names = tuple(robot.joint_names) if robot is not None else None
    for r in raws:
        where = f"{r.file} demo {r.name!r}"
        ncol = r.joints.shape[1]
        labels = tuple(str(lbl) for lbl in r.joint_labels)
        if mapping:
            if robot_names is not None:
                unknown = sorted({str(v) for v in mapping.values()} - set(robot_names))
                if unknown:
                    raise InvalidInputError("joint_columns", f"{where}: {unknown} are not joints of robot {robot.name!r}; its joints: {', '.join(robot_names)}")
                order = robot_names
            else:
                order = tuple(str(v) for v in mapping.values())
            inverse: dict = {}
            for col, joint in mapping.items():
                if str(joint) in inverse:
                    raise InvalidInputError("joint_columns", f"joint {joint!r} is mapped twice")
                inverse[str(joint)] = col
            missing = [n for n in order if n not in inverse]
            if missing:
                raise InvalidInputError("joint_columns", f"{where}: robot joints {missing} are not mapped (mapping: {mapping})")
            idx = []
            for n in order:
                col = inverse[n]
                if str(col) in labels:
                    idx.append(labels.index(str(col)))
                    continue
                try:
                    pos = int(col)
                except (TypeError, ValueError):
                    shown = ", ".join(labels) or f"positions 0..{ncol - 1}"
                    raise InvalidInputError("joint_columns", f"{where}: no joint column {col!r}; the joint columns are: {shown}") from None
                if not 0 <= pos < ncol:
                    raise InvalidInputError("joint_columns", f"{where}: column position {pos} out of range, the joints key selects {ncol} columns")
                idx.append(pos)
            r.joints = r.joints[:, idx]
            r.joint_labels = tuple(order)
        elif (robot_names is not None and len(labels) == len(robot_names) and set(labels) == set(robot_names)
              and labels != robot_names):
            r.joints = r.joints[:, [labels.index(n) for n in robot_names]]
            r.joint_labels = robot_names
        if robot_names is not None and r.joints.shape[1] != len(robot_names):
            key = src.keys.get("joints", "(default)")
            raise InvalidInputError("keys.joints", f"{where}: {r.joints.shape[1]} joint columns (key {key!r}) but robot {robot.name!r} has {len(robot_names)} joints ({', '.join(robot_names)})")


def fk_positions(robot, joints) -> np.ndarray:
    """(..., 3) end-effector positions of ``robot`` at the joint vectors ``joints`` (..., D).

    MuJoCo C forward kinematics (``mj_kinematics``), float64, on the host: no JAX compile.
    """
    import mujoco

    q = np.asarray(joints, dtype=np.float64)
    flat = q.reshape(-1, q.shape[-1])
    if flat.shape[1] != robot.num_dofs:
        raise InvalidInputError("joints", f"has {flat.shape[1]} columns but robot {robot.name!r} has {robot.num_dofs} joints")
    m = robot.model
    d = mujoco.MjData(m)
    qpos = np.array(robot.qpos_held, dtype=np.float64)
    adr = list(robot.qpos_adr)
    out = np.empty((flat.shape[0], 3))
    xpos = d.site_xpos if robot.ee_kind == "site" else d.xpos
    for i, qi in enumerate(flat):
        qpos[adr] = qi
        d.qpos[:] = qpos
        mujoco.mj_kinematics(m, d)
        out[i] = xpos[robot.ee_id]
    return out.reshape(q.shape[:-1] + (3,))


def fk_orientations(robot, joints, kin=None) -> np.ndarray:
    """(..., 4) wxyz hand orientations of ``robot`` at the joint vectors ``joints`` (..., D).

    The chain backend's pose FK (:meth:`jaxhybrid.pose_kinematics.PoseKinematics.fk_pose`),
    vmapped over every joint vector and jitted once per call, in JAX's default float precision;
    the result is renormalised in float64 and, for (M, N, D) joints, made sign-continuous along
    each demonstration (axis -2).

    Args:
        robot: a :class:`jaxhybrid.robot.Robot`.
        joints: (..., D) joint positions.
        kin: its chain backend (default ``robot.chain()``).
    """
    import jax

    from jaxhybrid.pose_kinematics import pose_kinematics

    q = np.asarray(joints, dtype=np.float64)
    if q.ndim == 0 or q.shape[-1] != robot.num_dofs:
        raise InvalidInputError("joints", f"has shape {q.shape}, the last axis must be robot {robot.name!r}'s {robot.num_dofs} joints")
    pkin = pose_kinematics(robot, kin)
    flat = q.reshape(-1, q.shape[-1])
    # the kinematic constants are closed over: the chain kernels fold them at trace time
    fn = jax.jit(jax.vmap(lambda qi: pkin.fk_pose(qi)[1]))
    out = np.asarray(fn(flat), dtype=np.float64)
    out /= np.linalg.norm(out, axis=-1, keepdims=True)
    out = out.reshape(q.shape[:-1] + (4,))
    if out.ndim >= 2:
        seqs = out.reshape((-1,) + out.shape[-2:])
        out = np.stack([continuous_signs(s) for s in seqs]).reshape(out.shape)
    return out


def load_demos(source, robot=None, *, min_demos: int | None = None) -> Demonstrations:
    """Load, validate, time-normalise and resample a demonstration set.

    Args:
        source: a :class:`DemoSource` (or a mapping of its settings, or just a path).
        robot: a :class:`jaxhybrid.robot.Robot`; needed for ``cartesian="fk"``; orders the joints
            for ``joint_columns`` (or by the file's joint names); when given, the joint count is
            checked against it.
        min_demos: overrides ``source.min_demos``.

    Returns:
        The :class:`Demonstrations`, with ``names`` and the recorded ``durations``; every time
        row starts at 0.

    Raises:
        InvalidInputError: naming the file and the setting / key: missing or damaged file,
            missing key (the message lists those that exist), joint count that disagrees with
            the robot, too few demonstrations, NaN/inf or values beyond float32 (naming demo,
            row and column), time stamps that do not increase.

    Warns:
        UserWarning: time normalisation off while the durations differ by more than 20 %.
    """
    src = _source_of(source)
    _check_settings(src)
    need = int(min_demos if min_demos is not None else src.min_demos)
    if src.cartesian == "fk" and robot is None:
        raise InvalidInputError("cartesian", f"{src.path}: cartesian='fk' needs the robot (load_demos(source, robot))")
    try:
        raws = _read_raw(src)
    except InvalidInputError as exc:
        # a joint-space-only file: the Cartesian path is the robot's FK of the joints (said in the log)
        if src.cartesian != "file" or exc.field != "keys.cartesian" or "no array" not in str(exc):
            raise
        if robot is None:
            raise InvalidInputError("keys.cartesian", f"{exc.args[0].split(': ', 1)[-1]}; for joint-only demos set "
                                    "cartesian='fk' (command line: demos.cartesian=fk) and pass the robot") from None
        _log.warning("%s has no Cartesian data (%s): using cartesian=fk, the robot's forward kinematics of the joints",
                     src.path, exc.args[0].split(": ", 1)[-1].split(";")[0])
        src = dataclasses.replace(src, cartesian="fk")
        raws = _read_raw(src)
    raws.sort(key=lambda r: natural_key(r.name))
    available = [r.name for r in raws]
    if len(set(available)) != len(available):
        raise InvalidInputError("path", f"{src.path}: demonstration names repeat: {available}")
    if src.include:
        by_name = {r.name: r for r in raws}
        missing = [n for n in src.include if n not in by_name]
        if missing:
            raise InvalidInputError("include", f"{src.path}: no demonstration(s) {missing}; available: {', '.join(available)}")
        if len(set(src.include)) != len(src.include):
            raise InvalidInputError("include", f"names repeat: {list(src.include)}")
        raws = [by_name[n] for n in src.include]
    if len(raws) < need:
        field = "include" if src.include else "path"
        raise InvalidInputError(field, f"{src.path}: {len(raws)} demonstration(s), at least {need} needed (min_demos)")

    for r in raws:
        where = f"{r.file} demo {r.name!r}"
        r.joints = _check_values("keys.joints", r, "joints", r.joints, 2)
        if r.cartesian is not None:
            r.cartesian = _check_values("keys.cartesian", r, "cartesian", r.cartesian, 2)
        n = r.joints.shape[0]
        if r.time is None:
            if src.dt is None:
                raise InvalidInputError("keys.time", f"{where}: no time stamps (give keys.time or dt)")
            r.time = np.arange(n, dtype=np.float64) * float(src.dt)
        if r.time.ndim == 2 and r.time.shape[1] == 1:
            r.time = r.time[:, 0]
        r.time = _check_values("keys.time", r, "time", r.time, 1)
        for what, arr in (("time", r.time), ("cartesian", r.cartesian)):
            if arr is not None and arr.shape[0] != n:
                raise InvalidInputError(f"keys.{what}", f"{where}: {arr.shape[0]} {what} samples but {n} joint samples")
        if r.quats is not None:
            r.quats = _check_quats("keys.quats", where, r.quats, src.quat_order, n)
        r.flags = {k: _check_flag(f"flag_keys.{k}", where, v, n) for k, v in r.flags.items()}
        if n < 3:
            raise InvalidInputError("keys.joints", f"{where}: needs at least 3 samples, got {n}")
        step = np.diff(r.time)
        if np.any(step <= 0):
            row = int(np.argmax(step <= 0)) + 1
            raise InvalidInputError("keys.time", f"{where}: time stamps must increase strictly; row {row} ({r.time[row]!r}) follows {r.time[row - 1]!r}")
    for what in ("joints", "cartesian"):
        widths = {r.name: getattr(r, what).shape[1] for r in raws if getattr(r, what) is not None}
        if len(set(widths.values())) > 1:
            raise InvalidInputError(f"keys.{what}", f"{src.path}: demonstrations have different numbers of {what} columns: {widths}")
    _map_joints(raws, src, robot)

    spans = np.array([r.time[-1] - r.time[0] for r in raws])
    recorded = np.array([r.duration if r.duration is not None else s for r, s in zip(raws, spans)])
    flag = _normalisation_flag(src.time_normalisation)
    ratio = float(spans.max() / spans.min())
    normalise = (ratio > NORMALISE_ABOVE or src.duration is not None) if flag == "auto" else flag
    if not normalise and ratio > WARN_ABOVE:
        warnings.warn(
            f"{src.path}: demonstration durations differ by more than {100 * (WARN_ABOVE - 1):.0f} % "
            f"({spans.min():.4g} s to {spans.max():.4g} s) and time normalisation is off",
            UserWarning, stacklevel=2)
    duration = float(src.duration) if src.duration is not None else float(spans.mean())
    lengths = {r.joints.shape[0] for r in raws}
    n_out = src.num_steps
    if n_out is None and (normalise or len(lengths) > 1):
        if len(lengths) > 1:
            raise InvalidInputError("num_steps", f"{src.path}: demonstrations have different lengths ({min(lengths)} to {max(lengths)} samples); set num_steps to resample")
        n_out = next(iter(lengths))
    times, joints, carts, quats = [], [], [], []
    flags: dict = {k: [] for k in src.flag_keys}
    for r, span in zip(raws, spans):
        t = r.time - r.time[0]
        if n_out is None:  # keep the recorded samples
            times.append(t), joints.append(r.joints), carts.append(r.cartesian), quats.append(r.quats)
            for k in flags:
                flags[k].append(r.flags[str(k)])
            continue
        u_new = np.linspace(0.0, 1.0, int(n_out))
        u = t / span
        times.append(u_new * (duration if normalise else span))
        joints.append(_interp_columns(u_new, u, r.joints))
        carts.append(None if r.cartesian is None else _interp_columns(u_new, u, r.cartesian))
        quats.append(None if r.quats is None else _slerp_columns(u_new, u, r.quats))
        for k in flags:
            flags[k].append(_resample_flag(u_new, u, r.flags[str(k)]))
    joints_arr = np.stack(joints)
    cart_arr = fk_positions(robot, joints_arr) if src.cartesian == "fk" else np.stack(carts)
    return Demonstrations(np.stack(times), cart_arr, joints_arr, tuple(r.name for r in raws), recorded,
                          None if quats[0] is None else np.stack(quats),
                          {str(k): np.stack(v) for k, v in flags.items()} or None)
