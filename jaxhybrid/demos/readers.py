"""Demonstration files: path resolution, key specifications, raw readers and atomic writers.

This module is the file side of :mod:`jaxhybrid.demos.demonstrations`; users normally call
:func:`jaxhybrid.demos.loading.load_demos` with a :class:`jaxhybrid.demos.loading.DemoSource` and never touch the
readers here. Everything is eager host-side NumPy (float64).

Key specifications
------------------
A *key* names where one field (``time``, ``joints``, ``cartesian``, ``quats``, or a flag of
``flag_keys``) is stored:

* HDF5 and npz: a dataset / array name, relative to the demo's group (HDF5 paths such as
  ``"obs/joint_pos"`` are allowed), optionally followed by a column selection in brackets that
  applies to the LAST axis: ``"states[0]"`` (one column, giving a 1-D field),
  ``"states[1:8]"`` (a slice, Python semantics), ``"states[0,2,5]"`` (a list). A leading ``":,"``
  is accepted and ignored (``"states[:, 1:8]"``).
* CSV: a column name, a glob pattern over the column names (``"right_j*"``, matches in file
  order), a comma-separated list of names (``"x,y,z"``), a tuple/list of those, or a bare
  selection by column position (``"[1:8]"``).

Plain HDF5 layout (:func:`save_hdf5`)
-------------------------------------
One group per demonstration, directly under the root (or under ``group``), named after the
demonstration, holding the datasets

* ``t`` (N,) time stamps in seconds,
* ``q`` (N, D) joint positions,
* ``x`` (N, C) Cartesian positions (optional: without it, ask for ``cartesian="fk"``),

and the optional attribute ``duration`` (the recorded duration in s, before time normalisation).
The file may carry the attribute ``joint_names`` (D strings); the loader then knows the joint
columns by name. Any other layout is read with a key mapping (e.g. robosuite's
``data/demo_N/states`` = [time, qpos, qvel]: ``group="data"``,
``keys={"time": "states[0]", "joints": "states[1:8]"}``).
"""

from __future__ import annotations

import fnmatch
import glob as _glob
import re
import zipfile
import zlib
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from jaxhybrid._files import atomic_write, natural_key, resolve_path  # noqa: F401 (re-exported)
from jaxhybrid.errors import InvalidInputError

HDF5_SUFFIXES = (".h5", ".hdf5", ".hdf", ".he5")
_SELECTION = re.compile(r"^(?P<name>[^\[\]]*)(?:\[(?P<sel>[^\[\]]*)\])?$")
_JOINT_COLUMN = re.compile(r"^q(\d+)$")


# ---------------------------------------------------------------------------------------------
# names and paths


def expand_paths(path, suffixes: tuple[str, ...] | None = None) -> list[Path]:
    """Files named by ``path``: a file, a directory (its files with ``suffixes``) or a glob.

    Raises:
        InvalidInputError: (field ``path``) when nothing matches.
    """
    if path is None or str(path) == "":
        raise InvalidInputError("path", "no demonstration file given")
    p = resolve_path(path)
    text = str(p)
    if p.is_file():
        return [p]
    if p.is_dir():
        files = [f for f in p.iterdir() if f.is_file() and (suffixes is None or f.suffix.lower() in suffixes)]
        if not files:
            want = f" with suffix {', '.join(suffixes)}" if suffixes else ""
            raise InvalidInputError("path", f"{text}: directory holds no files{want}")
        return sorted(files, key=lambda f: natural_key(f.name))
    if any(ch in text for ch in "*?["):
        files = [Path(f) for f in _glob.glob(text) if Path(f).is_file()]
        if not files:
            raise InvalidInputError("path", f"{text}: the pattern matches no file")
        return sorted(files, key=lambda f: natural_key(f.name))
    raise InvalidInputError("path", f"{text}: no such file or directory")


def detect_format(path: Path) -> str:
    """``"npz"``, ``"csv"`` or ``"hdf5"`` from the file suffix."""
    suffix = path.suffix.lower()
    if suffix == ".npz":
        return "npz"
    if suffix in (".csv", ".txt"):
        return "csv"
    if suffix in HDF5_SUFFIXES:
        return "hdf5"
    raise InvalidInputError("format", f"{path}: cannot tell the format from the suffix {suffix!r}; set format to npz, csv or hdf5")


