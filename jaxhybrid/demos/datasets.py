"""Named demonstration sets shipped inside the package.

The Sawyer pouring set (real kinesthetic demonstrations of a 7-DoF Rethink Robotics Sawyer; MIT
data, Apache-2.0 robot model: see ``jaxhybrid/data/sawyer_pouring/README.md``) is installed with
jaxhybrid, so these functions work from any folder after ``pip install``.

* :func:`sawyer_robot` -- the :class:`~jaxhybrid.kinematics.robot.Robot` of the shipped URDF, end-effector
  the origin of body ``right_hand`` (the flange), 7 joints ``right_j0 .. right_j6``.
* :func:`sawyer_pouring` -- the demonstrations, Cartesian = FK of the recorded joints;
  :func:`sawyer_pouring_recorded` -- the same with the recorded ``ee_pos`` instead (the check).
* :func:`sawyer_pouring_source` / :data:`SAWYER_POURING_SOURCE` / :data:`SOURCES` -- the set as a plain
  :class:`~jaxhybrid.demos.loading.DemoSource` (what a configuration preset holds); its ``path`` is a
  ``pkg://`` address resolved by :func:`jaxhybrid.demos.loading.resolve_path`.

As YAML (a ``demos`` configuration preset), :data:`SAWYER_POURING_SOURCE` reads::

    path: pkg://jaxhybrid.data.sawyer_pouring/sawyer_pouring.hdf5
    format: hdf5
    group: participants            # or deprecated_scenarios
    keys: {time: t, joints: q, quats: ee_quat_xyzw}
    quat_order: xyzw               # the file's quaternions are ROS x, y, z, w; stored as wxyz
    flag_keys: {upright: "constraints[0]", over_target: "constraints[1]", planar_z: "constraints[2]"}
    cartesian: fk                  # with the robot of sawyer_robot() (URDF, body right_hand)
    num_steps: 200
    time_normalisation: auto       # on: the durations differ x2.5

The orientations ``quats`` are the RECORDED ``right_hand`` orientations (TF, base frame), read
in x, y, z, w order and stored as w, x, y, z; they lie 0.34 degrees (mean) from the FK of the
recorded joints (:func:`jaxhybrid.demos.loading.fk_orientations` gives those). The flags are the
demonstrator's per-sample constraint buttons: ``upright`` (the held object upright within 15
degrees of a reference orientation), ``over_target`` (within 0.075 m above the cup) and
``planar_z``.

Examples:
    >>> from jaxhybrid import datasets
    >>> demos = datasets.sawyer_pouring(num_steps=50)
    >>> demos.joints.shape, demos.names[:2], demos.quats.shape, demos.flags["upright"].dtype
    ((15, 50, 7), ('p1_d0', 'p1_d1'), (15, 50, 4), dtype('bool'))
"""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path

import numpy as np

from jaxhybrid.demos.demonstrations import Demonstrations
from jaxhybrid.demos.loading import DemoSource, load_demos, resolve_path
from jaxhybrid.errors import InvalidInputError

__all__ = [
    "SAWYER_PACKAGE",
    "SAWYER_HDF5",
    "SAWYER_URDF",
    "SAWYER_EE",
    "SAWYER_SPLITS",
    "SAWYER_FLAGS",
    "SAWYER_POURING_SOURCE",
    "sawyer_pouring_source",
    "sawyer_pouring",
    "sawyer_pouring_recorded",
    "sawyer_robot",
    "SOURCES",
    "sawyer_file",
]

SAWYER_PACKAGE = "jaxhybrid.data.sawyer_pouring"
SAWYER_HDF5 = f"pkg://{SAWYER_PACKAGE}/sawyer_pouring.hdf5"
"""``pkg://`` address of the shipped demonstrations."""
SAWYER_URDF = f"pkg://{SAWYER_PACKAGE}/sawyer_kinematic.urdf"
"""``pkg://`` address of the shipped robot model."""
SAWYER_EE = "right_hand"
SAWYER_SPLITS = ("participants", "deprecated_scenarios")
SAWYER_FLAGS = {"upright": "constraints[0]", "over_target": "constraints[1]", "planar_z": "constraints[2]"}
"""Flag name -> key of the per-sample constraint flags in the shipped file."""


