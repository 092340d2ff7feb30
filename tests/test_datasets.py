"""Tests of jaxhybrid.demos.datasets: the Sawyer pouring set shipped inside the package.

References are independent of the loader: the file is read with h5py here, resampled with
np.interp, and the FK is checked against the robot's own recorded end-effector positions.
"""

import hashlib
import tomllib
from pathlib import Path

import h5py
import numpy as np
import pytest

from jaxhybrid.demos import datasets
from jaxhybrid.demos.loading import DemoSource, fk_positions, load_demos

PARTICIPANTS = tuple(f"p{p}_d{k}" for p in range(1, 6) for k in range(3))
_ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def robot():
    return datasets.sawyer_robot()


@pytest.fixture(scope="module")
def demos(robot):
    return datasets.sawyer_pouring(robot=robot)


@pytest.fixture(scope="module")
def recorded():
    out = {}
    with h5py.File(datasets.sawyer_file(), "r") as f:
        for name in f["participants"]:
            g = f["participants"][name]
            out[name] = (g["t"][()], g["q"][()], g["ee_pos"][()])
    return out


def _at(t, values, query):
    return np.stack([np.interp(query, t, values[:, j]) for j in range(values.shape[1])], 1)


def test_sawyer_robot_from_the_shipped_urdf(robot):
    assert robot.joint_names == tuple(f"right_j{i}" for i in range(7))
    assert robot.ee_kind == "body" and robot.ee_name == "right_hand"
    # README: at q = 0 the flange is at (1.0155, 0.1603, 0.3170) m
    np.testing.assert_allclose(fk_positions(robot, np.zeros(7)), [1.0155, 0.1603, 0.3170], atol=1e-4)
    # the start posture is the demos' common start configuration (README values)
    np.testing.assert_allclose(robot.q_start, [0.589, 0.513, -0.585, 0.618, 0.987, -0.880, -1.376], atol=0.01)
    np.testing.assert_allclose(robot.upper[:2], [3.0503, 2.2736], atol=1e-4)


def test_sawyer_pouring_participants(demos, recorded):
    assert demos.names == PARTICIPANTS
    assert demos.time.shape == (15, 200) and demos.joints.shape == (15, 200, 7) and demos.cartesian.shape == (15, 200, 3)
    spans = np.array([recorded[n][0][-1] - recorded[n][0][0] for n in PARTICIPANTS])
    np.testing.assert_allclose(demos.durations, spans, rtol=1e-12)
    assert 23.4 < spans.min() < 23.6 and 58.0 < spans.max() < 58.2  # README: 23.5 - 58.1 s
    # durations differ x2.5, so the default normalises every demo onto the mean duration
    np.testing.assert_allclose(demos.time, np.broadcast_to(np.linspace(0.0, spans.mean(), 200), (15, 200)), atol=1e-12)
    for i, name in enumerate(PARTICIPANTS):
        t, q, _ = recorded[name]
        query = t[0] + np.linspace(0.0, 1.0, 200) * (t[-1] - t[0])  # the demo's own (jittered) stamps
        np.testing.assert_allclose(demos.joints[i], _at(t, q, query), atol=1e-12)


def test_fk_cartesian_matches_recorded_ee_pos(robot, demos, recorded):
    dist = []
    for i, name in enumerate(PARTICIPANTS):
        t, _, ee = recorded[name]
        query = t[0] + np.linspace(0.0, 1.0, 200) * (t[-1] - t[0])
        dist.append(np.linalg.norm(demos.cartesian[i] - _at(t, ee, query), axis=1))
    dist = np.concatenate(dist)
    # README: median 2.14 mm, 95th percentile 4.26 mm, max 11.5 mm over the raw samples
    assert 0.0015 < np.median(dist) < 0.003
    assert np.percentile(dist, 95) < 0.006 and dist.max() < 0.012
    # the loader's own "recorded" variant is the same resampling of ee_pos
    rec = datasets.sawyer_pouring_recorded()
    assert rec.names == PARTICIPANTS
    np.testing.assert_array_equal(rec.time, demos.time)
    t, _, ee = recorded["p3_d1"]
    query = t[0] + np.linspace(0.0, 1.0, 200) * (t[-1] - t[0])
    np.testing.assert_allclose(rec.cartesian[7], _at(t, ee, query), atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(rec.cartesian - demos.cartesian, axis=-1).ravel(), dist, atol=1e-12)
    # on the raw samples of one demo (no resampling), MuJoCo C FK vs the recorded positions
    raw = load_demos(datasets.sawyer_pouring_source(num_steps=None).replace(include=("p1_d0",)), robot)
    t, q, ee = recorded["p1_d0"]
    np.testing.assert_array_equal(raw.joints[0], q)
    np.testing.assert_array_equal(raw.time[0], t - t[0])
    assert 0.0015 < np.median(np.linalg.norm(raw.cartesian[0] - ee, axis=1)) < 0.003
    # the host FK agrees with the pure-JAX chain backend that the optimiser uses
    import jax

    kin = robot.chain()
    chain = np.asarray(jax.vmap(kin.fk)(np.asarray(demos.joints[0, ::20], dtype=np.float32)))
    np.testing.assert_allclose(chain, demos.cartesian[0, ::20], atol=2e-5)