# ---------------------------------------------------------------------------------------------
# key specifications


@dataclass(frozen=True)
class KeySpec:
    """A parsed key: an array name plus an optional selection on the last axis."""

    name: str
    index: object = None  # None, int, slice or list[int]
    text: str = ""

    @property
    def squeezes(self) -> bool:
        return isinstance(self.index, int)


def _parse_int(field_name: str, text: str, tok: str) -> int:
    try:
        return int(tok)
    except ValueError:
        raise InvalidInputError(field_name, f"bad column selection {text!r} (expected integers)") from None


def parse_key(field_name: str, spec) -> KeySpec:
    """Parse ``"name"``, ``"name[i]"``, ``"name[a:b]"``, ``"name[a:b:c]"`` or ``"name[i,j]"``.

    Examples:
        >>> parse_key("keys.joints", "states[1:8]").index
        slice(1, 8, None)
        >>> parse_key("keys.time", "states[0]").index
        0
    """
    text = str(spec).strip()
    m = _SELECTION.match(text)
    if m is None:
        raise InvalidInputError(field_name, f"cannot parse key {text!r} (expected NAME or NAME[selection])")
    name, sel = m.group("name").strip(), m.group("sel")
    if sel is None:
        return KeySpec(name, None, text)
    sel = sel.strip()
    if "," in sel and sel.split(",", 1)[0].strip() == ":":
        sel = sel.split(",", 1)[1].strip()
    if ":" in sel:
        parts = [p.strip() for p in sel.split(":")]
        if len(parts) > 3:
            raise InvalidInputError(field_name, f"bad slice in key {text!r}")
        vals = [None if p == "" else _parse_int(field_name, text, p) for p in parts]
        return KeySpec(name, slice(*vals), text)
    if "," in sel:
        return KeySpec(name, [_parse_int(field_name, text, p.strip()) for p in sel.split(",") if p.strip()], text)
    if sel == "":
        raise InvalidInputError(field_name, f"empty selection in key {text!r}")
    return KeySpec(name, _parse_int(field_name, text, sel), text)


def apply_selection(field_name: str, where: str, key: KeySpec, arr: np.ndarray) -> np.ndarray:
    """Select columns (last axis) of ``arr`` as the key asks; errors name ``where`` and the key."""
    if key.index is None:
        return arr
    if arr.ndim < 2:
        raise InvalidInputError(field_name, f"{where}: key {key.text!r} selects columns but {key.name!r} has shape {arr.shape}")
    ncol = arr.shape[-1]
    idx = key.index
    if isinstance(idx, int):
        if not -ncol <= idx < ncol:
            raise InvalidInputError(field_name, f"{where}: key {key.text!r}: column {idx} out of range, {key.name!r} has {ncol} columns")
        return arr[..., idx]
    if isinstance(idx, slice):
        cols = list(range(ncol))[idx]
    else:
        cols = list(idx)
        bad = [c for c in cols if not -ncol <= c < ncol]
        if bad:
            raise InvalidInputError(field_name, f"{where}: key {key.text!r}: columns {bad} out of range, {key.name!r} has {ncol} columns")
    if not cols:
        raise InvalidInputError(field_name, f"{where}: key {key.text!r} selects no column of {key.name!r} ({ncol} columns)")
    return arr[..., cols]


# ---------------------------------------------------------------------------------------------
# raw demonstrations


@dataclass
class RawDemo:
    """One demonstration as read from a file, before validation and resampling."""

    name: str
    file: str
    time: np.ndarray | None
    joints: np.ndarray
    cartesian: np.ndarray | None
    joint_labels: tuple = ()  # one label per joint column (names, or empty when unknown)
    duration: float | None = None  # recorded duration stored in the file (attribute), if any
    extra: dict = field(default_factory=dict)
    quats: np.ndarray | None = None  # (L, 4) in the FILE's component order (load_demos converts to wxyz)
    flags: dict = field(default_factory=dict)  # name -> (L,) or (L, 1) bool / float


def _as_float(field_name: str, where: str, value) -> np.ndarray:
    try:
        return np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InvalidInputError(field_name, f"{where}: cannot be read as numbers ({exc})") from None


def key_or_none(keys: dict, name: str, default):
    """The key asked for ``name``: ``default`` when not in ``keys``; ``None`` when set to None/''."""
    if name not in keys:
        return default
    spec = keys[name]
    if spec is None or (isinstance(spec, str) and spec.strip() == ""):
        return None
    return spec


