"""Tests of the demonstration file layer: HDF5 / CSV / npz through load_demos, key mappings, joint
names, FK Cartesian, round trips, atomic writes and the errors on bad files."""

import os

import h5py
import numpy as np
import pytest

from jaxhybrid.demos.readers import parse_key, resolve_path
from jaxhybrid.demos.demonstrations import Demonstrations, make_demonstrations
from jaxhybrid.demos.loading import DemoSource, fk_positions, load_csv, load_demos, save_csv, save_hdf5, save_npz
from jaxhybrid.errors import InvalidInputError
from jaxhybrid.kinematics.robot import planar_arm


def _demos(m=3, n=12, d=3, seed=0):
    rng = np.random.default_rng(seed)
    times = []
    for i in range(m):  # jittered stamps, durations 2.0, 2.1, 2.2 s (within 20 %: no warning)
        t = np.sort(rng.uniform(0, 1, n))
        times.append(10 * i + (t - t[0]) / (t[-1] - t[0]) * (2.0 + 0.1 * i))
    q = [rng.normal(size=(n, d)) for _ in range(m)]
    x = [rng.normal(size=(n, 3)) for _ in range(m)]
    return times, x, q


def _error(fn, *args, **kwargs) -> InvalidInputError:
    with pytest.raises(InvalidInputError) as exc:
        fn(*args, **kwargs)
    assert str(exc.value).startswith(exc.value.field)
    return exc.value


def test_parse_key_syntax():
    assert parse_key("f", "q").index is None and parse_key("f", "q").name == "q"
    assert parse_key("f", "states[0]").index == 0
    assert parse_key("f", "states[1:8]").index == slice(1, 8)
    assert parse_key("f", "states[:, 1:8]").index == slice(1, 8)
    assert parse_key("f", "states[::2]").index == slice(None, None, 2)
    assert parse_key("f", "obs/joint_pos[0,2,5]").index == [0, 2, 5]
    assert parse_key("f", "obs/joint_pos[0,2,5]").name == "obs/joint_pos"
    assert _error(parse_key, "keys.joints", "q[a:b]").field == "keys.joints"
    assert _error(parse_key, "keys.joints", "q[1]]").field == "keys.joints"


def test_hdf5_round_trip_plain_layout(tmp_path):
    d0 = make_demonstrations(*_demos(), names=["a1", "a2", "a10"])
    path = save_hdf5(d0, tmp_path / "demos.h5", joint_names=["j0", "j1", "j2"])
    back = load_demos(DemoSource(path=str(path), time_normalisation=False, num_steps=None), min_demos=3)
    assert back.names == ("a1", "a2", "a10")  # natural order
    np.testing.assert_array_equal(back.joints, d0.joints)
    np.testing.assert_array_equal(back.cartesian, d0.cartesian)
    np.testing.assert_array_equal(back.time, d0.time - d0.time[:, :1])
    np.testing.assert_array_equal(back.durations, d0.durations)
    with h5py.File(path, "r") as f:  # the documented layout, read without jaxhybrid
        assert sorted(f.keys()) == ["a1", "a10", "a2"]
        np.testing.assert_array_equal(f["a2/q"][()], d0.joints[1])
        assert list(f.attrs["joint_names"].astype(str)) == ["j0", "j1", "j2"]
    # a stored "duration" attribute (the recording before normalisation) survives normalisation
    normalised = load_demos(DemoSource(path=str(path), time_normalisation=True, num_steps=20))
    again = save_hdf5(normalised, tmp_path / "norm.h5")
    back2 = load_demos(DemoSource(path=str(again), num_steps=20))
    np.testing.assert_array_equal(back2.durations, d0.durations)
    np.testing.assert_allclose(back2.time, normalised.time)
    # include keeps the given order; a group under the root
    save_hdf5(d0, tmp_path / "grouped.h5", group="set/one")
    sel = load_demos(DemoSource(path=str(tmp_path / "grouped.h5"), group="set/one", include=("a10", "a1"), time_normalisation=False))
    assert sel.names == ("a10", "a1")
    np.testing.assert_array_equal(sel.joints[0], d0.joints[2])