def sawyer_file(name: str = "sawyer_pouring.hdf5") -> Path:
    """Filesystem path of a file of the shipped Sawyer data folder."""
    path = resolve_path(f"pkg://{SAWYER_PACKAGE}/{name}")
    if not path.is_file():
        raise InvalidInputError("name", f"{path}: not in the installed package (reinstall jaxhybrid)")
    return path


def sawyer_pouring_source(split: str = "participants", num_steps: int | None = 200) -> DemoSource:
    """The shipped Sawyer pouring set as a :class:`DemoSource`.

    Time stamps ``t``, joints ``q``, Cartesian = FK through :func:`sawyer_robot` (the recorded
    ``ee_pos`` is left as a check), time normalisation on (durations differ by x2.5), onto the
    mean recorded duration, resampled to ``num_steps``. Orientations: the recorded
    ``ee_quat_xyzw`` (``quat_order="xyzw"``, stored wxyz, slerp-resampled); flags
    :data:`SAWYER_FLAGS` (boolean, nearest sample).
    """
    if split not in SAWYER_SPLITS:
        raise InvalidInputError("split", f"must be one of {', '.join(SAWYER_SPLITS)}, got {split!r}")
    return DemoSource(
        path=SAWYER_HDF5,
        format="hdf5",
        group=split,
        keys={"time": "t", "joints": "q", "quats": "ee_quat_xyzw"},
        quat_order="xyzw",
        flag_keys=dict(SAWYER_FLAGS),
        cartesian="fk",
        num_steps=num_steps,
        time_normalisation="auto",
    )


SAWYER_POURING_SOURCE = sawyer_pouring_source()
"""The 15 participant demonstrations, 200 samples, Cartesian by FK (a :class:`DemoSource`)."""


@lru_cache(maxsize=1)
def _start_posture() -> tuple:
    import h5py

    with h5py.File(sawyer_file(), "r") as f:
        group = f["participants"]
        first = np.stack([group[name]["q"][0] for name in group])
    return tuple(float(v) for v in first.mean(0))


def sawyer_robot(q_start=None):
    """The Sawyer right arm from the shipped URDF: end-effector body ``right_hand``, 7 joints.

    Args:
        q_start: default start posture; default the mean first posture of the 15 participant
            demonstrations (they all start from the same configuration).
    """
    from jaxhybrid.kinematics.robot import load_robot

    if q_start is None:
        q_start = np.asarray(_start_posture())
    return load_robot(sawyer_file("sawyer_kinematic.urdf"), ee=SAWYER_EE, q_start=q_start, name="sawyer")


def sawyer_pouring_recorded(split: str = "participants", num_steps: int | None = 200) -> Demonstrations:
    """The same demonstrations with ``cartesian`` = the RECORDED end-effector positions ``ee_pos``.

    Resampled and time-normalised exactly like :func:`sawyer_pouring`, so the two can be compared
    sample by sample (the FK check: about 2 mm apart on the participants split). No robot needed.
    """
    src = sawyer_pouring_source(split, num_steps)
    return load_demos(src.replace(cartesian="file", keys={**src.keys, "cartesian": "ee_pos"}))


def sawyer_pouring(split: str = "participants", num_steps: int | None = 200, robot=None) -> Demonstrations:
    """The Sawyer pouring demonstrations read from the file shipped inside the package.

    Args:
        split: ``"participants"`` (15 demos ``p1_d0 .. p5_d2``) or ``"deprecated_scenarios"``
            (14 demos; there the recorded ``ee_pos`` is a tool point 0.136 m beyond the flange,
            while the Cartesian demos returned here are always the flange, by FK).
        num_steps: samples per demonstration after linear time normalisation (``None``: keep the
            recorded samples, only possible for a single demonstration length).
        robot: the robot for FK (default :func:`sawyer_robot`).

    Returns:
        :class:`Demonstrations` with time rows on [0, mean recorded duration], the names and the
        recorded durations.
    """
    return load_demos(sawyer_pouring_source(split, num_steps), sawyer_robot() if robot is None else robot)


SOURCES = {
    "sawyer_pouring": SAWYER_POURING_SOURCE,
    "sawyer_pouring_scenarios": sawyer_pouring_source("deprecated_scenarios"),
}
"""Named built-in demonstration sets (each a :class:`DemoSource`; ``cartesian="fk"`` with :func:`sawyer_robot`)."""
