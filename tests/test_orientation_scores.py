"""Tests of jaxhybrid.methods.scores against SciPy ``Rotation`` and NumPy references."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from jaxhybrid.methods import scores as osc
from jaxhybrid.errors import InvalidInputError


def _wxyz(rot: Rotation) -> np.ndarray:
    return np.roll(rot.as_quat(), 1, axis=-1)  # SciPy is x, y, z, w


def _random(n, seed):
    return Rotation.random(n, random_state=seed)


def test_goal_angle_matches_scipy_and_is_sign_blind():
    a, b = _random(20, 0), _random(20, 1)
    want = np.rad2deg((a * b.inv()).magnitude())
    qa, qb = _wxyz(a), _wxyz(b)
    got = jax.vmap(osc.goal_angle_error_deg)(jnp.asarray(qa), jnp.asarray(qb))
    np.testing.assert_allclose(got, want, atol=2e-3)
    flipped = jax.jit(jax.vmap(osc.goal_angle_error_deg))(-jnp.asarray(qa), jnp.asarray(qb))
    np.testing.assert_allclose(flipped, want, atol=2e-3)
    assert float(osc.goal_angle_error_deg(qa[0], -qa[0])) < 1e-2


def test_path_rms_matches_numpy():
    ref = _random(50, 2)
    noise = Rotation.from_rotvec(np.random.default_rng(3).normal(scale=0.2, size=(50, 3)))
    run = noise * ref
    want = np.rad2deg(np.sqrt(np.mean((run * ref.inv()).magnitude() ** 2)))
    q, r = _wxyz(run), _wxyz(ref)
    signs = np.where(np.arange(50) % 3 == 0, -1.0, 1.0)[:, None]  # sign jumps change nothing
    for f in (osc.path_angle_rms_deg, jax.jit(osc.path_angle_rms_deg)):
        np.testing.assert_allclose(float(f(q * signs, r)), want, rtol=1e-4)
    batch = jax.vmap(osc.path_angle_rms_deg)(jnp.stack([q, r]), jnp.stack([r, r]))
    np.testing.assert_allclose(batch, [want, 0.0], atol=2e-2)


@pytest.mark.parametrize("axis", [0, 1, 2])
def test_axis_cone_fraction_matches_scipy(axis):
    ref = _random(1, 4)[0]
    tilt = Rotation.from_rotvec(np.random.default_rng(5).normal(scale=0.25, size=(400, 3)))
    rots = tilt * ref
    hand = rots.as_matrix()[:, :, axis]
    angle = np.rad2deg(np.arccos(np.clip(hand @ ref.as_matrix()[:, axis], -1, 1)))
    want = np.mean(angle <= 15.0)
    assert 0.1 < want < 0.9  # a score that can fail either way
    q = _wxyz(rots) * np.where(np.arange(400) % 2 == 0, 1.0, -1.0)[:, None]
    got = osc.axis_cone_fraction(q, _wxyz(ref), axis=axis, max_deg=15.0)
    np.testing.assert_allclose(float(got), want, atol=1.0 / 400)
    mask = np.arange(400) < 100
    got_mask = jax.jit(osc.axis_cone_fraction, static_argnames="axis")(q, _wxyz(ref), axis, 15.0, mask)
    np.testing.assert_allclose(float(got_mask), np.mean(angle[:100] <= 15.0), atol=1.0 / 100)
    # the cone angle may be traced: one vmap over several cones
    cones = jnp.array([5.0, 15.0, 30.0])
    fracs = jax.vmap(lambda m: osc.axis_cone_fraction(jnp.asarray(q), jnp.asarray(_wxyz(ref)), axis, m))(cones)
    np.testing.assert_allclose(fracs, [np.mean(angle <= c) for c in (5.0, 15.0, 30.0)], atol=2.0 / 400)


def test_rotation_about_the_axis_itself_stays_in_the_cone():
    ref = _random(1, 6)[0]
    spin = Rotation.from_rotvec(np.outer(np.linspace(0, 3.0, 30), [0.0, 0.0, 1.0]))
    q = _wxyz(ref * spin)  # spinning about the hand's own z axis
    assert float(osc.axis_cone_fraction(q, _wxyz(ref), axis=2)) == 1.0
    assert float(osc.axis_cone_fraction(q, _wxyz(ref), axis=0)) < 0.5


def test_reference_from_first_samples_is_the_chordal_mean():
    base = _random(1, 7)[0]
    rots = Rotation.from_rotvec(np.random.default_rng(8).normal(scale=0.1, size=(15, 3))) * base
    first = _wxyz(rots) * np.where(np.arange(15) % 2 == 0, 1.0, -1.0)[:, None]
    demos = np.concatenate([first[:, None], np.tile(_wxyz(base), (15, 5, 1))], axis=1)  # (M, N, 4)
    got = np.asarray(osc.reference_from_first_samples(demos))
    want = _wxyz(rots.mean())  # SciPy's mean is the same chordal L2 (Markley) mean
    assert abs(abs(float(got @ want)) - 1.0) < 1e-5 and got[0] >= 0
    np.testing.assert_allclose(np.asarray(osc.reference_from_first_samples(first)), got, atol=1e-6)


def test_bad_input_is_named():
    q = _wxyz(_random(5, 9))
    with pytest.raises(InvalidInputError) as err:
        osc.path_angle_rms_deg(q[:, :3], q[:, :3])
    assert err.value.field == "quats"
    with pytest.raises(InvalidInputError) as err:
        osc.path_angle_rms_deg(q, q[:4])
    assert err.value.field == "ref_quats"
    with pytest.raises(InvalidInputError) as err:
        osc.goal_angle_error_deg(q[0] * 1.01, q[1])
    assert err.value.field == "quat_final"
    bad = q.copy()
    bad[2, 1] = np.nan
    with pytest.raises(InvalidInputError) as err:
        osc.axis_cone_fraction(bad, q[0])
    assert err.value.field == "quats"
    for kwargs, field in (({"axis": 3}, "axis"), ({"max_deg": -1.0}, "max_deg"), ({"mask": np.ones(4)}, "mask")):
        with pytest.raises(InvalidInputError) as err:
            osc.axis_cone_fraction(q, q[0], **kwargs)
        assert err.value.field == field
    with pytest.raises(InvalidInputError) as err:
        osc.reference_from_first_samples(q[0])
    assert err.value.field == "quats"
