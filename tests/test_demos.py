"""Tests of jaxhybrid.demos.demonstrations: resampling, file round trips, input errors, and load_demos's time base
(time normalisation checked against NumPy interpolation on the demos' own time stamps)."""

import warnings

import numpy as np
import pytest

from jaxhybrid.demos.demonstrations import Demonstrations, make_demonstrations, resample
from jaxhybrid.demos.loading import DemoSource, load_csv, load_demos, load_npz, save_csv, save_hdf5, save_npz
from jaxhybrid.errors import InvalidInputError


def _ragged():
    rng = np.random.default_rng(0)
    times = [np.linspace(0.0, 1.0, 20), np.linspace(2.0, 4.0, 35) ** 1.0]
    cart = [rng.normal(size=(20, 3)), rng.normal(size=(35, 3))]
    joints = [rng.normal(size=(20, 7)), rng.normal(size=(35, 7))]
    return times, cart, joints


def test_resample_linear():
    t = np.array([0.0, 1.0, 3.0])
    v = np.stack([2 * t + 1, -t], 1)
    nt, nv = resample(t, v, 7)
    np.testing.assert_allclose(nt, np.linspace(0, 3, 7))
    np.testing.assert_allclose(nv, np.stack([2 * nt + 1, -nt], 1), atol=1e-12)
    nt1, nv1 = resample(t, np.sin(t), 4)
    assert nv1.shape == (4,) and nv1[0] == np.sin(0.0) and np.isclose(nv1[-1], np.sin(3.0))


def test_make_demonstrations_resamples_each_on_its_own_time():
    times, cart, joints = _ragged()
    d = make_demonstrations(times, cart, joints, num_steps=50)
    assert d.time.shape == (2, 50) and d.cartesian.shape == (2, 50, 3) and d.joints.shape == (2, 50, 7)
    np.testing.assert_allclose(d.time[1, [0, -1]], [2.0, 4.0])
    for i in range(2):
        np.testing.assert_allclose(d.cartesian[i, [0, -1]], cart[i][[0, -1]])
        np.testing.assert_allclose(d.joints[i, 10], [np.interp(d.time[i, 10], times[i], joints[i][:, j]) for j in range(7)])
    same = make_demonstrations(np.stack([times[0]] * 2), np.stack([cart[0]] * 2), np.stack([joints[0]] * 2))
    assert same.time.shape == (2, 20)
    np.testing.assert_array_equal(same.cartesian[1], cart[0])


def test_npz_round_trip(tmp_path):
    d = make_demonstrations(*_ragged(), num_steps=30)
    save_npz(d, tmp_path / "demos.npz")
    back = load_npz(tmp_path / "demos.npz")
    for a, b in zip(d, back):
        np.testing.assert_array_equal(a, b)
    times, cart, joints = _ragged()
    arrays = {}
    for i in range(2):
        arrays.update({f"time_{i}": times[i], f"cartesian_{i}": cart[i], f"joints_{i}": joints[i]})
    np.savez(tmp_path / "ragged.npz", **arrays)
    ragged = load_npz(tmp_path / "ragged.npz", num_steps=30)
    np.testing.assert_allclose(ragged.joints, d.joints)
    with pytest.raises(InvalidInputError, match="num_steps"):
        load_npz(tmp_path / "ragged.npz")
    np.savez(tmp_path / "bad.npz", foo=np.zeros(3))
    with pytest.raises(InvalidInputError, match="path"):
        load_npz(tmp_path / "bad.npz")


def test_csv_round_trip(tmp_path):
    d = make_demonstrations(*_ragged(), num_steps=25)
    paths = save_csv(d, tmp_path)
    back = load_csv(paths)
    for a, b in zip(d, back):
        np.testing.assert_array_equal(a, b)
    # hand-written file with named Cartesian columns and shuffled joint columns
    (tmp_path / "hand.csv").write_text("t, x, y, z, q1, q0\n0,1,2,3,11,10\n0.5,1,2,3,11,10\n1,4,5,6,21,20\n")
    h = load_csv([tmp_path / "hand.csv"])
    np.testing.assert_array_equal(h.joints[0, :, 0], [10, 10, 20])
    np.testing.assert_array_equal(h.cartesian[0, -1], [4, 5, 6])
    (tmp_path / "nohdr.csv").write_text("a,b\n1,2\n")
    with pytest.raises(InvalidInputError) as exc:
        load_csv([tmp_path / "hand.csv", tmp_path / "nohdr.csv"])
    assert exc.value.field == "paths[1]"


def _field_of(fn, *args, **kwargs):
    with pytest.raises(InvalidInputError) as exc:
        fn(*args, **kwargs)
    assert str(exc.value).startswith(exc.value.field)
    return exc.value.field


