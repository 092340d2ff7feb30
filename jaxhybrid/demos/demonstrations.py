"""Demonstrations in task (Cartesian) and joint space: the type, validation, resampling and time
normalisation.

All functions here are eager, host-side data preparation (NumPy, float64); the resulting arrays
are handed to the jitted core. Every check runs here, before anything is compiled. Reading sets from
files is :mod:`jaxhybrid.demos.loading`.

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

:func:`make_demonstrations` builds a set from arrays (resampled on each demonstration's own time,
time stamps not shifted); :func:`resample` and :func:`resample_quats` are the resamplers.

Examples:
    Arrays in memory:

    >>> from jaxhybrid.demos.demonstrations import make_demonstrations
    >>> t = [np.linspace(0, 1, 5), np.linspace(0, 2, 7)]
    >>> demos = make_demonstrations(t, [np.zeros((5, 3)), np.zeros((7, 3))],
    ...                             [np.zeros((5, 2)), np.zeros((7, 2))], num_steps=10)
    >>> demos.cartesian.shape, demos.joints.shape, demos.durations
    ((2, 10, 3), (2, 10, 2), array([1., 2.]))
"""

from __future__ import annotations

import dataclasses
import logging
from collections.abc import Mapping
from typing import NamedTuple

import numpy as np

from jaxhybrid._validate import as_finite_array, check_samples, in_range, scalar
from jaxhybrid.errors import InvalidInputError
from jaxhybrid.primitives.quaternion import check_order, check_quaternion

_log = logging.getLogger("jaxhybrid.demos")

__all__ = ["Demonstrations", "continuous_signs", "resample_quats", "make_demonstrations", "resample", "find_duplicate_demos", "NORMALISE_ABOVE", "WARN_ABOVE"]

NORMALISE_ABOVE = 1.01
"""``time_normalisation="auto"`` turns normalisation on when max/min recorded duration exceeds this."""
WARN_ABOVE = 1.2
"""With normalisation off, a warning is emitted when max/min recorded duration exceeds this."""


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

    The float64 NumPy twin of :func:`jaxhybrid.primitives.quaternion.make_continuous` (same rule: each sample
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
        where = f"demo {i} ({names[i]!r})"
        t = _check_time(f"times[{i}]", _demo_array(f"times[{i}]", where, "time", t_list[i], 1))
        c = _demo_array(f"cartesian[{i}]", where, "cartesian", c_list[i], 2)
        q = _demo_array(f"joints[{i}]", where, "joints", q_list[i], 2)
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


def _check_values(field: str, raw, what: str, arr: np.ndarray, ndim: int) -> np.ndarray:
    where = f"{raw.file} demo {raw.name!r}"
    if arr.ndim == 1 and ndim == 2:
        arr = arr[:, None]
    if arr.ndim != ndim:
        raise InvalidInputError(field, f"{where}: {what} must have {ndim} dimension(s) (samples{', columns' if ndim == 2 else ''}), got shape {arr.shape}")
    return check_samples(field, arr, where=where, what=what)


def _demo_array(field: str, where: str, what: str, value, ndim: int) -> np.ndarray:
    """One demonstration's (L,) or (L, C) array from memory: numeric, ``ndim`` dimensions, finite and within
    float32 (the checks of :func:`_check_values`, named by the field, demo, row and column)."""
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InvalidInputError(field, f"{where}: {what} cannot be read as a numeric array ({exc})") from None
    if arr.ndim != ndim:
        raise InvalidInputError(field, f"{where}: {what} must have {ndim} dimension(s) (samples{', columns' if ndim == 2 else ''}), "
                                       f"got shape {arr.shape}")
    return check_samples(field, arr, where=where, what=what)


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
