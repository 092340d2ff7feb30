"""Demonstrations with orientations and flags: slerp resampling (SciPy ``Slerp``), the stated
component order, validation naming field and demo, npz / CSV / HDF5 readers, the COMAN teacher's
hand orientation (MuJoCo C), position-only demos unchanged."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation, Slerp

from jaxhybrid.demos.demonstrations import continuous_signs, make_demonstrations, resample_quats
from jaxhybrid.demos.loading import DemoSource, load_demos
from jaxhybrid.errors import InvalidInputError


def _demo(n, seed, t_end=2.0):
    """Ragged time stamps, positions, joints and a smoothly turning orientation (SciPy, xyzw)."""
    rng = np.random.default_rng(seed)
    t = np.sort(np.concatenate([[0.0, t_end], rng.uniform(0, t_end, n - 2)]))
    rot = Rotation.from_rotvec(np.outer(np.sin(t), [0.4, -0.9, 1.3]) + rng.normal(scale=0.3, size=3))
    return t, rng.normal(size=(n, 3)), rng.normal(size=(n, 2)), rot


def _set(sizes=(40, 55)):
    demos = [_demo(n, i, 2.0 + i) for i, n in enumerate(sizes)]
    flags = [np.sin(7 * d[0]) > 0 for d in demos]
    return demos, flags


def _wxyz(rot):
    return np.roll(rot.as_quat(), 1, axis=-1)


def _angle_deg(a_wxyz, b_wxyz):
    ra, rb = (Rotation.from_quat(np.roll(q, -1, axis=-1)) for q in (a_wxyz, b_wxyz))
    return np.rad2deg((ra * rb.inv()).magnitude())


def test_make_demonstrations_slerps_and_stores_wxyz():
    demos, flags = _set()
    xyzw = [d[3].as_quat() * np.where(np.arange(len(d[0])) % 5 == 0, -1.0, 1.0)[:, None] for d in demos]  # sign jumps
    out = make_demonstrations([d[0] for d in demos], [d[1] for d in demos], [d[2] for d in demos], num_steps=30,
                              quats=xyzw, quat_order="xyzw", flags={"upright": flags})
    assert out.quats.shape == (2, 30, 4) and out.flags["upright"].shape == (2, 30) and out.flags["upright"].dtype == bool
    np.testing.assert_allclose(np.linalg.norm(out.quats, axis=-1), 1.0, atol=1e-12)
    assert np.all(np.sum(out.quats[:, 1:] * out.quats[:, :-1], axis=-1) > 0)  # continuous
    for i, (t, _, _, rot) in enumerate(demos):
        want = Slerp(t, rot)(out.time[i])
        assert _angle_deg(out.quats[i], _wxyz(want)).max() < 1e-6
        # a linear blend of quaternions would differ (the test can fail)
        lin = np.stack([np.interp(out.time[i], t, _wxyz(rot)[:, j]) for j in range(4)], -1)
        assert _angle_deg(lin / np.linalg.norm(lin, axis=-1, keepdims=True), _wxyz(want)).max() > 1e-4
        nearest = np.abs(out.time[i][:, None] - t[None]).argmin(1)
        np.testing.assert_array_equal(out.flags["upright"][i], flags[i][nearest])
    assert np.all(out.quats[:, 0] @ np.eye(4)[0] != 0)
    same = make_demonstrations([d[0] for d in demos], [d[1] for d in demos], [d[2] for d in demos], num_steps=30)
    assert same.quats is None and same.flags is None
    np.testing.assert_array_equal(same.joints, out.joints)
    np.testing.assert_array_equal(same.cartesian, out.cartesian)
    picked = out.take([1])
    np.testing.assert_array_equal(picked.quats[0], out.quats[1])
    np.testing.assert_array_equal(picked.flags["upright"][0], out.flags["upright"][1])


def test_resample_quats_and_continuous_signs_match_references():
    import jax.numpy as jnp

    from jaxhybrid.primitives.quaternion import make_continuous

    t, _, _, rot = _demo(25, 7)
    signs = np.where(np.random.default_rng(1).random(25) < 0.4, -1.0, 1.0)[:, None]
    q = _wxyz(rot) * signs
    np.testing.assert_allclose(continuous_signs(q), np.asarray(make_continuous(jnp.asarray(q))), atol=1e-6)
    nt, nq = resample_quats(t, q, 11, "wxyz")
    assert _angle_deg(nq, _wxyz(Slerp(t, rot)(nt))).max() < 1e-6
    with pytest.raises(InvalidInputError) as err:
        resample_quats(t, q, 11, None)
    assert err.value.field == "quats.order"


def test_order_is_required_and_values_are_checked_per_demo():
    demos, _ = _set()
    args = ([d[0] for d in demos], [d[1] for d in demos], [d[2] for d in demos])
    good = [d[3].as_quat() for d in demos]
    with pytest.raises(InvalidInputError) as err:
        make_demonstrations(*args, quats=good)
    assert err.value.field == "quat_order"
    with pytest.raises(InvalidInputError) as err:
        make_demonstrations(*args, quats=good, quat_order="zyxw")
    assert err.value.field == "quat_order"
    cases = {
        "unit": lambda q: q * (1 + 1e-5),
        "NaN": lambda q: np.where(np.arange(q.size).reshape(q.shape) == 9, np.nan, q),
        "size": lambda q: q[:, :3],
        "samples": lambda q: q[:-1],
    }
    for what, bad in cases.items():
        quats = [good[0], bad(good[1])]
        with pytest.raises(InvalidInputError) as err:
            make_demonstrations(*args, quats=quats, quat_order="xyzw")
        assert err.value.field == "quats[1]" and "demo 1" in str(err.value), what
    with pytest.raises(InvalidInputError) as err:
        make_demonstrations(*args, flags={"upright": [np.ones(40), np.ones(3)]})
    assert err.value.field == "flags.upright"


def _write_all_formats(folder, demos, flags):
    """The same demos as HDF5 (xyzw, bool flag), per-demo npz and CSV (wxyz columns, float flag)."""
    import h5py

    with h5py.File(folder / "d.h5", "w") as f:
        for i, (t, x, q, rot) in enumerate(demos):
            g = f.create_group(f"demo_{i}")
            g["t"], g["q"], g["x"], g["quat_xyzw"] = t, q, x, rot.as_quat()
            g["constraints"] = np.stack([flags[i], ~flags[i]], 1)
    arrays = {}
    for i, (t, x, q, rot) in enumerate(demos):
        arrays |= {f"time_{i}": t, f"cartesian_{i}": x, f"joints_{i}": q, f"rot_{i}": rot.as_quat(), f"up_{i}": flags[i]}
    np.savez(folder / "d.npz", **arrays)
    (folder / "csv").mkdir()
    for i, (t, x, q, rot) in enumerate(demos):
        rows = np.column_stack([t, x, q, _wxyz(rot), flags[i].astype(float)])
        np.savetxt(folder / "csv" / f"demo_{i}.csv", rows, delimiter=",", comments="", fmt="%.17g",
                   header="t,x,y,z,q0,q1,qw,qx,qy,qz,upright")


def test_every_format_loads_the_same_orientations_and_flags(tmp_path):
    demos, flags = _set()
    _write_all_formats(tmp_path, demos, flags)
    common = dict(num_steps=30, time_normalisation=True)
    h5 = load_demos(DemoSource(path=str(tmp_path / "d.h5"), keys={"quats": "quat_xyzw"}, quat_order="xyzw",
                               flag_keys={"upright": "constraints[0]"}, **common))
    npz = load_demos(DemoSource(path=str(tmp_path / "d.npz"), keys={"quats": "rot"}, quat_order="xyzw",
                                flag_keys={"upright": "up"}, **common))
    csv = load_demos(DemoSource(path=str(tmp_path / "csv"), keys={"quats": "qw,qx,qy,qz"}, quat_order="wxyz",
                                flag_keys={"upright": "upright"}, **common))
    assert csv.cartesian.shape == (2, 30, 3)  # orientation and flag columns are not Cartesian
    for d in (npz, csv):
        np.testing.assert_allclose(d.quats, h5.quats, atol=1e-12)
        np.testing.assert_allclose(d.joints, h5.joints, atol=1e-12)
    assert h5.flags["upright"].dtype == bool and npz.flags["upright"].dtype == bool
    np.testing.assert_array_equal(npz.flags["upright"], h5.flags["upright"])
    assert csv.flags["upright"].dtype == np.float64  # CSV flags are floats, interpolated linearly
    for i, (t, _, _, rot) in enumerate(demos):
        u = t / t[-1]
        want = Slerp(u, rot)(np.linspace(0, 1, 30))
        assert _angle_deg(h5.quats[i], _wxyz(want)).max() < 1e-6
        np.testing.assert_allclose(csv.flags["upright"][i], np.interp(np.linspace(0, 1, 30), u, flags[i].astype(float)))
    raw = load_demos(DemoSource(path=str(tmp_path / "d.h5"), include=("demo_0",), keys={"quats": "quat_xyzw"},
                                quat_order="xyzw"))
    np.testing.assert_allclose(raw.quats[0], continuous_signs(_wxyz(demos[0][3])), atol=1e-15)
    plain = load_demos(DemoSource(path=str(tmp_path / "d.h5"), **common))
    assert plain.quats is None and plain.flags is None
    np.testing.assert_array_equal(plain.joints, h5.joints)
    np.testing.assert_array_equal(plain.time, h5.time)


def test_file_errors_name_the_setting_and_the_demo(tmp_path):
    import h5py

    demos, flags = _set()
    _write_all_formats(tmp_path, demos, flags)
    path = str(tmp_path / "d.h5")
    with pytest.raises(InvalidInputError) as err:
        load_demos(DemoSource(path=path, keys={"quats": "quat_xyzw"}))
    assert err.value.field == "quat_order" and "never guessed" in str(err.value)
    with pytest.raises(InvalidInputError) as err:
        load_demos(DemoSource(path=path, keys={"quats": "quat_xyzw"}, quat_order="XYZW"))
    assert err.value.field == "quat_order"
    with pytest.raises(InvalidInputError) as err:
        load_demos(DemoSource(path=path, keys={"quats": "nope"}, quat_order="xyzw"))
    assert err.value.field == "keys.quats" and "quat_xyzw" in str(err.value)
    with pytest.raises(InvalidInputError) as err:
        load_demos(DemoSource(path=path, keys={"quats": "quat_xyzw[0:3]"}, quat_order="xyzw"))
    assert err.value.field == "keys.quats" and "'demo_0'" in str(err.value)
    with pytest.raises(InvalidInputError) as err:
        load_demos(DemoSource(path=path, flag_keys={"upright": "constraints"}, num_steps=10))
    assert err.value.field == "flag_keys.upright"
    with h5py.File(path, "a") as f:
        f["demo_1/quat_xyzw"][3] *= 1.001
        q = f["demo_0/quat_xyzw"][()]
        q[5] = np.nan
        f["demo_0/bad"] = q
        f["demo_1/bad"] = demos[1][3].as_quat()
    with pytest.raises(InvalidInputError) as err:
        load_demos(DemoSource(path=path, keys={"quats": "quat_xyzw"}, quat_order="xyzw", num_steps=10))
    assert err.value.field == "keys.quats" and "'demo_1'" in str(err.value) and "unit" in str(err.value)
    with pytest.raises(InvalidInputError) as err:
        load_demos(DemoSource(path=path, keys={"quats": "bad"}, quat_order="xyzw", num_steps=10))
    assert err.value.field == "keys.quats" and "'demo_0'" in str(err.value) and "NaN" in str(err.value)
    with pytest.raises(InvalidInputError) as err:
        DemoSource.from_dict({"path": path, "flag_key": {}})
    assert err.value.field == "demos.flag_key"


def test_coman_teacher_demos_carry_the_hand_orientation():
    from jaxhybrid.demos.demonstrations import make_demonstrations as make
    from jaxhybrid.paper.coman import coman
    from jaxhybrid.paper.teacher import coman_teacher, teacher_demos
    from jaxhybrid.kinematics.pose import reference_pose_and_jacobian

    robot = coman()
    teacher = coman_teacher(robot, "handshake", num_steps=60)
    demos, goals = teacher_demos(robot, teacher, [0.25, -0.2, 0.15], 2, seed=1)
    t, x, q, g = teacher.demonstrations([0.25, -0.2, 0.15], 2, seed=1)
    old = make(list(t), list(x), list(q))  # what the paper pipeline builds: unchanged, bit for bit
    for name in ("time", "cartesian", "joints", "durations"):
        np.testing.assert_array_equal(getattr(demos, name), getattr(old, name))
    np.testing.assert_array_equal(goals, g)
    assert demos.names == ("teacher0", "teacher1") and demos.quats.shape == (2, 60, 4)
    assert np.all(np.sum(demos.quats[:, 1:] * demos.quats[:, :-1], axis=-1) > 0)
    for m in range(2):
        for n in (0, 25, 59):
            _, mat, _ = reference_pose_and_jacobian(robot, demos.joints[m, n])  # MuJoCo C site_xmat
            assert _angle_deg(demos.quats[m, n], _wxyz(Rotation.from_matrix(mat)))[()] < 1e-3
    assert _angle_deg(demos.quats[0, 0], demos.quats[0, -1]) > 5.0  # the hand turns: a real signal
    plain, _ = teacher_demos(robot, teacher, [0.25, -0.2, 0.15], 2, seed=1, orientation=False)
    assert plain.quats is None


def test_npz_round_trip_keeps_orientations_and_flags(tmp_path):
    from jaxhybrid.demos.loading import load_npz, save_npz

    demos, flags = _set()
    d = make_demonstrations([x[0] for x in demos], [x[1] for x in demos], [x[2] for x in demos], 30,
                            quats=[x[3].as_quat() for x in demos], quat_order="xyzw", flags={"held": flags})
    back = load_npz(save_npz(d, tmp_path / "pose.npz"))
    np.testing.assert_array_equal(back.quats, d.quats)
    assert back.flags.keys() == {"held"}
    np.testing.assert_array_equal(back.flags["held"], d.flags["held"])
    np.testing.assert_array_equal(back.joints, d.joints)
    plain = load_npz(save_npz(d._replace(quats=None, flags=None), tmp_path / "plain.npz"))
    assert plain.quats is None and plain.flags is None