def _decode(value) -> str:
    return value.decode() if isinstance(value, bytes) else str(value)


def quat_spec(keys: dict):
    """The parsed ``keys.quats`` key, or None (orientations are read only when asked for)."""
    spec = key_or_none(keys, "quats", None)
    return parse_key("keys.quats", spec) if spec is not None else None


def flag_specs(flag_keys: dict | None) -> dict:
    """Parsed flag keys, name -> :class:`KeySpec` (field ``flag_keys.<name>``)."""
    return {str(n): parse_key(f"flag_keys.{n}", k) for n, k in (flag_keys or {}).items()}


def _as_flag(arr: np.ndarray, raw_dtype) -> np.ndarray:
    """A flag keeps a boolean file dtype; anything else stays float64."""
    return arr.astype(bool) if np.dtype(raw_dtype) == np.bool_ else arr


# HDF5 ------------------------------------------------------------------------------------------


def _h5py():
    try:
        import h5py
    except ImportError:  # pragma: no cover - h5py is a run-time dependency
        raise InvalidInputError("format", "reading HDF5 needs the h5py package (pip install h5py)") from None
    return h5py


@contextmanager
def _open_hdf5(path: Path):
    h5py = _h5py()
    try:
        f = h5py.File(path, "r")
    except Exception as exc:  # OSError for damaged or non-HDF5 files
        raise InvalidInputError("path", f"{path}: cannot be read as HDF5 (damaged or not an HDF5 file: {exc})") from None
    try:
        yield f
    finally:
        f.close()


def _is_dataset(obj) -> bool:
    return obj is not None and hasattr(obj, "shape")


def _h5_listing(group) -> str:
    items = []
    for k in group.keys():
        try:
            obj = group.get(k)
        except Exception:  # a damaged link
            obj = None
        kind = f"dataset {tuple(obj.shape)}" if _is_dataset(obj) else "group"
        items.append(f"{k} ({kind})")
    return ", ".join(items) or "(nothing)"


def _h5_read(field_name: str, path: Path, demo_name: str, group, key: KeySpec, optional: bool = False):
    where = f"{path} demo {demo_name!r}"
    try:
        obj = group.get(key.name) if key.name else None
    except Exception as exc:
        raise InvalidInputError(field_name, f"{where}: key {key.name!r} cannot be read (damaged file? {exc})") from None
    if not _is_dataset(obj):
        if optional:
            return None, None
        kind = "a group, not a dataset" if obj is not None else "missing"
        hint = ""
        if len(group) and all(not _is_dataset(group.get(k)) for k in group.keys()):
            hint = f" (only groups: is {demo_name!r} a group of demos? then set group)"
        raise InvalidInputError(field_name, f"{where}: key {key.name!r} is {kind}; the demo has: {_h5_listing(group)}{hint}")
    try:
        raw = obj[()]
    except Exception as exc:
        raise InvalidInputError(field_name, f"{where}: dataset {key.name!r} cannot be read (damaged file? {exc})") from None
    arr = _as_float(field_name, f"{where} dataset {key.name!r}", raw)
    return apply_selection(field_name, where, key, arr), obj


def read_hdf5(path: Path, group: str, keys: dict, want_cartesian: bool, need_time: bool,
              flag_keys: dict | None = None) -> list[RawDemo]:
    """Read every demo group of ``path`` under ``group`` with the key mapping ``keys`` (and ``flag_keys``)."""
    with _open_hdf5(path) as f:
        try:
            return _read_hdf5_open(f, path, group, keys, want_cartesian, need_time, flag_keys)
        except InvalidInputError:
            raise
        except Exception as exc:  # h5py errors on damaged metadata
            raise InvalidInputError("path", f"{path}: cannot be read as HDF5 (damaged file? {exc})") from None