def test_bad_inputs_name_their_field():
    times, cart, joints = _ragged()
    nan_cart = [cart[0].copy(), cart[1]]
    nan_cart[0][3, 1] = np.inf
    back_time = [times[0].copy(), times[1]]
    back_time[0][5] = back_time[0][4]
    assert _field_of(make_demonstrations, times, cart, joints) == "num_steps"  # ragged
    assert _field_of(make_demonstrations, times, nan_cart, joints, num_steps=10) == "cartesian[0]"
    assert _field_of(make_demonstrations, back_time, cart, joints, num_steps=10) == "times[0]"
    assert _field_of(make_demonstrations, times, cart[:1], joints, num_steps=10) == "cartesian"
    assert _field_of(make_demonstrations, times, cart, joints[:1], num_steps=10) == "joints"
    assert _field_of(make_demonstrations, times, cart, [joints[0], joints[1][:-1]], num_steps=10) == "joints[1]"
    assert _field_of(make_demonstrations, times, [cart[0], cart[1][:, :2]], joints, num_steps=10) == "cartesian[1]"
    short = ([t[:2] for t in times], [c[:2] for c in cart], [q[:2] for q in joints])
    assert _field_of(make_demonstrations, *short, num_steps=10) == "times[0]"
    assert _field_of(make_demonstrations, times, cart, joints, num_steps=2) == "num_steps"
    assert _field_of(make_demonstrations, [], [], []) == "times"
    assert _field_of(resample, [0.0, 1.0, 0.5], [1.0, 2.0, 3.0], 5) == "time"
    assert _field_of(resample, [0.0, 1.0, 2.0], [1.0, 2.0], 5) == "values"
    assert _field_of(resample, [0.0, 1.0, 2.0], [1.0, np.nan, 2.0], 5) == "values"
    assert _field_of(load_npz, "/nonexistent/file.npz") == "path"


# ---------------------------------------------------------------------------------------------
# Demonstrations fields, DemoSource and load_demos: time base, resampling, normalisation


def test_demonstrations_positional_construction_keeps_working():
    d = Demonstrations(np.zeros((2, 4)), np.zeros((2, 4, 3)), np.zeros((2, 4, 7)))
    assert d.names == () and d.durations is None
    assert d._fields[:3] == ("time", "cartesian", "joints")
    t, c, q, *_ = d
    assert t.shape == (2, 4)
    d2 = make_demonstrations(*_ragged(), num_steps=9, names=["a", "b"])
    assert d2.names == ("a", "b")
    np.testing.assert_allclose(d2.durations, [1.0, 2.0])
    assert make_demonstrations(*_ragged(), num_steps=9).names == ("demo_000", "demo_001")
    assert _field_of(make_demonstrations, *_ragged(), num_steps=9, names=["a", "a"]) == "names"
    sub = d2.take([1])
    assert sub.names == ("b",) and sub.num_demos == 1
    np.testing.assert_array_equal(sub.joints[0], d2.joints[1])
    np.testing.assert_array_equal(d2.take(["b", "a"]).durations, d2.durations[::-1])
    assert _field_of(d2.take, [2]) == "indices" and _field_of(d2.take, ["c"]) == "indices"
    src = DemoSource(path="a.h5", keys={"joints": "q"})
    assert hash(src) == hash(DemoSource(path="a.h5", keys={"joints": "q"})) and src != src.replace(path="b.h5")


