"""Probabilistic pose DMP (jaxhybrid.primitives.qdmp): reproduction, new goals, q vs -q, unit norm, joint GMM, covariance."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from jaxhybrid.primitives import qdmp
from jaxhybrid.primitives import quaternion as qt
from jaxhybrid.primitives.dmp import extract_forcing, make_dmp_params, rollout
from jaxhybrid.errors import InvalidInputError
from jaxhybrid.primitives.pdmp import fit_prob_dmp

NUM_STEPS = 120
TAU = 2.0

# one compile per signature instead of many eager dispatches (the tests stay fast on 2 cores)
_rollout = jax.jit(qdmp.pose_rollout, static_argnames="endpoint_exact")
_mean_rollout = jax.jit(qdmp.mean_pose_rollout, static_argnames="endpoint_exact")
_forcing = jax.jit(qdmp.pose_forcing)


@pytest.fixture
def x64():
    """float64 for the test, restored afterwards."""
    with jax.enable_x64(True):
        yield


def _demos(num=4, seed=0):
    """Smooth pose demos: a curved hand path and a ~70-degree turn with a wobble, varied per demo."""
    rng = np.random.default_rng(seed)
    t = np.linspace(0.0, 1.0, NUM_STEPS)
    s = 10 * t**3 - 15 * t**4 + 6 * t**5
    start_rot = Rotation.from_rotvec([0.1, -0.2, 0.3])
    pos, quats = [], []
    for _ in range(num):
        end = np.array([0.3, -0.2, 0.15]) + rng.normal(scale=0.02, size=3)
        p = s[:, None] * end + np.sin(np.pi * t)[:, None] * np.array([0.0, 0.05, 0.03])
        axis = np.array([0.3, 0.8, -0.5]) + rng.normal(scale=0.1, size=3)
        rv = s[:, None] * axis / np.linalg.norm(axis) * (1.2 + rng.normal(scale=0.1))
        rv = rv + np.sin(2 * np.pi * t)[:, None] * np.array([0.1, 0.0, 0.05])
        rot = Rotation.from_rotvec(rv) * start_rot
        pos.append(p)
        quats.append(rot.as_quat(scalar_first=True))
    return np.array(pos), np.array(quats)


def _params():
    return make_dmp_params(6, tau=TAU, dt=TAU / (NUM_STEPS - 1))


def test_coordinates_against_scipy(x64):
    _, quats = _demos(1)
    coords = qdmp.pose_coordinates(jnp.zeros((1, NUM_STEPS, 3)), jnp.asarray(quats))[0, :, 3:]
    rot = Rotation.from_quat(quats[0], scalar_first=True)
    ref = (rot * rot[-1].inv()).as_rotvec()
    np.testing.assert_allclose(coords, ref, atol=1e-12)
    back = qdmp.orientation_from_coordinates(coords, jnp.asarray(quats[0, -1]))
    np.testing.assert_allclose(qt.quat_angle(back, quats[0]), 0.0, atol=1e-12)


def test_demo_reproduced_with_its_own_forcing(x64):
    pos, quats = _demos(3)
    params = _params()
    for m in range(3):
        f = _forcing(params, jnp.asarray(pos[m]), jnp.asarray(quats[m]))
        path = _rollout(params, f, pos[m, 0], quats[m, 0], pos[m, -1], quats[m, -1], endpoint_exact=False)
        assert float(jnp.max(qt.quat_angle(path.quat, quats[m]))) < 1e-6
        np.testing.assert_allclose(path.position, pos[m], atol=1e-9)
        # the endpoint-exact attractor equals the goal for a demo's own forcing
        exact = _rollout(params, f, pos[m, 0], quats[m, 0], pos[m, -1], quats[m, -1])
        assert float(jnp.max(qt.quat_angle(exact.quat, quats[m]))) < 1e-6


def test_forcing_matches_numpy_reference(x64):
    """The rotational forcing equals an independent NumPy loop on SciPy's rotation vectors."""
    pos, quats = _demos(1)
    params = _params()
    f = np.asarray(_forcing(params, jnp.asarray(pos[0]), jnp.asarray(quats[0])))
    rot = Rotation.from_quat(quats[0], scalar_first=True)
    y = np.concatenate([pos[0], (rot * rot[-1].inv()).as_rotvec()], axis=1)
    dt, tau, kp, kv = TAU / (NUM_STEPS - 1), TAU, 400.0, 40.0
    s = np.exp(-4.0 * np.arange(NUM_STEPS) * dt / tau)
    vel = np.vstack([np.zeros(6), np.diff(y, axis=0) / dt])
    ref = np.zeros_like(y)
    for n in range(1, NUM_STEPS):
        acc = (vel[n] - vel[n - 1]) / dt
        ref[n] = (tau**2 * acc - kp * (y[-1] - y[n - 1]) + tau * kv * vel[n - 1]) / s[n]
    ref[0] = ref[1]
    np.testing.assert_allclose(f, ref, rtol=1e-9, atol=1e-6)