def _read_hdf5_open(f, path: Path, group: str, keys: dict, want_cartesian: bool, need_time: bool,
                    flag_keys: dict | None = None) -> list[RawDemo]:
    root = f
    if group:
        obj = f.get(group)
        if obj is None or _is_dataset(obj):
            raise InvalidInputError("group", f"{path}: no group {group!r}; the file has: {_h5_listing(f)}")
        root = obj
    file_joint_names = tuple(_decode(n) for n in f.attrs.get("joint_names", ()))
    tkey = key_or_none(keys, "time", "t")
    qkey = key_or_none(keys, "joints", "q")
    xkey = key_or_none(keys, "cartesian", "x")
    if qkey is None:
        raise InvalidInputError("keys.joints", f"{path}: a joints key is required")
    tspec = parse_key("keys.time", tkey) if tkey is not None else None
    qspec = parse_key("keys.joints", qkey)
    xspec = None
    if want_cartesian:
        if xkey is None:
            raise InvalidInputError("keys.cartesian", f"{path}: cartesian='file' needs a cartesian key (or use cartesian='fk')")
        xspec = parse_key("keys.cartesian", xkey)
    rspec, fspecs = quat_spec(keys), flag_specs(flag_keys)
    names = [k for k in root.keys() if not _is_dataset(root.get(k))]
    if not names:
        raise InvalidInputError("group", f"{path}: group {group or '/'!r} holds no demo groups; it has: {_h5_listing(root)}")
    demos = []
    for name in names:
        g = root[name]
        t = None
        if tspec is not None:
            t, _ = _h5_read("keys.time", path, name, g, tspec, optional=not need_time and "time" not in keys)
        q, qobj = _h5_read("keys.joints", path, name, g, qspec)
        x = None
        if xspec is not None:
            x, _ = _h5_read("keys.cartesian", path, name, g, xspec)
        labels = ()
        ds_names = tuple(_decode(n) for n in qobj.attrs.get("joint_names", ())) or file_joint_names
        if ds_names and len(qobj.shape) == 2 and len(ds_names) == qobj.shape[-1]:
            sel = apply_selection("keys.joints", name, qspec, np.arange(len(ds_names))[None])[0]
            labels = tuple(ds_names[int(j)] for j in np.atleast_1d(sel))
        dur = g.attrs.get("duration")
        raw = RawDemo(name, str(path), t, q, x, labels, float(dur) if dur is not None else None)
        if rspec is not None:
            raw.quats, _ = _h5_read("keys.quats", path, name, g, rspec)
        for fname, spec in fspecs.items():
            arr, obj = _h5_read(f"flag_keys.{fname}", path, name, g, spec)
            raw.flags[fname] = _as_flag(arr, obj.dtype)
        demos.append(raw)
    return demos


def save_hdf5(demos, path, group: str = "", joint_names=None, names=None) -> Path:
    """Write demonstrations in the plain HDF5 layout (module docstring), atomically.

    Args:
        demos: a :class:`jaxhybrid.demos.demonstrations.Demonstrations`; its fields may also be lists of
            per-demo arrays of different lengths (raw recordings); ``cartesian`` may be None.
        path: output file (``.h5`` / ``.hdf5``).
        group: parent group of the demo groups (default: the root).
        joint_names: optional D joint names, stored as the file attribute ``joint_names``.
        names: demo names (default: ``demos.names``, else ``demo_000, demo_001, ...``).

    Returns:
        The path written.
    """
    h5py = _h5py()
    path = Path(path)
    m = len(demos.time)
    names = [str(n) for n in (names if names is not None else (demos.names or [f"demo_{i:03d}" for i in range(m)]))]
    if len(names) != m or len(set(names)) != m or any(("/" in n or not n) for n in names):
        raise InvalidInputError("names", f"need {m} distinct non-empty names without '/', got {names}")
    d = int(np.shape(demos.joints[0])[-1])
    if joint_names is not None and len(joint_names) != d:
        raise InvalidInputError("joint_names", f"has {len(joint_names)} names for {d} joint columns")
    durations = getattr(demos, "durations", None)
    with atomic_write(path) as tmp:
        with h5py.File(tmp, "w") as f:
            f.attrs["layout"] = "jaxhybrid plain demonstrations v1: <group>/<demo>/{t,q,x}"
            if joint_names is not None:
                f.attrs["joint_names"] = np.array([str(n) for n in joint_names], dtype=h5py.string_dtype())
            parent = f.require_group(group) if group else f
            for i, name in enumerate(names):
                g = parent.create_group(name)
                g.create_dataset("t", data=np.asarray(demos.time[i], dtype=np.float64))
                g.create_dataset("q", data=np.asarray(demos.joints[i], dtype=np.float64))
                if demos.cartesian is not None:
                    g.create_dataset("x", data=np.asarray(demos.cartesian[i], dtype=np.float64))
                if durations is not None:
                    g.attrs["duration"] = float(np.asarray(durations)[i])
    return path