def _robosuite_like(path, m=2, n=30, nq=9, seed=0):
    """A file in robosuite's layout: data/demo_N/states = [time, qpos (nq), qvel (nq)]."""
    rng = np.random.default_rng(seed)
    states = []
    with h5py.File(path, "w") as f:
        data = f.create_group("data")
        data.attrs["env"] = "Lift"
        for i in range(m):
            t = 0.052 + 0.05 * np.arange(n + 5 * i)
            qpos = rng.normal(size=(t.size, nq))
            s = np.concatenate([t[:, None], qpos, rng.normal(size=(t.size, nq))], 1)
            g = data.create_group(f"demo_{i + 1}")
            g["states"] = s
            g["actions"] = rng.normal(size=(t.size, 7))
            states.append(s)
    return states


def test_robosuite_layout_is_the_generic_loader_with_a_mapping(tmp_path):
    path = tmp_path / "lift.hdf5"
    states = _robosuite_like(path, nq=4)
    robot = planar_arm(3)
    src = DemoSource(path=str(path), group="data", keys={"time": "states[0]", "joints": "states[1:4]"}, cartesian="fk", time_normalisation=False)
    d = load_demos(src.replace(num_steps=None, include=("demo_1",)), robot)
    np.testing.assert_array_equal(d.joints[0], states[0][:, 1:4])
    np.testing.assert_allclose(d.time[0], states[0][:, 0] - states[0][0, 0], atol=1e-15)
    ref = np.stack([robot.reference_fk_and_jacobian(q)[0] for q in states[0][:, 1:4]])
    np.testing.assert_allclose(d.cartesian[0], ref, atol=1e-12)
    both = load_demos(src.replace(num_steps=25, time_normalisation="auto"), robot)
    assert both.names == ("demo_1", "demo_2") and both.joints.shape == (2, 25, 3)
    np.testing.assert_allclose(both.time[:, -1], np.mean([s[-1, 0] - s[0, 0] for s in states]))
    np.testing.assert_allclose(both.cartesian, fk_positions(robot, both.joints), atol=1e-12)
    # a glob over several files: names that collide get the file stem
    _robosuite_like(tmp_path / "stack.hdf5", m=1, nq=4)
    many = load_demos(src.replace(path=str(tmp_path / "*.hdf5"), num_steps=20), robot)
    assert many.names == ("lift/demo_1", "lift/demo_2", "stack/demo_1")
    # wrong joint count for the robot: names file, field and both counts
    err = _error(load_demos, src.replace(keys={"time": "states[0]", "joints": "states[1:5]"}, num_steps=20), robot)
    assert err.field == "keys.joints" and str(path) in str(err) and "4 joint columns" in str(err) and "3 joints" in str(err)


def test_shared_robosuite_file_reads_with_the_mapping(shared_data):
    from jaxhybrid.kinematics.robot import load_robot

    robot = load_robot(shared_data / "menagerie-panda-kinematic" / "panda_nohand_kinematic.xml", ee="attachment_site")
    path = shared_data / "robosuite-panda-teleop" / "lift.hdf5"
    src = DemoSource(path=str(path), group="data", keys={"time": "states[0]", "joints": "states[1:8]"}, cartesian="fk", num_steps=150)
    d = load_demos(src, robot)
    with h5py.File(path, "r") as f:
        states = f["data/demo_1/states"][()]
    assert d.names == ("demo_1",) and d.joints.shape == (1, 150, 7)
    np.testing.assert_allclose(d.durations[0], states[-1, 0] - states[0, 0])
    np.testing.assert_allclose(d.joints[0, [0, -1]], states[[0, -1], 1:8], atol=1e-12)