def test_new_goal_orientation_is_reached(x64):
    pos, quats = _demos(4)
    pdmp, info = qdmp.fit_prob_pose_dmp_checked(_params(), pos, quats, 3, quat_order="wxyz")
    assert not bool(info.singular)
    goal_q = (Rotation.from_rotvec([0.4, -0.3, 0.2]) * Rotation.from_quat(quats[0, -1], scalar_first=True))
    goal_q = goal_q.as_quat(scalar_first=True)
    goal_p = pos[0, -1] + np.array([0.05, 0.03, -0.04])
    path = _mean_rollout(pdmp, pos[0, 0], quats[0, 0], goal_p, goal_q)
    assert np.degrees(float(qt.quat_angle(path.quat[-1], goal_q))) < 0.1
    assert float(jnp.linalg.norm(path.position[-1] - goal_p)) < 1e-6
    assert np.degrees(float(qt.quat_angle(path.quat[0], quats[0, 0]))) < 1e-9
    # steps stay small (no flip through the other hemisphere)
    steps = qt.quat_angle(path.quat[1:], path.quat[:-1])
    assert float(jnp.max(steps)) < 0.05


def test_goals_q_and_minus_q_give_the_same_motion(x64):
    pos, quats = _demos(3)
    pdmp, _ = qdmp.fit_prob_pose_dmp_checked(_params(), pos, quats, 3, quat_order="wxyz")
    goal = Rotation.from_rotvec([0.2, 0.5, -0.1]).as_quat(scalar_first=True)
    a = _mean_rollout(pdmp, pos[0, 0], quats[0, 0], pos[0, -1], goal)
    b = _mean_rollout(pdmp, pos[0, 0], quats[0, 0], pos[0, -1], -goal)
    np.testing.assert_allclose(a.quat, b.quat, atol=1e-12)
    np.testing.assert_allclose(a.position, b.position, atol=1e-12)
    c = _mean_rollout(pdmp, pos[0, 0], -quats[0, 0], pos[0, -1], goal)  # start sign flipped too
    np.testing.assert_allclose(qt.quat_angle(a.quat, c.quat), 0.0, atol=1e-7)


def test_state_stays_unit_norm_without_renormalising(x64):
    pos, quats = _demos(3)
    params = make_dmp_params(6, tau=TAU, dt=TAU / (NUM_STEPS - 1))
    pdmp, _ = qdmp.fit_prob_pose_dmp_checked(params, pos, quats, 3, quat_order="wxyz")
    # a long rollout with a large forcing: many exp-map products
    forcing = jnp.tile(pdmp.forcing_mean, (20, 1)) * 3.0
    long_params = params._replace(tau=params.tau * 20)
    path = _rollout(long_params, forcing, pos[0, 0], quats[0, 0], pos[0, -1], quats[1, -1])
    norms = jnp.linalg.norm(path.quat, axis=-1)
    assert float(jnp.max(jnp.abs(norms - 1.0))) < 1e-9