# CSV -------------------------------------------------------------------------------------------


def read_csv_table(field_name: str, path: Path) -> tuple[list[str], np.ndarray]:
    """Header names and the (L, K) float64 rows of one CSV file."""
    import csv

    try:
        with open(path, newline="", encoding="utf-8-sig") as fh:
            header = [h.strip() for h in next(csv.reader(fh))]
    except StopIteration:
        raise InvalidInputError(field_name, f"{path}: the file is empty (no header row)") from None
    except IsADirectoryError:
        raise InvalidInputError(field_name, f"{path}: is a directory, not a CSV file") from None
    except UnicodeDecodeError as exc:
        raise InvalidInputError(field_name, f"{path}: is not a UTF-8 text (CSV) file (byte {exc.object[exc.start]:#04x} "
                                            f"at offset {exc.start}: binary data, or a file renamed .csv?)") from None
    except (OSError, csv.Error) as exc:
        raise InvalidInputError(field_name, f"{path}: cannot read a header row ({type(exc).__name__}: {exc})") from None
    if any("\x00" in h for h in header):
        raise InvalidInputError(field_name, f"{path}: is not a text (CSV) file (NUL bytes in the first row)")
    if not header or any(h == "" for h in header):
        raise InvalidInputError(field_name, f"{path}: empty column name in header {header}")
    try:
        rows = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2, encoding="utf-8")
    except (ValueError, UnicodeDecodeError) as exc:
        raise InvalidInputError(field_name, f"{path}: {_csv_row_problem(path, len(header)) or exc}") from None
    if rows.shape[0] == 0:
        raise InvalidInputError(field_name, f"{path}: no data rows")
    if rows.shape[1] != len(header):
        raise InvalidInputError(field_name, f"{path}: {rows.shape[1]} values per row but {len(header)} header names")
    return header, rows


def _csv_row_problem(path: Path, width: int) -> str | None:
    """The first data row of ``path`` that is not ``width`` numbers, in words (file line numbers), or None."""
    import csv

    try:
        with open(path, newline="", encoding="utf-8-sig") as fh:
            for line, row in enumerate(csv.reader(fh), start=1):
                if line == 1 or not row or all(not c.strip() for c in row):
                    continue
                if len(row) != width:
                    return (f"line {line} has {len(row)} value(s) but the header names {width} columns (a truncated "
                            "or hand-edited file?)")
                for col, cell in enumerate(row):
                    try:
                        float(cell)
                    except ValueError:
                        return f"line {line}, column {col + 1}: {cell.strip()!r} is not a number"
    except (OSError, UnicodeDecodeError, csv.Error) as exc:
        return f"cannot be read as UTF-8 text ({type(exc).__name__}: {exc})"
    return None


def split_top_level(text: str) -> list[str]:
    """Split ``text`` on the commas that are not inside brackets (``"[1],[3:5],x"`` -> 3 parts)."""
    parts, depth, cur = [], 0, ""
    for ch in text:
        depth += (ch == "[") - (ch == "]")
        if ch == "," and depth == 0:
            parts.append(cur.strip())
            cur = ""
        else:
            cur += ch
    parts.append(cur.strip())
    return [p for p in parts if p]


def csv_columns(field_name: str, path: Path, header: list[str], spec) -> list[int]:
    """Column indices named by a CSV key spec (see the module docstring)."""
    specs = list(spec) if isinstance(spec, (list, tuple)) else [spec]
    cols: list[int] = []
    for one in specs:
        if isinstance(one, (int, np.integer)) and not isinstance(one, bool):
            one = f"[{int(one)}]"
        text = str(one).strip()
        if text.startswith("[") and len(split_top_level(text)) == 1:
            key = parse_key(field_name, text)
            idx = apply_selection(field_name, str(path), KeySpec("columns", key.index, text), np.arange(len(header))[None])[0]
            cols.extend(int(i) for i in np.atleast_1d(idx))
            continue
        for part in split_top_level(text):
            if part.startswith("["):
                cols.extend(csv_columns(field_name, path, header, part))
                continue
            if part in header:
                found = [header.index(part)]
            elif any(ch in part for ch in "*?["):
                found = [j for j, h in enumerate(header) if fnmatch.fnmatchcase(h, part)]
            else:
                found = []
            if not found:
                raise InvalidInputError(field_name, f"{path}: no column {part!r}; the columns are: {', '.join(header)}")
            cols.extend(found)
    return cols