def test_joint_columns_reorder_to_the_robot(tmp_path):
    robot = planar_arm(3)  # joints joint0, joint1, joint2
    rng = np.random.default_rng(3)
    q = rng.normal(size=(15, 3))
    t = np.linspace(0, 1.4, 15)
    # HDF5 with joints stored in the order (joint2, joint0, joint1) and named by an attribute
    path = tmp_path / "named.h5"
    with h5py.File(path, "w") as f:
        f.attrs["joint_names"] = np.array(["joint2", "joint0", "joint1"], dtype=h5py.string_dtype())
        for i in range(2):
            f[f"d{i}/t"], f[f"d{i}/q"] = t, q[:, [2, 0, 1]] + i
    d = load_demos(DemoSource(path=str(path), cartesian="fk"), robot)  # by the file's names
    np.testing.assert_array_equal(d.joints[0], q)
    by_pos = load_demos(DemoSource(path=str(path), cartesian="fk", joint_columns={1: "joint0", 2: "joint1", 0: "joint2"}), robot)
    np.testing.assert_array_equal(by_pos.joints, d.joints)
    err = _error(load_demos, DemoSource(path=str(path), cartesian="fk", joint_columns={1: "joint0", 2: "joint1"}), robot)
    assert err.field == "joint_columns" and "joint2" in str(err)
    err = _error(load_demos, DemoSource(path=str(path), cartesian="fk", joint_columns={0: "elbow", 1: "joint0", 2: "joint1"}), robot)
    assert err.field == "joint_columns" and "elbow" in str(err) and "joint0, joint1, joint2" in str(err)
    # CSV with named columns in another order, a configurable time column, extra columns
    csv = tmp_path / "csv"
    csv.mkdir()
    for i in range(2):
        rows = np.concatenate([t[:, None] + 5, q[:, [1]], rng.normal(size=(15, 1)), q[:, [2, 0]], rng.normal(size=(15, 3))], 1)
        np.savetxt(csv / f"rec_{i}.csv", rows, delimiter=",", header="stamp,shoulder_b,noise,wrist,base,x,y,z", comments="")
    mapping = {"base": "joint0", "shoulder_b": "joint1", "wrist": "joint2"}
    src = DemoSource(path=str(csv), keys={"time": "stamp", "cartesian": "x,y,z"}, joint_columns=mapping)
    c = load_demos(src, robot)
    assert c.names == ("rec_0", "rec_1")
    np.testing.assert_array_equal(c.joints[1], q)
    np.testing.assert_allclose(c.time[0], t - t[0], atol=1e-12)
    g = load_demos(src.replace(keys={"time": "stamp", "joints": "[1],[3:5]", "cartesian": "[5:]"}, joint_columns={2: "joint0", 0: "joint1", 1: "joint2"}), robot)
    np.testing.assert_array_equal(g.joints, c.joints)
    np.testing.assert_array_equal(g.cartesian, c.cartesian)
    err = _error(load_demos, src.replace(keys={"time": "time"}), robot)
    assert err.field == "keys.time" and "rec_0.csv" in str(err) and "stamp" in str(err)
    # the low-level load_csv gains the same mapping
    low = load_csv(sorted(csv.glob("*.csv")), time_column="stamp", joint_columns=mapping, cartesian_columns=["x", "y", "z"], joint_names=robot.joint_names)
    np.testing.assert_array_equal(low.joints[0], q)
    np.testing.assert_allclose(low.time[0], t + 5)


