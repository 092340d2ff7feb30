"""Demonstrations in task (Cartesian) and joint space: validation, resampling and file formats.

All functions here are eager, host-side data preparation (NumPy, float64); the resulting arrays
are handed to the jitted core.

Resampling: every demonstration is linearly interpolated onto ``num_steps`` points equally spaced
in its own normalised time :math:`u = (t - t_0)/(t_{end} - t_0) \\in [0, 1]`; the returned time
stamps are :math:`t_0 + u (t_{end} - t_0)` (seconds).

File formats:

* **npz** (:func:`save_npz` / :func:`load_npz`): keys ``time`` (M, N), ``cartesian`` (M, N, C) and
  ``joints`` (M, N, D). Demonstrations of different lengths may instead be stored as per-demo keys
  ``time_0, cartesian_0, joints_0, time_1, ...`` (then ``num_steps`` is needed when loading).
* **CSV** (:func:`save_csv` / :func:`load_csv`): one file per demonstration, comma-separated, one
  header row then one row per sample. The first column is the time ``t`` in seconds; columns named
  ``q0, q1, ...`` (``q`` + integer) are the joint values, ordered by that integer; every other
  column is a Cartesian coordinate, in file order (e.g. ``t,x,y,z,q0,...,q6``). All files must have
  the same columns. :func:`save_csv` writes ``t,c0..c{C-1},q0..q{D-1}``.

Examples:
    >>> import numpy as np
    >>> from jaxhybrid.demos import make_demonstrations
    >>> t = [np.linspace(0, 1, 5), np.linspace(0, 2, 7)]
    >>> demos = make_demonstrations(t, [np.zeros((5, 3)), np.zeros((7, 3))],
    ...                             [np.zeros((5, 2)), np.zeros((7, 2))], num_steps=10)
    >>> demos.cartesian.shape, demos.joints.shape
    ((2, 10, 3), (2, 10, 2))
"""

from __future__ import annotations

import csv
import re
from pathlib import Path
from typing import NamedTuple

import numpy as np

from jaxhybrid._validate import as_finite_array
from jaxhybrid.errors import InvalidInputError

_JOINT_COLUMN = re.compile(r"^q(\d+)$")


class Demonstrations(NamedTuple):
    """M time-aligned demonstrations recorded in both spaces (NumPy float64 arrays).

    Attributes:
        time: (M, N) time stamps, seconds.
        cartesian: (M, N, C) task-space positions.
        joints: (M, N, D) joint positions.
    """

    time: np.ndarray
    cartesian: np.ndarray
    joints: np.ndarray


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
    cols = v.reshape(t.size, -1)
    out = np.stack([np.interp(u_new, u, cols[:, j]) for j in range(cols.shape[1])], axis=-1)
    return t[0] + u_new * (t[-1] - t[0]), out.reshape((n,) + v.shape[1:])


def _as_list(field: str, seq) -> list:
    if isinstance(seq, np.ndarray) or hasattr(seq, "__array__"):
        arr = np.asarray(seq)
        return [arr[i] for i in range(arr.shape[0])] if arr.ndim >= 1 else []
    try:
        return list(seq)
    except TypeError:
        raise InvalidInputError(field, f"must be a sequence of per-demonstration arrays, got {type(seq).__name__}") from None