def read_csv(paths: list[Path], keys: dict, want_cartesian: bool, need_time: bool, joint_columns: dict,
             flag_keys: dict | None = None) -> list[RawDemo]:
    """Read one demonstration per CSV file (defaults in :func:`jaxhybrid.demos.loading.load_csv`).

    ``keys["quats"]`` names the orientation columns and ``flag_keys`` one column per flag; those
    columns are left out of the default Cartesian columns. CSV flags are floats.
    """
    demos = []
    for path in paths:
        header, rows = read_csv_table("path", path)
        tkey = key_or_none(keys, "time", "t")
        t, t_col = None, None
        if tkey is not None and ("time" in keys or tkey in header or need_time):
            cols = csv_columns("keys.time", path, header, tkey)
            if len(cols) != 1:
                raise InvalidInputError("keys.time", f"{path}: key {tkey!r} selects {len(cols)} columns, need 1")
            t_col = cols[0]
            t = rows[:, t_col]
        qkey = key_or_none(keys, "joints", None)
        if qkey is None and joint_columns:
            specs = []
            for k in joint_columns:
                is_pos = (isinstance(k, (int, np.integer)) and not isinstance(k, bool)) or (str(k).isdigit() and str(k) not in header)
                specs.append(f"[{int(k)}]" if is_pos else str(k))
            q_cols = csv_columns("joint_columns", path, header, specs)
            labels = tuple(str(k) for k in joint_columns)
        elif qkey is None:
            numbered = [(int(mt.group(1)), j) for j, h in enumerate(header) if (mt := _JOINT_COLUMN.match(h))]
            q_cols = [j for _, j in sorted(numbered)]
            if not q_cols:
                raise InvalidInputError("keys.joints", f"{path}: no joint columns q0, q1, ... (set keys.joints); the columns are: {', '.join(header)}")
            labels = tuple(header[j] for j in q_cols)
        else:
            q_cols = csv_columns("keys.joints", path, header, qkey)
            labels = tuple(header[j] for j in q_cols)
        qspec = key_or_none(keys, "quats", None)
        r_cols = csv_columns("keys.quats", path, header, qspec) if qspec is not None else []
        f_cols = {}
        for fname, fkey in (flag_keys or {}).items():
            cols = csv_columns(f"flag_keys.{fname}", path, header, fkey)
            if len(cols) != 1:
                raise InvalidInputError(f"flag_keys.{fname}", f"{path}: key {fkey!r} selects {len(cols)} columns, need 1")
            f_cols[str(fname)] = cols[0]
        x = None
        if want_cartesian:
            if "cartesian" not in keys:
                used = set(q_cols) | ({t_col} if t_col is not None else set()) | set(r_cols) | set(f_cols.values())
                x_cols = [j for j in range(len(header)) if j not in used]
                if not x_cols:
                    raise InvalidInputError("keys.cartesian", f"{path}: no Cartesian columns left (set keys.cartesian or cartesian='fk'); the columns are: {', '.join(header)}")
            else:
                xkey = key_or_none(keys, "cartesian", None)
                if xkey is None:
                    raise InvalidInputError("keys.cartesian", f"{path}: cartesian='file' needs a cartesian key (or use cartesian='fk')")
                x_cols = csv_columns("keys.cartesian", path, header, xkey)
            x = rows[:, x_cols]
        raw = RawDemo(path.stem, str(path), t, rows[:, q_cols], x, labels)
        raw.quats = rows[:, r_cols] if r_cols else None
        raw.flags = {fname: rows[:, col] for fname, col in f_cols.items()}
        demos.append(raw)
    return demos


# npz archives (demos, and the policy and checkpoint files of jaxhybrid.app) ----------------------

_ZIP_MAGIC = (b"PK\x03\x04", b"PK\x05\x06")  # a zip archive (an npz), or an empty one
_NPY_MAGIC = b"\x93NUMPY"