def test_deprecated_scenarios_split(robot):
    d = datasets.sawyer_pouring("deprecated_scenarios", num_steps=50, robot=robot)
    assert len(d.names) == 14 and d.names[0] == "s1_d0" and d.names[-1] == "sadv_d2"
    with h5py.File(datasets.sawyer_file(), "r") as f:
        g = f["deprecated_scenarios/s2_d1"]
        t, ee = g["t"][()], g["ee_pos"][()]
    i = d.names.index("s2_d1")
    query = t[0] + np.linspace(0.0, 1.0, 50) * (t[-1] - t[0])
    # README: there ee_pos is a tool point 0.136 m beyond the flange, while our Cartesian is the flange
    assert 0.13 < np.median(np.linalg.norm(d.cartesian[i] - _at(t, ee, query), axis=1)) < 0.142
    with pytest.raises(Exception, match="split"):
        datasets.sawyer_pouring("nope")


def test_source_preset_is_plain_settings(robot, demos):
    src = datasets.SAWYER_POURING_SOURCE
    assert isinstance(src, DemoSource) and src.path.startswith("pkg://") and src.num_steps == 200
    assert src.group == "participants" and src.cartesian == "fk"
    assert datasets.SOURCES["sawyer_pouring"] == src and hash(src) == hash(datasets.sawyer_pouring_source())
    assert datasets.SOURCES["sawyer_pouring_scenarios"].group == "deprecated_scenarios"
    plain = {k: getattr(src, k) for k in src.__dataclass_fields__}
    for value in plain.values():
        assert value is None or isinstance(value, (str, int, float, bool, tuple, dict))
    again = load_demos(DemoSource.from_dict(plain).replace(include=PARTICIPANTS[:2]), robot)
    np.testing.assert_array_equal(again.joints, load_demos(src.replace(include=PARTICIPANTS[:2]), robot).joints)
    assert again.names == PARTICIPANTS[:2]


def test_shipped_files_are_declared_and_match_the_shared_copy(shared_data):
    folder = Path(datasets.sawyer_file()).parent
    names = ["sawyer_pouring.hdf5", "sawyer_kinematic.urdf", "LICENSE", "LICENSE-sawyer-urdf"]
    for name in names + ["README.md"]:
        assert (folder / name).is_file()
    cfg = tomllib.loads((_ROOT / "pyproject.toml").read_text())
    from setuptools import find_packages

    found = find_packages(str(_ROOT), **cfg["tool"]["setuptools"]["packages"]["find"])
    assert "jaxhybrid.data.sawyer_pouring" in found  # the package finder ships the data package
    patterns = cfg["tool"]["setuptools"]["package-data"]["jaxhybrid.data.sawyer_pouring"]
    import fnmatch

    for name in names + ["README.md"]:
        assert any(fnmatch.fnmatch(name, p) for p in patterns), name
    sums = dict(reversed(line.split()) for line in (shared_data / "sawyer-pouring-kinesthetic" / "SHA256SUMS").read_text().splitlines())
    for name in names:
        assert hashlib.sha256((folder / name).read_bytes()).hexdigest() == sums[f"./{name}"], name


def test_orientations_and_upright_flag_of_the_participants(demos):
    """Recorded ee_quat_xyzw read as xyzw, stored wxyz, slerp-resampled (SciPy Slerp on the file's
    own samples), and the constraint flags as booleans (nearest sample)."""
    from scipy.spatial.transform import Rotation, Slerp

    assert demos.quats.shape == (15, 200, 4) and set(demos.flags) == {"upright", "over_target", "planar_z"}
    np.testing.assert_allclose(np.linalg.norm(demos.quats, axis=-1), 1.0, atol=1e-12)
    with h5py.File(datasets.sawyer_file(), "r") as f:
        for i in (0, 7, 14):
            g = f["participants"][PARTICIPANTS[i]]
            t, xyzw, flag = g["t"][()] - g["t"][0], g["ee_quat_xyzw"][()], g["constraints"][:, 0]
            u = t / t[-1]
            want = Slerp(u, Rotation.from_quat(xyzw))(np.linspace(0.0, 1.0, 200))
            got = Rotation.from_quat(np.roll(demos.quats[i], -1, axis=-1))
            assert np.rad2deg((got * want.inv()).magnitude()).max() < 1e-6
            nearest = np.abs(np.linspace(0.0, 1.0, 200)[:, None] - u[None]).argmin(1)
            np.testing.assert_array_equal(demos.flags["upright"][i], flag[nearest])
    assert demos.flags["upright"].dtype == bool and 0.6 < demos.flags["upright"].mean(1).min()


def test_upright_cone_of_the_participants(demos):
    """The bar for full-pose methods (docs/orientation.md, Data): hand z within 15 degrees of the
    chordal mean of the first samples."""
    import jax.numpy as jnp

    from jaxhybrid.methods import scores as osc

    ref = np.asarray(osc.reference_from_first_samples(jnp.asarray(demos.quats)))
    np.testing.assert_allclose(ref, [0.0072, -0.7329, -0.0026, -0.6803], atol=2e-4)
    frac = [float(osc.axis_cone_fraction(jnp.asarray(q), jnp.asarray(ref))) for q in demos.quats]
    flagged = [float(osc.axis_cone_fraction(jnp.asarray(q), jnp.asarray(ref), mask=jnp.asarray(m)))
               for q, m in zip(demos.quats, demos.flags["upright"])]
    assert 0.70 < np.median(frac) < 0.80 and 0.95 < np.median(flagged) <= 1.0
    assert min(frac) < 0.3  # persons 2 and 5 tilt the hand more: the score separates demos