def test_csv_and_npz_sources(tmp_path):
    d0 = make_demonstrations(*_demos(n=10), num_steps=16)
    save_csv(d0, tmp_path / "csv")
    c = load_demos(DemoSource(path=str(tmp_path / "csv"), time_normalisation=False))
    np.testing.assert_array_equal(c.joints, d0.joints)
    assert c.names == ("demo_000", "demo_001", "demo_002")
    (tmp_path / "csv" / "README.md").write_text("notes beside the data are ignored\n")
    assert load_demos(DemoSource(path=str(tmp_path / "csv"), time_normalisation=False)).names == c.names
    glob = load_demos(DemoSource(path=str(tmp_path / "csv" / "demo_00[12].csv"), format="csv", time_normalisation=False))
    assert glob.names == ("demo_001", "demo_002")
    p = save_npz(d0._replace(names=("x", "y", "z")), tmp_path / "d")
    assert p.name == "d.npz"
    n = load_demos(DemoSource(path=str(p), time_normalisation=False))
    assert n.names == ("x", "y", "z")
    np.testing.assert_array_equal(n.cartesian, d0.cartesian)
    times, carts, joints = _demos(n=10)
    arrays = {}
    for i in range(3):
        arrays.update({f"t_{i}": times[i], f"pos_{i}": carts[i], f"jnt_{i}": joints[i]})
    np.savez(tmp_path / "per.npz", **arrays)
    per = load_demos(DemoSource(path=str(tmp_path / "per.npz"), keys={"time": "t", "joints": "jnt[0:2]", "cartesian": "pos"}, num_steps=16))
    assert per.joints.shape == (3, 16, 2)
    np.testing.assert_allclose(per.joints[1, -1], joints[1][-1, :2])
    err = _error(load_demos, DemoSource(path=str(tmp_path / "per.npz")))
    assert err.field == "keys.joints" and "per.npz" in str(err) and "jnt_0" in str(err)