def _sniff_npz(field_name: str, path: Path, what: str) -> None:
    """Refuse, in words, a file that cannot be ``what`` (an npz archive): missing, a folder, empty, a
    single ``.npy`` array, or no zip signature (text, HDF5, random bytes) -- before NumPy would try it as a pickle."""
    if path.is_dir():
        raise InvalidInputError(field_name, f"{path}: is a directory, not {what}")
    try:
        with open(path, "rb") as fh:
            head = fh.read(8)
    except FileNotFoundError:
        raise InvalidInputError(field_name, f"{path}: no such file") from None
    except OSError as exc:
        raise InvalidInputError(field_name, f"{path}: cannot be opened ({exc.strerror or exc})") from None
    if not head:
        raise InvalidInputError(field_name, f"{path}: the file is empty (0 bytes), not {what}")
    if head.startswith(_NPY_MAGIC):
        raise InvalidInputError(field_name, f"{path}: holds a single array (.npy format), not {what}")
    if not head.startswith(_ZIP_MAGIC):
        kind = "an HDF5 file" if head.startswith(b"\x89HDF") else \
            "text" if all(32 <= b < 127 or b in (9, 10, 13) for b in head) else "unknown binary data"
        raise InvalidInputError(field_name, f"{path}: is not {what} (an npz file is a zip archive; this one starts "
                                            f"with {head!r}: {kind})")


def npz_member_problem(path: Path, name: str, exc: Exception) -> str:
    """Why array ``name`` of the npz archive ``path`` could not be read, in words (for a message)."""
    text = str(exc)
    if isinstance(exc, ValueError) and "allow_pickle" in text:
        return (f"{path}: array {name!r} holds Python objects (a pickle), which are never loaded from a file; "
                "store numeric arrays")
    if isinstance(exc, (zipfile.BadZipFile, zlib.error, EOFError)) or "CRC" in text:
        return f"{path}: array {name!r} is damaged ({text}): the file is truncated or corrupted"
    return f"{path}: array {name!r} cannot be read ({type(exc).__name__}: {text})"


@contextmanager
def open_npz(path, what: str = "an npz archive", field_name: str = "path"):
    """The open ``np.load(path, allow_pickle=False)`` archive; every way the file can be wrong (missing,
    empty, a folder, truncated, not a zip, a single array) raises :class:`InvalidInputError` naming the file."""
    path = Path(path)
    _sniff_npz(field_name, path, what)
    fh = open(path, "rb")  # our own handle: closed even when NumPy fails half-way (damaged zip)
    try:
        try:
            data = np.load(fh, allow_pickle=False)
        except (zipfile.BadZipFile, zlib.error, EOFError, OSError, ValueError) as exc:
            raise InvalidInputError(field_name, f"{path}: cannot be read as {what}: the zip archive is damaged "
                                                f"({type(exc).__name__}: {exc}); the file is truncated or corrupted") from None
        with data:
            yield data
    finally:
        fh.close()


def npz_arrays(path, what: str = "an npz archive", field_name: str = "path") -> dict:
    """Every array of the npz archive ``path`` (``allow_pickle=False``); a damaged or pickled member is
    refused naming the file and the array."""
    path = Path(path)
    out = {}
    with open_npz(path, what, field_name) as data:
        for name in data.files:
            try:
                out[name] = data[name]
            except Exception as exc:  # BadZipFile (CRC), zlib.error, ValueError (pickled object array), EOFError
                raise InvalidInputError(field_name, npz_member_problem(path, name, exc)) from None
    return out


# npz -------------------------------------------------------------------------------------------


def read_npz(path: Path, keys: dict, want_cartesian: bool, need_time: bool,
             flag_keys: dict | None = None) -> list[RawDemo]:
    """Read an npz file: stacked arrays (M, N, ...) or per-demo arrays ``<key>_<i>``."""
    with open_npz(path) as data:
        return _read_npz_open(data, path, keys, want_cartesian, need_time, flag_keys)