def _jittered(rng, duration, n, d=3):
    """Time stamps with jitter and one gap, plus smooth joint values, starting at an offset."""
    dt = np.full(n - 1, duration / (n - 1)) * rng.uniform(0.5, 1.5, n - 1)
    dt[n // 3] *= 8  # a gap
    t = 100.0 + np.concatenate([[0.0], np.cumsum(dt)])
    t = 100.0 + (t - 100.0) * duration / (t[-1] - 100.0)
    q = np.stack([np.sin((j + 1) * (t - 100.0) / duration) for j in range(d)], 1)
    return t, q


def _write_set(tmp_path, durations, lengths, seed=0, name="set.h5"):
    rng = np.random.default_rng(seed)
    times, joints = zip(*(_jittered(rng, T, n) for T, n in zip(durations, lengths)))
    carts = [np.concatenate([q, q[:, :1] ** 2], 1) for q in joints]
    path = tmp_path / name
    # write with h5py directly (independent of save_hdf5)
    import h5py

    with h5py.File(path, "w") as f:
        for i, (t, q, x) in enumerate(zip(times, joints, carts)):
            g = f.create_group(f"demo_{i + 1}")
            g["t"], g["q"], g["x"] = t, q, x
    return path, times, joints, carts


def test_load_demos_normalises_time_against_numpy_interpolation(tmp_path):
    durations = [4.0, 6.0, 5.0]
    path, times, joints, carts = _write_set(tmp_path, durations, [80, 140, 101])
    n = 57
    demos = load_demos(DemoSource(path=str(path), num_steps=n))
    assert demos.names == ("demo_1", "demo_2", "demo_3")
    np.testing.assert_allclose(demos.durations, durations, rtol=1e-12)
    mean = np.mean(durations)
    for i in range(3):
        np.testing.assert_allclose(demos.time[i], np.linspace(0.0, mean, n), rtol=0, atol=1e-12)
        # reference: the demo's own stamps, mapped linearly onto [0, 1], sampled at n equal steps
        t = times[i]
        query = t[0] + np.linspace(0.0, 1.0, n) * (t[-1] - t[0])
        ref_q = np.stack([np.interp(query, t, joints[i][:, j]) for j in range(3)], 1)
        ref_x = np.stack([np.interp(query, t, carts[i][:, j]) for j in range(4)], 1)
        np.testing.assert_allclose(demos.joints[i], ref_q, atol=1e-12)
        np.testing.assert_allclose(demos.cartesian[i], ref_x, atol=1e-12)
    fixed = load_demos(DemoSource(path=str(path), num_steps=n, duration=7.0))
    np.testing.assert_allclose(fixed.time[:, -1], 7.0)
    np.testing.assert_array_equal(fixed.joints, demos.joints)


def test_load_demos_normalisation_auto_off_and_warning(tmp_path):
    path, times, _, _ = _write_set(tmp_path, [5.0, 5.02], [60, 70])  # 0.4 % apart: auto = off
    d = load_demos(DemoSource(path=str(path), num_steps=20))
    np.testing.assert_allclose(d.time[:, -1], [5.0, 5.02], rtol=1e-12)
    np.testing.assert_allclose(d.time[:, 0], 0.0)
    on = load_demos(DemoSource(path=str(path), num_steps=20, time_normalisation=True))
    np.testing.assert_allclose(on.time[:, -1], 5.01, rtol=1e-12)
    onto = load_demos(DemoSource(path=str(path), num_steps=20, duration=3.0))  # duration set: auto = on
    np.testing.assert_allclose(onto.time[:, -1], 3.0, rtol=1e-12)
    np.testing.assert_array_equal(onto.joints, on.joints)
    path2, *_ = _write_set(tmp_path, [4.0, 6.0], [60, 70], name="long.h5")  # 50 % apart
    with pytest.warns(UserWarning, match="time normalisation is off"):
        off = load_demos(DemoSource(path=str(path2), num_steps=20, time_normalisation=False))
    np.testing.assert_allclose(off.time[:, -1], [4.0, 6.0], rtol=1e-12)
    path3, *_ = _write_set(tmp_path, [5.0, 5.5], [60, 70], name="ten.h5")  # 10 % apart: no warning
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        load_demos(DemoSource(path=str(path3), num_steps=20, time_normalisation="false"))
        load_demos(DemoSource(path=str(path2), num_steps=20))  # auto: on, no warning


def test_load_demos_keeps_recorded_samples_without_num_steps(tmp_path):
    path, times, joints, _ = _write_set(tmp_path, [3.0, 3.0], [50, 50])
    d = load_demos(DemoSource(path=str(path), time_normalisation=False))
    for i in range(2):
        np.testing.assert_array_equal(d.time[i], times[i] - times[i][0])
        np.testing.assert_array_equal(d.joints[i], joints[i])
    path2, *_ = _write_set(tmp_path, [3.0, 4.0], [50, 60], name="b.h5")
    with pytest.raises(InvalidInputError, match="num_steps") as exc:
        load_demos(DemoSource(path=str(path2)))
    assert exc.value.field == "num_steps"


def test_load_demos_uses_dt_without_time_key(tmp_path):
    path = tmp_path / "nodt.h5"
    d0 = make_demonstrations(np.stack([np.linspace(0, 1, 11)] * 2), np.zeros((2, 11, 3)),
                             np.random.default_rng(1).normal(size=(2, 11, 2)))
    save_hdf5(d0, path)
    d = load_demos(DemoSource(path=str(path), keys={"time": ""}, dt=0.25))
    np.testing.assert_allclose(d.time[0], 0.25 * np.arange(11))
    with pytest.raises(InvalidInputError) as exc:
        load_demos(DemoSource(path=str(path), keys={"time": ""}))
    assert exc.value.field == "keys.time" and str(path) in str(exc.value)


def test_joint_only_file_defaults_to_fk_and_says_so(tmp_path, caplog):
    """A file with joints and time only: with the robot, the Cartesian path is its FK (logged);
    without it, the error names the fix."""
    import logging

    import jaxhybrid as jh
    from jaxhybrid.demos.loading import DemoSource, load_demos

    robot = jh.planar_arm(3)
    t = np.linspace(0.0, 1.0, 30)
    q = np.stack([robot.q_start + np.outer(np.sin(t), [0.2, -0.1, 0.1 * k]) for k in range(3)])
    np.savez(tmp_path / "joints.npz", joints=q, time=np.broadcast_to(t, (3, 30)))
    with caplog.at_level(logging.WARNING, logger="jaxhybrid.demos.demonstrations"):
        demos = load_demos(DemoSource(path=str(tmp_path / "joints.npz"), num_steps=30), robot)
    assert "using cartesian=fk" in caplog.text
    want = np.stack([[robot.reference_fk_and_jacobian(qi)[0] for qi in demo] for demo in demos.joints])
    np.testing.assert_allclose(demos.cartesian, want, atol=1e-9)
    with pytest.raises(InvalidInputError, match="demos.cartesian=fk"):
        load_demos(DemoSource(path=str(tmp_path / "joints.npz"), num_steps=30))
