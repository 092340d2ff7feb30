"""Tests of jaxhybrid.demos: resampling, file round trips and input errors."""

import numpy as np
import pytest

from jaxhybrid.demos import load_csv, load_npz, make_demonstrations, resample, save_csv, save_npz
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
