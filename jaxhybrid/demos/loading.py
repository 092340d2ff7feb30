"""Reading and writing demonstration sets: :class:`DemoSource` + :func:`load_demos` (every format,
validated), the npz and CSV readers and writers.

Loading a demonstration set
---------------------------
:func:`load_demos` reads a set described by a :class:`DemoSource` (plain settings, the same ones
as the ``demos`` configuration group): npz, CSV (one file per demonstration) or HDF5 (one group
per demonstration), with a key mapping that says where the time stamps, joints and Cartesian
positions are stored (:mod:`jaxhybrid.demos.readers` documents the key syntax and the plain HDF5
layout written by :func:`save_hdf5`). The Cartesian demonstrations are either read from the file
or computed from the joints through the robot's forward kinematics (``cartesian="fk"``).

The npz/CSV readers and writers:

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
    >>> from jaxhybrid.demos.demonstrations import Demonstrations
    >>> from jaxhybrid.demos.loading import DemoSource, load_demos, save_hdf5
    >>> from jaxhybrid.kinematics.robot import planar_arm
    >>> robot = planar_arm(3)
    >>> q = [np.linspace([0.1, 0.4, 0.4], [0.6, 0.2, 0.9], n) for n in (40, 55)]
    >>> t = [np.linspace(0.0, 2.0, 40), np.linspace(0.0, 2.6, 55)]
    >>> folder = tempfile.mkdtemp()
    >>> _ = save_hdf5(Demonstrations(t, [np.zeros((len(a), 3)) for a in q], q), f"{folder}/demos.h5")
    >>> demos = load_demos(DemoSource(path=f"{folder}/demos.h5", cartesian="fk", num_steps=100), robot)
    >>> demos.names, demos.joints.shape, demos.time[:, -1].round(2), demos.durations.round(2)
    (('demo_000', 'demo_001'), (2, 100, 3), array([2.3, 2.3]), array([2. , 2.6]))
"""

from __future__ import annotations

import dataclasses
import logging
import os
import re
import warnings
from collections.abc import Mapping
from contextlib import ExitStack
from pathlib import Path
from typing import Any, Dict, Optional, Tuple

import numpy as np

from jaxhybrid.demos import readers as _readers
from jaxhybrid._validate import as_finite_array
from jaxhybrid._files import PACKAGE_PREFIX, atomic_write, natural_key, resolve_path
from jaxhybrid.demos.readers import save_hdf5
from jaxhybrid.errors import InvalidInputError
from jaxhybrid.primitives.quaternion import check_order

from jaxhybrid.demos.demonstrations import (NORMALISE_ABOVE, WARN_ABOVE, Demonstrations, _check_flag, _check_num_steps,
    _check_quats, _check_values, _frozen, _interp_columns, _plain, _resample_flag, _slerp_columns, continuous_signs,
    make_demonstrations)

_log = logging.getLogger("jaxhybrid.demos")

__all__ = ["DemoSource", "load_demos", "fk_positions", "fk_orientations", "load_npz", "save_npz", "load_csv", "save_csv", "save_hdf5", "resolve_path"]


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
            :mod:`jaxhybrid.demos.readers`, e.g. ``{"time": "states[0]", "joints": "states[1:8]"}``).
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
    data = _readers.npz_arrays(path, "an npz file of demonstrations")
    try:
        return _demos_of_npz(data, path, num_steps)
    except InvalidInputError as exc:  # the content is wrong: say which file
        if str(path) in str(exc):
            raise
        raise InvalidInputError(exc.field, f"{path}: {str(exc).split(': ', 1)[1]}") from None


def _demos_of_npz(data: dict, path, num_steps) -> Demonstrations:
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
            header, _ = _readers.read_csv_table(f"paths[{i}]", path)
            if header0 is None:
                header0 = header
            elif header != header0:
                raise InvalidInputError(f"paths[{i}]", f"{path}: columns {header} differ from those of paths[0] {header0}")
            (raw,) = _readers.read_csv([path], keys, want_cartesian=True, need_time=True, joint_columns={})
        except InvalidInputError as exc:
            if exc.field.startswith("paths["):
                raise
            raise InvalidInputError(f"paths[{i}]", str(exc)) from None
        times.append(raw.time), carts.append(raw.cartesian), joints.append(raw.joints)
    try:
        return make_demonstrations(times, carts, joints, num_steps, names=[Path(p).stem for p in paths])
    except InvalidInputError as exc:  # bad values of demo i: name its file (field paths[i])
        found = re.search(r"\[(\d+)\]$", exc.field)
        if found is None:
            raise
        i = int(found.group(1))
        raise InvalidInputError(f"paths[{i}]", f"{paths[i]}: {str(exc).split(': ', 1)[1]}") from None