def test_joint_gmm_is_the_position_pdmp_on_pose_coordinates(x64):
    """The fit reuses pdmp.fit_prob_dmp: same result as fitting it on SciPy-computed (x, rotvec) data."""
    pos, quats = _demos(4)
    params = _params()
    pdmp, _ = jax.jit(qdmp.fit_prob_pose_dmp, static_argnums=3)(params, jnp.asarray(pos), jnp.asarray(quats), 3)
    rots = [Rotation.from_quat(q, scalar_first=True) for q in quats]
    data = np.stack([np.concatenate([p, (r * r[-1].inv()).as_rotvec()], axis=1) for p, r in zip(pos, rots)])
    ref, _ = jax.jit(fit_prob_dmp, static_argnums=2)(params, jnp.asarray(data), 3)
    assert pdmp.gmm.means.shape == (3, 7)
    np.testing.assert_allclose(pdmp.gmm.means, ref.gmm.means, rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(pdmp.forcing_cov, ref.forcing_cov, rtol=1e-5, atol=1e-6)
    assert pdmp.forcing_cov.shape == (NUM_STEPS, 6, 6)
    # position-rotation cross-covariance is carried (demos co-vary in both)
    assert float(jnp.max(jnp.abs(pdmp.forcing_cov[:, :3, 3:]))) > 0


def test_path_covariance_matches_monte_carlo(x64):
    pos, quats = _demos(4)
    params = _params()
    pdmp, _ = qdmp.fit_prob_pose_dmp_checked(params, pos, quats, 3, quat_order="wxyz")
    cov = jax.jit(qdmp.pose_path_covariance)(pdmp)
    assert cov.shape == (NUM_STEPS, 6, 6)
    # Monte Carlo: independent per-step forcing samples through the plain Euler rollout
    num = 4000
    chol = jnp.linalg.cholesky(pdmp.forcing_cov + 1e-12 * jnp.eye(6)[None])
    noise = jax.random.normal(jax.random.key(0), (num, NUM_STEPS, 6))
    forcings = pdmp.forcing_mean[None] + jnp.einsum("nij,mnj->mni", chol, noise)
    y0 = jnp.asarray(qdmp.pose_coordinates(jnp.asarray(pos[:1]), jnp.asarray(quats[:1]))[0, 0])
    goal = jnp.zeros(6)
    trajs = jax.jit(jax.vmap(lambda f: rollout(params, y0, goal, f).position))(forcings)
    for n in (30, 60, NUM_STEPS - 1):
        emp = np.cov(np.asarray(trajs[:, n]).T)
        scale = np.sqrt(np.outer(np.diag(emp), np.diag(emp)))
        np.testing.assert_allclose(np.asarray(cov[n]) / scale, emp / scale, atol=0.08)


def test_jit_and_vmap_match_plain():
    pos, quats = _demos(2)
    params = make_dmp_params(6, tau=TAU, dt=TAU / (NUM_STEPS - 1))
    f = _forcing(params, jnp.asarray(pos[0], jnp.float32), jnp.asarray(quats[0], jnp.float32))
    goals = jnp.asarray(quats[:, -1], jnp.float32)
    run = lambda g: qdmp.pose_rollout(params, f, pos[0, 0], quats[0, 0], pos[0, -1], g).quat  # noqa: E731
    plain = np.stack([jax.jit(run)(g) for g in goals])  # one goal at a time, no vmap
    np.testing.assert_allclose(jax.jit(jax.vmap(run))(goals), plain, atol=1e-5)
    assert float(jnp.max(qt.quat_angle(plain[:, -1], goals))) < np.radians(0.1)  # float32 too


def test_bad_pose_demos_name_the_field():
    pos, quats = _demos(2)
    params = _params()
    with pytest.raises(InvalidInputError, match="quats.order"):
        qdmp.fit_prob_pose_dmp_checked(params, pos, quats, 2, quat_order="guess")
    bad = quats.copy()
    bad[0, 5] *= 1.01
    with pytest.raises(InvalidInputError, match="quats: .*not unit length"):
        qdmp.fit_prob_pose_dmp_checked(params, pos, bad, 2, quat_order="wxyz")
    bad = quats.copy()
    bad[1, 3, 2] = np.nan
    with pytest.raises(InvalidInputError, match="quats: .*NaN"):
        qdmp.fit_prob_pose_dmp_checked(params, pos, bad, 2, quat_order="wxyz")
    with pytest.raises(InvalidInputError, match="quats: .*shape"):
        qdmp.fit_prob_pose_dmp_checked(params, pos, quats[:, :-1], 2, quat_order="wxyz")
    with pytest.raises(InvalidInputError, match="params"):
        qdmp.fit_prob_pose_dmp_checked(make_dmp_params(3, tau=TAU, dt=0.01), pos, quats, 2, quat_order="wxyz")
    coarse = Rotation.from_rotvec(np.linspace(0, 1, 4)[:, None] * np.array([0.0, 0.0, 6.0])).as_quat(scalar_first=True)
    with pytest.raises(InvalidInputError, match="quats: demo 0 turns .* degrees between samples 0 and 1"):
        qdmp.fit_prob_pose_dmp_checked(_params(), pos[:1, :4], coarse[None], 1, quat_order="wxyz")


@pytest.mark.parametrize("total_deg", [170.0, 200.0, 300.0])
def test_turns_beyond_180_degrees_are_lifted_and_reproduced(x64, total_deg):
    """A demo turning the hand by more than pi: its coordinates are lifted continuously (no jump at
    the cut locus of log), both charts, and its own forcing reproduces it."""
    t = np.linspace(0.0, 1.0, NUM_STEPS)
    axis = np.array([0.3, -0.2, 0.93]) / np.linalg.norm([0.3, -0.2, 0.93])
    angles = np.radians(total_deg) * (10 * t**3 - 15 * t**4 + 6 * t**5)
    rot0 = Rotation.from_rotvec([0.2, 0.1, -0.3])
    quats = (Rotation.from_rotvec(angles[:, None] * axis) * rot0).as_quat(scalar_first=True)  # world-frame turn
    pos = 0.1 * np.stack([t, t**2, np.sin(t)], axis=-1)
    params = _params()
    for coords in (qdmp.pose_coordinates(jnp.asarray(pos[None]), jnp.asarray(quats[None]))[0],
                   qdmp.pose_coordinates_at(jnp.asarray(pos[None]), jnp.asarray(quats[None]), jnp.asarray(quats[0]))[0]):
        rot = np.asarray(coords[:, 3:])
        assert np.max(np.linalg.norm(np.diff(rot, axis=0), axis=-1)) < 0.2  # continuous (a 2 pi jump would be ~6)
        span = np.linalg.norm(rot[0] - rot[-1])
        np.testing.assert_allclose(span, np.radians(total_deg), rtol=1e-9)  # the whole turn, not 360 - it
    # reproduction with its own forcing (goal chart), from the lifted start
    f = qdmp.pose_forcing(params, jnp.asarray(pos), jnp.asarray(quats))
    y0 = qdmp.pose_coordinates(jnp.asarray(pos[None]), jnp.asarray(quats[None]))[0, 0, 3:]
    path = qdmp.pose_rollout(params, f, pos[0], quats[0], pos[-1], quats[-1], endpoint_exact=False, start_tangent_near=y0)
    err = np.asarray(qt.quat_angle(path.quat, jnp.asarray(quats)))
    assert np.max(err) < 1e-6
    # without the hint the principal branch turns the other way round for turns beyond 180 degrees
    plain = qdmp.pose_rollout(params, f, pos[0], quats[0], pos[-1], quats[-1], endpoint_exact=False)
    worst = float(np.max(np.asarray(qt.quat_angle(plain.quat, jnp.asarray(quats)))))
    assert (worst < 1e-6) == (total_deg < 180.0)


def test_lift_rotvec_keeps_the_rotation_and_picks_the_nearest_branch(x64):
    rng = np.random.default_rng(3)
    v = Rotation.from_quat(rng.normal(size=(50, 4))).as_rotvec()
    near = rng.normal(size=(50, 3)) * 4.0
    lifted = np.asarray(qt.lift_rotvec(jnp.asarray(v), jnp.asarray(near)))
    # same rotation (SciPy), and no other branch (theta + 2 pi k) u is closer to `near`
    np.testing.assert_allclose(Rotation.from_rotvec(np.array(lifted)).as_matrix(), Rotation.from_rotvec(v).as_matrix(), atol=1e-9)
    u = v / np.linalg.norm(v, axis=-1, keepdims=True)
    th = np.linalg.norm(v, axis=-1)
    for k in range(-3, 4):
        other = (th + 2 * np.pi * k)[:, None] * u
        assert np.all(np.linalg.norm(lifted - near, axis=-1) <= np.linalg.norm(other - near, axis=-1) + 1e-9)


def test_xyzw_order_is_converted_and_sign_flips_are_tolerated(x64):
    pos, quats = _demos(3)
    flipped = quats * np.where(np.arange(NUM_STEPS) % 7 == 3, -1.0, 1.0)[None, :, None]
    xyzw = flipped[..., [1, 2, 3, 0]]
    a, _ = qdmp.fit_prob_pose_dmp_checked(_params(), pos, quats, 2, quat_order="wxyz")
    b, _ = qdmp.fit_prob_pose_dmp_checked(_params(), pos, xyzw, 2, quat_order="xyzw")
    np.testing.assert_allclose(a.forcing_mean, b.forcing_mean, rtol=1e-9, atol=1e-9)