def test_errors_name_the_file_and_the_field(tmp_path):
    d0 = make_demonstrations(*_demos(), num_steps=10)
    good = save_hdf5(d0, tmp_path / "good.h5")
    robot = planar_arm(3)
    missing = tmp_path / "nope.h5"
    err = _error(load_demos, DemoSource(path=str(missing)))
    assert err.field == "path" and str(missing) in str(err)
    damaged = tmp_path / "damaged.h5"
    damaged.write_bytes(good.read_bytes()[:300])
    err = _error(load_demos, DemoSource(path=str(damaged)))
    assert err.field == "path" and str(damaged) in str(err) and "damaged" in str(err)
    (tmp_path / "junk.npz").write_bytes(b"not a zip file at all")
    err = _error(load_demos, DemoSource(path=str(tmp_path / "junk.npz")))
    assert err.field == "path" and "junk.npz" in str(err)
    err = _error(load_demos, DemoSource(path=str(good), keys={"joints": "qpos"}))
    assert err.field == "keys.joints" and str(good) in str(err) and "q (dataset" in str(err) and "t (dataset" in str(err)
    err = _error(load_demos, DemoSource(path=str(good), group="participants"))
    assert err.field == "group" and "demo_000 (group)" in str(err)
    err = _error(load_demos, DemoSource(path=str(good), keys={"joints": "q[5]"}))
    assert err.field == "keys.joints" and "out of range" in str(err)
    err = _error(load_demos, DemoSource(path=str(good)), min_demos=4)
    assert err.field == "path" and str(good) in str(err) and "at least 4" in str(err)
    err = _error(load_demos, DemoSource(path=str(good), include=("demo_000",), min_demos=2))
    assert err.field == "include"
    err = _error(load_demos, DemoSource(path=str(good), include=("demo_009",)))
    assert err.field == "include" and "demo_002" in str(err)
    err = _error(load_demos, DemoSource(path=str(good), cartesian="fk"))
    assert err.field == "cartesian"
    err = _error(load_demos, DemoSource(path=str(good), cartesian="fk"), planar_arm(2))
    assert err.field == "keys.joints" and "2 joints" in str(err) and str(good) in str(err)
    assert load_demos(DemoSource(path=str(good), cartesian="fk", num_steps=10), robot).joints.shape == (3, 10, 3)
    # NaN / inf and float32 overflow: demo, row and column named
    bad = d0.joints.copy()
    bad[1, 4, 2] = np.nan
    nan_file = save_hdf5(d0._replace(joints=bad), tmp_path / "nan.h5")
    err = _error(load_demos, DemoSource(path=str(nan_file)))
    assert err.field == "keys.joints" and "'demo_001'" in str(err) and "row 4, column 2" in str(err) and "nan.h5" in str(err)
    big = d0.cartesian.copy()
    big[2, 7, 0] = 1e39
    big_file = save_hdf5(d0._replace(cartesian=big), tmp_path / "big.h5")
    err = _error(load_demos, DemoSource(path=str(big_file)))
    assert err.field == "keys.cartesian" and "float32" in str(err) and "'demo_002'" in str(err) and "row 7, column 0" in str(err)
    times = d0.time.copy()
    times[0, 3] = times[0, 2]
    t_file = save_hdf5(d0._replace(time=times), tmp_path / "time.h5")
    err = _error(load_demos, DemoSource(path=str(t_file)))
    assert err.field == "keys.time" and "row 3" in str(err)
    # CSV: a non-numeric row, a missing column
    csv = tmp_path / "csv"
    csv.mkdir()
    (csv / "a.csv").write_text("t,x,y,z,q0,q1\n0,1,2,3,4,5\n0.5,1,2,3,4,5\n1,1,2,3,4,5\n")
    (csv / "b.csv").write_text("t,x,y,z,q0,q1\n0,1,2,3,4,5\n0.5,1,oops,3,4,5\n1,1,2,3,4,5\n")
    err = _error(load_demos, DemoSource(path=str(csv)))
    assert err.field == "path" and "b.csv" in str(err)
    (csv / "b.csv").unlink()
    err = _error(load_demos, DemoSource(path=str(csv), keys={"cartesian": "x,y,w"}))
    assert err.field == "keys.cartesian" and "a.csv" in str(err) and "'w'" in str(err) and "q1" in str(err)
    assert load_demos(DemoSource(path=str(csv), keys={"cartesian": "x,y,z"})).cartesian.shape == (1, 3, 3)
    # data_root: relative paths resolve against it, and a missing file names it
    rel = load_demos(DemoSource(path="good.h5", data_root=str(tmp_path), num_steps=10))
    np.testing.assert_array_equal(rel.joints, load_demos(DemoSource(path=str(good), num_steps=10)).joints)
    err = _error(load_demos, DemoSource(path="robosuite/lift.hdf5", data_root=str(tmp_path / "shared")))
    assert err.field == "path" and "data_root" in str(err) and str(tmp_path / "shared") in str(err) and "lift.hdf5" in str(err)
    # the Sawyer file read without its group: the hint says to set group
    from jaxhybrid.demos.datasets import SAWYER_HDF5

    err = _error(load_demos, DemoSource(path=SAWYER_HDF5))
    assert err.field == "keys.time" and "set group" in str(err) and "sawyer_pouring.hdf5" in str(err)
    # settings
    assert _error(DemoSource.from_dict, {"path": "x", "colour": 1}).field == "demos.colour"
    assert _error(load_demos, DemoSource(path=str(good), format="xls")).field == "format"
    assert _error(load_demos, DemoSource(path=str(good), time_normalisation="maybe")).field == "time_normalisation"
    assert _error(load_demos, DemoSource(path=str(good), keys={"jonts": "q"})).field == "keys.jonts"
    assert _error(load_demos, DemoSource(path=str(good), num_steps=2)).field == "num_steps"
    assert _error(load_demos, DemoSource(path=str(good), dt=-1.0)).field == "dt"