# ---------------------------------------------------------------------------------------------
# load_demos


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
    for name in ("path", "data_root"):
        if not isinstance(getattr(src, name), (str, os.PathLike)):
            raise InvalidInputError(name, f"must be a path (a string), got {getattr(src, name)!r}")
    if not isinstance(src.group, str):
        raise InvalidInputError("group", f"must be an HDF5 group name (a string), got {src.group!r}")
    if not isinstance(src.format, str) or src.format not in ("auto", "npz", "csv", "hdf5"):
        raise InvalidInputError("format", f"must be one of auto, npz, csv, hdf5; got {src.format!r}")
    if not isinstance(src.cartesian, str) or src.cartesian not in ("file", "fk"):
        raise InvalidInputError("cartesian", f"must be 'file' or 'fk', got {src.cartesian!r}")
    if src.num_steps is not None:
        _check_num_steps(src.num_steps)
    for name in ("dt", "duration"):
        val = getattr(src, name)
        if val is None:
            continue
        try:
            ok = not isinstance(val, (bool, str, bytes)) and np.isfinite(float(val)) and float(val) > 0
        except (TypeError, ValueError):
            ok = False
        if not ok:
            raise InvalidInputError(name, f"must be a positive number of seconds, got {val!r}")
    if not isinstance(src.keys, Mapping):
        raise InvalidInputError("keys", f"must be a mapping field -> key, got {type(src.keys).__name__}")
    unknown = sorted(set(src.keys) - {"time", "joints", "cartesian", "quats"})
    if unknown:
        raise InvalidInputError(f"keys.{unknown[0]}", "unknown field; the fields are time, joints, cartesian, quats")
    if _readers.key_or_none(dict(src.keys), "quats", None) is not None:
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
        if not str(name) or _readers.key_or_none({"k": key}, "k", None) is None:
            raise InvalidInputError(f"flag_keys.{name}", f"needs a non-empty name and key, got {name!r}: {key!r}")
    if not isinstance(src.joint_columns, Mapping):
        raise InvalidInputError("joint_columns", f"must be a mapping column -> joint name, got {type(src.joint_columns).__name__}")
    if isinstance(src.min_demos, bool) or not isinstance(src.min_demos, (int, np.integer)) or src.min_demos < 1:
        raise InvalidInputError("min_demos", f"must be a positive integer, got {src.min_demos!r}")
    if isinstance(src.include, str) or not isinstance(src.include, (tuple, list)) or \
            not all(isinstance(n, str) for n in src.include):
        raise InvalidInputError("include", f"must be a list of demo names (strings), got {src.include!r}")
    _normalisation_flag(src.time_normalisation)


def _read_raw(src: DemoSource) -> list:
    suffixes = {"npz": (".npz",), "csv": (".csv", ".txt"), "hdf5": _readers.HDF5_SUFFIXES}
    want_x = src.cartesian == "file"
    need_time = src.dt is None
    fmt = src.format
    known = tuple(x for v in suffixes.values() for x in v)
    path = src.path
    if src.data_root and not str(path).startswith(PACKAGE_PREFIX) and not Path(str(path)).expanduser().is_absolute():
        path = str(Path(str(src.data_root)).expanduser() / str(path))
    try:
        paths = _readers.expand_paths(path, suffixes.get(fmt, known))
    except InvalidInputError as exc:
        if src.data_root and exc.field == "path":
            root = Path(str(src.data_root)).expanduser()
            hint = "" if root.is_dir() else " (that folder does not exist)"
            raise InvalidInputError("path", f"{exc.args[0].split(': ', 1)[1]}; data_root = {str(src.data_root)!r}{hint}: "
                                    "set data_root to the folder that holds the data") from None
        raise
    formats = [fmt if fmt != "auto" else _readers.detect_format(p) for p in paths]
    if len(set(formats)) > 1:
        raise InvalidInputError("format", f"{src.path}: files of several formats {sorted(set(formats))}; set format")
    fmt = formats[0]
    keys = dict(src.keys)
    if fmt == "csv":
        return _readers.read_csv(paths, keys, want_x, need_time, dict(src.joint_columns), dict(src.flag_keys))
    per_file = []
    for p in paths:
        if fmt == "hdf5":
            per_file.append(_readers.read_hdf5(p, src.group, keys, want_x, need_time, dict(src.flag_keys)))
        else:
            per_file.append(_readers.read_npz(p, keys, want_x, need_time, dict(src.flag_keys)))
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

    The chain backend's pose FK (:meth:`jaxhybrid.kinematics.pose.PoseKinematics.fk_pose`),
    vmapped over every joint vector and jitted once per call, in JAX's default float precision;
    the result is renormalised in float64 and, for (M, N, D) joints, made sign-continuous along
    each demonstration (axis -2).

    Args:
        robot: a :class:`jaxhybrid.kinematics.robot.Robot`.
        joints: (..., D) joint positions.
        kin: its chain backend (default ``robot.chain()``).
    """
    import jax

    from jaxhybrid.kinematics.pose import pose_kinematics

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
        robot: a :class:`jaxhybrid.kinematics.robot.Robot`; needed for ``cartesian="fk"``; orders the joints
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