def make_demonstrations(times, cartesian, joints, num_steps: int | None = None) -> Demonstrations:
    """Validate demonstrations given in both spaces and resample them to a common length.

    Args:
        times: M time-stamp vectors (L_i,), as a list or an (M, L) array.
        cartesian: M arrays (L_i, C).
        joints: M arrays (L_i, D).
        num_steps: common length N; ``None`` keeps the recorded samples (all L_i must then be equal).

    Returns:
        The :class:`Demonstrations`.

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
    lengths = {t.size for t in ts}
    if num_steps is None:
        if len(lengths) > 1:
            raise InvalidInputError("num_steps", f"demonstrations have different lengths {sorted(lengths)}; give num_steps to resample")
        return Demonstrations(np.stack(ts), np.stack(cs), np.stack(qs))
    out_t, out_c, out_q = [], [], []
    for t, c, q in zip(ts, cs, qs):
        nt, nc = resample(t, c, num_steps)
        _, nq = resample(t, q, num_steps)
        out_t.append(nt), out_c.append(nc), out_q.append(nq)
    return Demonstrations(np.stack(out_t), np.stack(out_c), np.stack(out_q))


def save_npz(demos: Demonstrations, path) -> None:
    """Write demonstrations to ``path`` (keys ``time``, ``cartesian``, ``joints``)."""
    np.savez(path, time=np.asarray(demos.time), cartesian=np.asarray(demos.cartesian), joints=np.asarray(demos.joints))


def load_npz(path, num_steps: int | None = None) -> Demonstrations:
    """Read demonstrations written by :func:`save_npz` (or per-demo keys, see the module docstring).

    Raises:
        InvalidInputError: ``path`` unreadable or missing keys; bad content as in :func:`make_demonstrations`.
    """
    try:
        data = np.load(path, allow_pickle=False)
    except (OSError, ValueError) as exc:
        raise InvalidInputError("path", f"cannot read {path} as npz ({exc})") from None
    with data:
        keys = set(data.files)
        if {"time", "cartesian", "joints"} <= keys:
            return make_demonstrations(data["time"], data["cartesian"], data["joints"], num_steps)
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
    """Write one CSV per demonstration (``{prefix}_{i:03d}.csv``); returns the paths."""
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    c, d = demos.cartesian.shape[-1], demos.joints.shape[-1]
    header = ["t"] + [f"c{j}" for j in range(c)] + [f"q{j}" for j in range(d)]
    paths = []
    for i in range(demos.time.shape[0]):
        rows = np.concatenate([np.asarray(demos.time[i])[:, None], demos.cartesian[i], demos.joints[i]], axis=1)
        path = directory / f"{prefix}_{i:03d}.csv"
        np.savetxt(path, rows, delimiter=",", header=",".join(header), comments="", fmt="%.17g")
        paths.append(path)
    return paths


def _read_csv(field: str, path) -> tuple[list[str], np.ndarray]:
    try:
        with open(path, newline="") as fh:
            header = [h.strip() for h in next(csv.reader(fh))]
    except (OSError, StopIteration) as exc:
        raise InvalidInputError(field, f"cannot read a header row from {path} ({exc!r})") from None
    if not header or header[0] != "t":
        raise InvalidInputError(field, f"{path}: the first column must be 't', got header {header}")
    try:
        rows = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    except ValueError as exc:
        raise InvalidInputError(field, f"{path}: {exc}") from None
    if rows.shape[1] != len(header):
        raise InvalidInputError(field, f"{path}: {rows.shape[1]} values per row but {len(header)} header names")
    return header, rows


def load_csv(paths, num_steps: int | None = None) -> Demonstrations:
    """Read one CSV file per demonstration (format in the module docstring).

    Args:
        paths: list of file paths (in demonstration order).
        num_steps: common length N, needed if the files have different lengths.

    Raises:
        InvalidInputError: naming the offending field (``paths[i]`` for file problems).
    """
    paths = [paths] if isinstance(paths, (str, Path)) else list(paths)
    if not paths:
        raise InvalidInputError("paths", "no files given")
    times, carts, joints, header0 = [], [], [], None
    for i, path in enumerate(paths):
        header, rows = _read_csv(f"paths[{i}]", path)
        if header0 is None:
            header0 = header
        elif header != header0:
            raise InvalidInputError(f"paths[{i}]", f"{path}: columns {header} differ from those of paths[0] {header0}")
        joint_cols = sorted(
            ((int(mt.group(1)), j) for j, h in enumerate(header) if (mt := _JOINT_COLUMN.match(h))), key=lambda p: p[0]
        )
        if not joint_cols:
            raise InvalidInputError(f"paths[{i}]", f"{path}: no joint columns q0, q1, ... in header {header}")
        joint_idx = [j for _, j in joint_cols]
        cart_idx = [j for j in range(1, len(header)) if j not in joint_idx]
        times.append(rows[:, 0]), carts.append(rows[:, cart_idx]), joints.append(rows[:, joint_idx])
    return make_demonstrations(times, carts, joints, num_steps)