def _read_npz_open(data, path: Path, keys: dict, want_cartesian: bool, need_time: bool,
                   flag_keys: dict | None = None) -> list[RawDemo]:
    files = set(data.files)

    def get(field_name: str, name: str) -> np.ndarray:
        try:
            return data[name]
        except Exception as exc:
            raise InvalidInputError(field_name, npz_member_problem(path, name, exc)) from None

    specs = {}
    for fname in ("time", "joints", "cartesian"):
        spec = key_or_none(keys, fname, fname)
        specs[fname] = parse_key(f"keys.{fname}", spec) if spec is not None else None
    if specs["joints"] is None:
        raise InvalidInputError("keys.joints", f"{path}: a joints key is required")
    if not want_cartesian:
        specs["cartesian"] = None
    elif specs["cartesian"] is None:
        raise InvalidInputError("keys.cartesian", f"{path}: cartesian='file' needs a cartesian key (or use cartesian='fk')")
    specs["quats"] = quat_spec(keys)
    fspecs = flag_specs(flag_keys)
    listing = ", ".join(sorted(files))
    qname = specs["joints"].name
    time_optional = not need_time and "time" not in keys
    if qname in files:  # stacked (M, N, ...)
        q_all = _as_float("keys.joints", f"{path} array {qname!r}", get("keys.joints", qname))
        if q_all.ndim != 3:
            raise InvalidInputError("keys.joints", f"{path}: stacked array {qname!r} must be (M, N, D), got {q_all.shape}")
        m = q_all.shape[0]
        out = {"joints": apply_selection("keys.joints", str(path), specs["joints"], q_all)}
        fields = [(f"keys.{f}", f, specs[f]) for f in ("time", "cartesian", "quats")]
        fields += [(f"flag_keys.{f}", "flag:" + f, spec) for f, spec in fspecs.items()]
        for field_name, fname, spec in fields:
            out[fname] = None
            if spec is None:
                continue
            if spec.name not in files:
                if fname == "time" and time_optional:
                    continue
                raise InvalidInputError(field_name, f"{path}: no array {spec.name!r}; the file has: {listing}")
            raw_arr = get(field_name, spec.name)
            arr = _as_float(field_name, f"{path} array {spec.name!r}", raw_arr)
            if arr.ndim < 2 or arr.shape[0] != m:
                raise InvalidInputError(field_name, f"{path}: array {spec.name!r} has shape {arr.shape}, expected {m} demos first like {qname!r}")
            out[fname] = _as_flag(apply_selection(field_name, str(path), spec, arr), raw_arr.dtype)
        names = [str(n) for n in get("names", "names")] if "names" in files else [f"demo_{i:03d}" for i in range(m)]
        durs = np.asarray(get("durations", "durations"), dtype=float) if "durations" in files else None
        if len(names) != m or (durs is not None and durs.shape != (m,)):
            raise InvalidInputError("names", f"{path}: 'names'/'durations' do not have one entry per demo ({m})")
        demos = [
            RawDemo(names[i], str(path), None if out["time"] is None else out["time"][i], out["joints"][i],
                    None if out["cartesian"] is None else out["cartesian"][i], (),
                    None if durs is None else float(durs[i]),
                    quats=None if out["quats"] is None else out["quats"][i],
                    flags={f: out["flag:" + f][i] for f in fspecs})
            for i in range(m)
        ]
        return demos
    m = 0
    while f"{qname}_{m}" in files:
        m += 1
    if m == 0:
        raise InvalidInputError("keys.joints", f"{path}: no array {qname!r} (stacked) nor {qname}_0, {qname}_1, ... (per demo); the file has: {listing}")
    demos = []
    for i in range(m):
        q = apply_selection("keys.joints", str(path), specs["joints"],
                            _as_float("keys.joints", str(path), get("keys.joints", f"{qname}_{i}")))
        vals = {}
        fields = [(f"keys.{f}", f, specs[f]) for f in ("time", "cartesian", "quats")]
        fields += [(f"flag_keys.{f}", "flag:" + f, spec) for f, spec in fspecs.items()]
        for field_name, fname, spec in fields:
            vals[fname] = None
            if spec is None:
                continue
            name = f"{spec.name}_{i}"
            if name not in files:
                if fname == "time" and time_optional:
                    continue
                raise InvalidInputError(field_name, f"{path}: no array {name!r}; the file has: {listing}")
            raw_arr = get(field_name, name)
            vals[fname] = _as_flag(apply_selection(field_name, str(path), spec, _as_float(field_name, str(path), raw_arr)),
                                   raw_arr.dtype)
        demos.append(RawDemo(f"demo_{i:03d}", str(path), vals["time"], q, vals["cartesian"], quats=vals["quats"],
                             flags={f: vals["flag:" + f] for f in fspecs}))
    return demos