def test_errors_come_before_any_jax_compile(tmp_path):
    import jax

    compiles = []

    def listener(event, *args, **kwargs):
        if "compile" in event:
            compiles.append(event)

    d0 = make_demonstrations(*_demos(), num_steps=10)
    bad = d0.joints.copy()
    bad[0, 0, 0] = np.inf
    path = save_hdf5(d0._replace(joints=bad), tmp_path / "inf.h5")
    good = save_hdf5(d0, tmp_path / "good.h5")
    robot = planar_arm(3)
    jax.monitoring.register_event_duration_secs_listener(listener)
    try:
        jax.jit(lambda x: x * 3.25 - 1.0)(np.ones(3))  # the listener sees a compile
        assert compiles
        compiles.clear()
        _error(load_demos, DemoSource(path=str(path), cartesian="fk"), robot)
        _error(load_demos, DemoSource(path=str(good), cartesian="fk"), planar_arm(4))
        load_demos(DemoSource(path=str(good), cartesian="fk", num_steps=10), robot)  # FK on the host
    finally:
        jax.monitoring.unregister_event_duration_listener(listener)
    assert compiles == []


def test_writers_are_atomic(tmp_path):
    d0 = make_demonstrations(*_demos(), num_steps=10)
    path = save_hdf5(d0, tmp_path / "out.h5")
    before = path.read_bytes()
    broken = Demonstrations(d0.time, d0.cartesian, [d0.joints[0], "not numbers", d0.joints[2]], d0.names, d0.durations)
    with pytest.raises(ValueError):
        save_hdf5(broken, path)
    assert path.read_bytes() == before
    assert sorted(os.listdir(tmp_path)) == ["out.h5"]  # no temporary file left behind
    assert _error(save_hdf5, d0, tmp_path / "names.h5", names=["a", "a", "b"]).field == "names"
    assert not (tmp_path / "names.h5").exists()
    save_npz(d0, tmp_path / "x.npz")
    save_csv(d0, tmp_path / "csv")
    assert sorted(os.listdir(tmp_path)) == ["csv", "out.h5", "x.npz"]
    assert sorted(os.listdir(tmp_path / "csv")) == ["demo_000.csv", "demo_001.csv", "demo_002.csv"]
    first = (tmp_path / "csv" / "demo_000.csv").read_bytes()
    with pytest.raises(ValueError):  # demo 1 fails: demo 0 must not have been replaced either
        save_csv(d0._replace(joints=[d0.joints[0] + 1, np.zeros((2, 2)), d0.joints[2]]), tmp_path / "csv")
    assert (tmp_path / "csv" / "demo_000.csv").read_bytes() == first
    assert sorted(os.listdir(tmp_path / "csv")) == ["demo_000.csv", "demo_001.csv", "demo_002.csv"]
    # raw recordings of different lengths can be written as they are
    times, carts, joints = _demos()
    raw = save_hdf5(Demonstrations([t[:8] for t in times], None, [q[:5 + i] for i, q in enumerate(joints)]), tmp_path / "raw.h5")
    with h5py.File(raw, "r") as f:
        assert [f[n]["q"].shape[0] for n in sorted(f)] == [5, 6, 7] and "x" not in f["demo_000"]


def test_package_paths_and_structured_config():
    path = resolve_path("pkg://jaxhybrid.data.sawyer_pouring/sawyer_kinematic.urdf")
    assert path.is_file()
    assert _error(resolve_path, "pkg://jaxhybrid_nonexistent/x.h5").field == "path"
    omegaconf = pytest.importorskip("omegaconf")
    cfg = omegaconf.OmegaConf.merge(omegaconf.OmegaConf.structured(DemoSource),
                                    {"path": "demos.h5", "num_steps": 200, "keys": {"joints": "states[1:8]"}})
    src = DemoSource.from_dict(cfg)
    assert src == DemoSource(path="demos.h5", num_steps=200, keys={"joints": "states[1:8]"})
    yaml = omegaconf.OmegaConf.create("path: x.h5\ninclude: [p1_d0, p2_d0]\ntime_normalisation: false\n")
    assert DemoSource.from_dict(yaml).include == ("p1_d0", "p2_d0")
