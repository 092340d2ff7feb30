"""Issue 10, remaining cases: the ``reached`` flag and limit report for an unreachable goal, identical
demos and empty GMM components reported at fit time, and the IK of a planar arm in a tilted plane."""

import warnings

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxhybrid as jh
from jaxhybrid.methods import hybrid
from jaxhybrid.kinematics import ik
from jaxhybrid.demos.demonstrations import find_duplicate_demos
from jaxhybrid.errors import (ConvergenceWarning, DataWarning, EmptyComponentWarning, GoalNotReachedWarning,
                              InvalidInputError, ModelWarning)
from jaxhybrid.kinematics.nullspace import ConstantVelocity
from jaxhybrid.kinematics.pallas import ik_pass_batch_pallas
from jaxhybrid.kinematics.robot import load_robot, planar_arm, planar_xml

SETTINGS = jh.MethodSettings(num_updates=3, num_rollouts=4)


def _demos(robot, num=3, n=40, copies=()):
    """Planar-arm demos; ``copies``: (i, j, eps) makes demo j a copy of demo i plus eps."""
    ts, xs, qs = [], [], []
    for k in range(num):
        t = np.linspace(0.0, 2.0, n)
        q = robot.q_start + np.outer(np.sin(0.25 * np.pi * t), [0.3 + 0.05 * k, -0.25 + 0.03 * k, 0.15])
        ts.append(t), qs.append(q)
    for i, j, eps in copies:
        qs[j] = qs[i] + eps
    xs = [np.stack([robot.reference_fk_and_jacobian(qi)[0] for qi in q]) for q in qs]
    return jh.make_demonstrations(ts, xs, qs)


@pytest.fixture(scope="module")
def planar_policy():
    robot = planar_arm(3)
    demos = _demos(robot)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)  # 40 samples: EM on 2 states may stop early
        policy = jh.HybridPolicy.fit(demos, robot, num_components=2, settings=SETTINGS)
    return robot, demos, policy


# ------------------------------------------------------------------ unreachable goal: reached flag, limits


def test_unreachable_goal_is_flagged_warned_and_reports_the_limit_violation(planar_policy):
    robot, demos, held = planar_policy
    far = np.array([3.0, 0.0, 0.0])  # the arm is 1 m long
    # by default the executed IK keeps the limits: flagged, nothing beyond them
    with pytest.warns(GoalNotReachedWarning, match=r"not reached by method 'theta0'"):
        kept = held.adapt(far, method="theta0")
    assert not bool(kept.reached) and float(kept.limit_violation) == 0.0 and int(kept.num_beyond_limits) == 0
    # eq. 6 as published (enforce_limits=False): the excursion is reported
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        policy = jh.HybridPolicy.fit(demos, robot, config=jh.HybridConfig(num_components=2, enforce_limits=False),
                                     settings=SETTINGS)
    with pytest.warns(GoalNotReachedWarning, match=r"goal 0 \[3\.0, 0\.0, 0\.0\] not reached by method 'theta0': "
                                                   r"the hand ends \d+\.\d+ mm from it") as record:
        res = policy.adapt(far, method="theta0")
    assert res.reached.dtype == bool and not bool(res.reached)
    assert np.all(np.isfinite(res.q)) and float(res.goal_error) > 1.5
    # the joint excursion is reported, not silent: recompute it independently from the executed q
    lo, hi = np.asarray(robot.lower), np.asarray(robot.upper)
    beyond = np.maximum(np.maximum(lo - res.q, res.q - hi), 0.0)
    np.testing.assert_allclose(res.limit_violation, beyond.max(), rtol=1e-5, atol=1e-7)
    assert int(res.num_beyond_limits) == int(np.sum(np.any(beyond > 0, axis=1)))
    # the symptom: IK towards a goal 2 m out of reach winds the joints far past +-2.6 rad (measured: up
    # to ~74 rad beyond); that is now a number in the result and in the warning
    assert float(res.limit_violation) > 1.0 and int(res.num_beyond_limits) > 0
    assert f"up to {float(res.limit_violation):.3g} rad beyond their limits in {int(res.num_beyond_limits)} samples" \
        in str(record[0].message)
    # the error in the message is the result's
    assert f"{float(res.goal_error) * 1e3:.3f} mm" in str(record[0].message)


def test_reached_goals_are_silent_and_batches_name_the_goal_index(planar_policy):
    robot, demos, policy = planar_policy
    near = demos.cartesian[0, -1] + np.array([0.02, -0.01, 0.0])
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a reached goal gives no warning
        res = policy.adapt(near, method="joint_prior")
    assert bool(res.reached) and float(res.goal_error) <= 1e-3
    goals = np.stack([near, [0.0, 3.0, 0.0]])
    with pytest.warns(GoalNotReachedWarning, match=r"goal 1 \[0\.0, 3\.0, 0\.0\]") as record:
        res = policy.adapt(goals, method="joint_prior")
    assert len(record) == 1
    np.testing.assert_array_equal(res.reached, [True, False])
    np.testing.assert_array_equal(res.reached, res.goal_error <= policy.config.goal_tolerance)


def test_reached_of_the_rollout_and_baseline_under_jit_and_vmap(planar_policy):
    robot, demos, policy = planar_policy
    cfg = hybrid.HybridConfig(num_components=2, goal_tolerance=0.05)
    goals = jnp.asarray(np.stack([demos.cartesian[1, -1] + [0.01, 0.0, 0.0], [2.0, 2.0, 0.0]]), jnp.float32)
    probs = jax.vmap(lambda g: hybrid.make_problem(policy.model, g, cfg))(goals)
    theta = jnp.zeros((3,))
    roll = jax.jit(jax.vmap(lambda p: hybrid.evaluate_rollout(policy.kin, policy.model, p, theta, policy.nullspace,
                                                              policy.params, cfg)))(probs)
    base = jax.jit(jax.vmap(lambda p: hybrid.baseline(policy.kin, policy.model, p, policy.nullspace, policy.params,
                                                      cfg)))(probs)
    for r in (roll, base):
        np.testing.assert_array_equal(r.reached, np.asarray(r.goal_error) <= 0.05)
        assert not bool(r.reached[1])
    plain = hybrid.evaluate_rollout(policy.kin, policy.model, jax.tree.map(lambda a: a[0], probs), theta,
                                    policy.nullspace, policy.params, cfg)
    assert bool(plain.reached) == bool(roll.reached[0])


@pytest.mark.parametrize("tol", [0.0, -1e-3, float("nan"), True, "1mm", [1e-3, 1e-3]])
def test_goal_tolerance_is_validated(tol):
    with pytest.raises(InvalidInputError, match="config.goal_tolerance") as exc:
        hybrid.HybridConfig(goal_tolerance=tol)
    assert exc.value.field == "config.goal_tolerance"
    assert hybrid.HybridConfig().goal_tolerance == 1e-3  # the documented default: 1 mm


def test_goal_tolerance_survives_save_and_load(planar_policy, tmp_path):
    robot, demos, policy = planar_policy
    import dataclasses

    loose = dataclasses.replace(policy, config=dataclasses.replace(policy.config, goal_tolerance=0.02), _compiled={})
    back = jh.HybridPolicy.load(loose.save(tmp_path / "p.npz"))
    assert back.config.goal_tolerance == 0.02


# ------------------------------------------------------------------ identical demos, empty components


def test_find_duplicate_demos_matches_a_numpy_pairwise_reference():
    robot = planar_arm(3)
    demos = _demos(robot, num=4, copies=[(0, 2, 0.0), (1, 3, 1e-5)])
    found = find_duplicate_demos(demos, rtol=1e-3)
    # reference: brute force relative max-distance in both spaces
    ref = []
    spaces = [np.asarray(demos.cartesian), np.asarray(demos.joints)]
    ext = [np.ptp(a.reshape(-1, a.shape[-1]), axis=0).max() for a in spaces]
    for i in range(4):
        for j in range(i + 1, 4):
            d = max(np.abs(a[i] - a[j]).max() / e for a, e in zip(spaces, ext))
            if d <= 1e-3:
                ref.append((i, j))
    assert [(i, j) for i, j, _ in found] == ref == [(0, 2), (1, 3)]
    assert found[0][2] == 0.0 and 0.0 < found[1][2] <= 1e-3
    assert find_duplicate_demos(demos, rtol=0.0) == [(0, 2, 0.0)]
    with pytest.raises(InvalidInputError, match="rtol"):
        find_duplicate_demos(demos, rtol=-1.0)


def test_fit_warns_naming_identical_and_near_identical_demos():
    robot = planar_arm(3)
    demos = _demos(robot, num=4, copies=[(0, 2, 0.0), (1, 3, 1e-5)])
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        policy = jh.HybridPolicy.fit(demos, robot, num_components=2, settings=SETTINGS)
    data = [str(w.message) for w in caught if issubclass(w.category, DataWarning)]
    assert any("demos 0 ('demo_000') and 2 ('demo_002') (identical)" in m
               and "1 ('demo_001') and 3 ('demo_003') (differ by" in m for m in data), data
    assert any("near-identical" in m for m in policy.info["warnings"])
    # distinct demos: no such warning
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        jh.HybridPolicy.fit(_demos(robot, num=4), robot, num_components=2, settings=SETTINGS)
    assert not any("near-identical" in str(w.message) for w in caught)


def test_empty_components_surface_from_the_fit_as_a_model_warning():
    """Three demos (120 samples) fitted with 30 states: EM leaves components empty (EMInfo.num_empty > 0)."""
    robot = planar_arm(3)
    demos = _demos(robot, num=3, n=40)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        policy = jh.HybridPolicy.fit(demos, robot, num_components=30, settings=SETTINGS)
    # independent check of the flag: refit the same data with the same settings and read EMInfo
    kin = robot.chain()
    _, infos = hybrid.fit_model(demos, robot, kin, q_start=policy.model.q_start, tau=policy.info["tau"],
                                config=policy.config, params=policy.params)
    empty = {name: int(i.num_empty) for name, i in zip(("Cartesian GMM", "joint GMM"), infos)}
    assert sum(empty.values()) > 0, empty
    model_w = [w for w in caught if issubclass(w.category, ModelWarning)]
    for name, count in empty.items():
        if count:
            assert any(f"{name}: {count} component(s) ended with weight ~0" in str(w.message) for w in model_w), \
                [str(w.message) for w in caught]
    assert all(issubclass(w.category, EmptyComponentWarning) and issubclass(w.category, ConvergenceWarning)
               for w in model_w)
    assert any("weight ~0" in m for m in policy.info["warnings"])


# ------------------------------------------------------------------ planar arm in a tilted plane

ANGLE = np.pi / 6  # 30 degrees about x
ROT = np.array([[1.0, 0.0, 0.0], [0.0, np.cos(ANGLE), -np.sin(ANGLE)], [0.0, np.sin(ANGLE), np.cos(ANGLE)]])


def _tilted_arm(num_links=3):
    xml = planar_xml(num_links).replace("<worldbody>", f'<worldbody><body name="tilt" euler="{ANGLE!r} 0 0">')
    return load_robot(xml.replace("</worldbody>", "</body></worldbody>"), ee="ee", q_start=np.full(num_links, 0.4))


GOOD_POSTURES = [np.full(3, 0.4), np.array([0.3, -0.8, 0.5]), np.array([1.0, 0.6, -0.9]), np.array([-0.7, 1.2, 0.4])]


def test_tilted_planar_arm_has_rank_two_everywhere():
    tilted = _tilted_arm()
    for q in GOOD_POSTURES:
        s = np.linalg.svd(tilted.reference_fk_and_jacobian(q)[1], compute_uv=False)
        assert s[-1] < 1e-12 and s[1] > 0.05  # no zero row (the plane is tilted), but rank 2
        assert np.min(np.abs(tilted.reference_fk_and_jacobian(q)[1]).sum(axis=1)) > 0.05


@pytest.mark.parametrize("q", GOOD_POSTURES)
def test_tilted_planar_step_is_the_rank_two_pseudo_inverse_and_the_untilted_step(q):
    flat, tilted = planar_arm(3), _tilted_arm()
    params = ik.make_ik_params()
    dxi = np.array([-0.01, 0.004, 0.0])
    v = np.array([0.3, -0.2, 0.1])
    _, jac = tilted.reference_fk_and_jacobian(q)  # MuJoCo C, float64
    pinv = np.linalg.pinv(jac, rcond=1e-10)  # the rank-2 problem's pseudo-inverse
    want = pinv @ (ROT @ dxi) + (np.eye(3) - pinv @ jac) @ v * 0.01
    qj, dj, vj = (jnp.asarray(a, jnp.float32) for a in (q, ROT @ dxi, v))
    dq_t, sigma_t = ik.ik_increment(tilted.chain(), qj, dj, vj, 0.01, params)
    dq_t_jit, _ = jax.jit(lambda a, b, c: ik.ik_increment(tilted.chain(), a, b, c, 0.01, params))(qj, dj, vj)
    dq_f, sigma_f = ik.ik_increment(flat.chain(), qj, jnp.asarray(dxi, jnp.float32), vj, 0.01, params)
    np.testing.assert_allclose(dq_t, want, rtol=1e-4, atol=2e-7)
    np.testing.assert_allclose(dq_t_jit, dq_t, rtol=1e-5, atol=1e-8)
    np.testing.assert_allclose(dq_t, dq_f, rtol=1e-4, atol=2e-7)  # = the untilted arm's step (rotated task)
    np.testing.assert_allclose(sigma_t, np.linalg.svd(jac, compute_uv=False)[1], rtol=1e-4)  # the task's sigma_min
    np.testing.assert_allclose(sigma_t, sigma_f, rtol=1e-4)
    # the public pseudo-inverse, float64
    with jax.enable_x64(True):
        p64, s64 = ik.damped_pinv(jnp.asarray(jac), params.damping, params.singular_threshold)
        np.testing.assert_allclose(p64, pinv, atol=1e-9)
        np.testing.assert_allclose(s64, np.linalg.svd(jac, compute_uv=False)[1], rtol=1e-9)


def test_tilted_planar_pass_is_undamped_and_equals_the_untilted_pass_chain_and_pallas():
    flat, tilted = planar_arm(3), _tilted_arm()
    params = ik.make_ik_params()
    n = 20
    start_f, _ = flat.reference_fk_and_jacobian(flat.q_start)
    path_f = ik.straight_path(start_f, start_f + np.array([-0.1, -0.05, 0.0]), n)
    path_t = path_f @ ROT.T
    phase, ns = np.linspace(1.0, 0.0, n), ConstantVelocity(3)
    thetas = np.array([[0.0, 0.0, 0.0], [0.2, -0.1, 0.05]])
    f = ik.ik_pass_batch_checked(flat.chain(), flat.q_start, path_f, thetas, ns, phase, 0.01, params)
    t = ik.ik_pass_batch_checked(tilted.chain(), tilted.q_start, path_t, thetas, ns, phase, 0.01, params)
    one = ik.ik_pass_checked(tilted.chain(), tilted.q_start, path_t, thetas[1], ns, phase, 0.01, params)
    np.testing.assert_array_equal(t.max_damping, [0.0, 0.0])  # was full damping at every step
    np.testing.assert_allclose(t.q_final, f.q_final, atol=2e-5)
    np.testing.assert_allclose(t.min_sigma, f.min_sigma, rtol=1e-3)
    np.testing.assert_allclose(one.q_final, t.q_final[1], atol=2e-5)
    assert np.all(t.final_error < 1e-4)
    pk = ik_pass_batch_pallas(tilted.chain(), jnp.asarray(tilted.q_start, jnp.float32),
                              jnp.asarray(path_t, jnp.float32), jnp.asarray(thetas, jnp.float32), ns,
                              jnp.asarray(phase, jnp.float32), 0.01, params, interpret=True)
    np.testing.assert_allclose(pk.q_final, t.q_final, atol=2e-5)
    np.testing.assert_array_equal(pk.max_damping, [0.0, 0.0])


def _spatial_jac(sigma_min, seed=0):
    """A 3x5 Jacobian of rank 3 whose smallest singular value is ``sigma_min``, in a tilted direction."""
    rng = np.random.default_rng(seed)
    u, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    v, _ = np.linalg.qr(rng.normal(size=(5, 3)))
    return u @ np.diag([0.9, 0.5, sigma_min]) @ v.T


@pytest.mark.parametrize("sigma_min", [0.02, 0.005, 1e-3])
def test_near_singular_3d_postures_are_still_damped_as_before(sigma_min):
    jac = _spatial_jac(sigma_min)
    lam_max, eps = 0.05, 0.04
    lam2 = (1.0 - (sigma_min / eps) ** 2) * lam_max ** 2
    want = jac.T @ np.linalg.inv(jac @ jac.T + lam2 * np.eye(3))
    with jax.enable_x64(True):
        pinv, sigma = ik.damped_pinv(jnp.asarray(jac), lam_max, eps)
        np.testing.assert_allclose(sigma, sigma_min, rtol=1e-7)
        np.testing.assert_allclose(pinv, want, rtol=1e-8, atol=1e-10)
    pinv32, sigma32 = ik.damped_pinv(jnp.asarray(jac, jnp.float32), lam_max, eps)
    np.testing.assert_allclose(pinv32, want, rtol=2e-3, atol=2e-4)
    # a real 3-D arm near its stretched singularity: the IK pass still damps and records it
    robot = load_robot(
        '<mujoco><compiler angle="radian"/><worldbody><body><joint name="a" axis="0 0 1" range="-3 3"/><geom size=".02"/>'
        '<body pos="0.4 0 0"><joint name="b" axis="0 1 0" range="-3 3"/><geom size=".02"/><body pos="0.4 0 0">'
        '<joint name="c" axis="0 1 0" range="-3 3"/><geom size=".02"/><site name="ee" pos="0.3 0 0"/></body></body>'
        '</body>'
        '</worldbody></mujoco>', ee="ee", q_start=[0.0, 0.02, 0.02])
    start, _ = robot.reference_fk_and_jacobian(robot.q_start)
    res = ik.ik_pass_checked(robot.chain(), robot.q_start, ik.straight_path(start, start + [0.05, 0.0, 0.0], 10),
                             np.zeros(3), ConstantVelocity(3), np.linspace(1, 0, 10), 0.01)
    assert 0.0 < float(res.max_damping) <= lam_max + 1e-7 and float(res.min_sigma) < eps


# ------------------------------------------------------------------ cases of the issue without a test elsewhere


def test_fit_model_names_bad_settings_values_and_postures():
    robot = planar_arm(3)
    demos = _demos(robot)
    kin = robot.chain()
    with pytest.raises(InvalidInputError, match="num_components: must be a positive integer") as exc:
        hybrid.fit_model(demos, robot, kin, tau=2.0, config=hybrid.HybridConfig(num_components=0))
    assert exc.value.field == "num_components"  # was a ZeroDivisionError inside the fit
    # a start posture outside the joint limits is refused, naming the joint
    with pytest.raises(InvalidInputError, match=r"q_start: outside the joint limits: joint1=3") as exc:
        hybrid.fit_model(demos, robot, kin, tau=2.0, q_start=[0.4, 3.0, 0.4])
    # 1e300 fits in float64 but is inf in float32: refused before the cast, naming demo, row and column
    big = np.array(demos.cartesian)
    big[1, 7, 2] = 1e300
    with pytest.raises(InvalidInputError, match=r"demos.cartesian: demo 1 \('demo_001'\) has a value beyond the "
                                                r"float32 range .* at row 7, column 2") as exc:
        hybrid.fit_model(demos._replace(cartesian=big), robot, kin, tau=2.0)
    nan = np.array(demos.joints)
    nan[2, 3, 0] = np.nan
    with pytest.raises(InvalidInputError, match=r"demos.joints: demo 2 \('demo_002'\) has a NaN/inf value at row 3, "
                                                r"column 0"):
        hybrid.fit_model(demos._replace(joints=nan), robot, kin, tau=2.0)


def test_nan_and_wrong_size_goals_are_refused_naming_the_goal(planar_policy):
    robot, demos, policy = planar_policy
    with pytest.raises(InvalidInputError, match=r"goal: contains NaN/inf") as exc:
        hybrid.make_problem(policy.model, jnp.array([jnp.nan, -0.2, 0.2]))
    assert exc.value.field == "goal"
    with pytest.raises(InvalidInputError, match=r"goal: expected shape \(3,\), got \(2,\)"):
        hybrid.make_problem(policy.model, jnp.array([0.1, 0.2]))
    # under jit the shape is still checked (value checks need concrete goals)
    with pytest.raises(InvalidInputError, match="goal: expected shape"):
        jax.jit(lambda g: hybrid.make_problem(policy.model, g).path)(jnp.zeros(4))


def test_load_npz_of_a_damaged_or_pickled_file_names_the_file(tmp_path):
    from jaxhybrid.demos.loading import load_npz

    damaged = tmp_path / "damaged.npz"
    damaged.write_bytes(b"PK\x03\x04 truncated")
    with pytest.raises(InvalidInputError, match="damaged.npz") as exc:
        load_npz(damaged)
    assert exc.value.field == "path"
    pickled = tmp_path / "pickled.npz"
    obj = np.empty(1, dtype=object)
    obj[0] = {"x": 1}
    np.savez(pickled, time=obj, cartesian=obj, joints=obj)
    with pytest.raises(InvalidInputError, match="pickled.npz") as exc:
        load_npz(pickled)
    assert exc.value.field == "path"


def test_policy_fit_reports_an_unconverged_gmm():
    robot = planar_arm(3)
    with pytest.warns(ConvergenceWarning, match=r"(Cartesian|joint) GMM: EM did not converge in max_iter=2") as rec:
        policy = jh.HybridPolicy.fit(_demos(robot), robot, num_components=2, em=jh.EMConfig(max_iter=2, tol=1e-12),
                                     settings=SETTINGS)
    assert any("did not converge" in m for m in policy.info["warnings"]) and len(rec) >= 1


def test_two_runs_in_the_same_second_get_different_run_folders():
    from pathlib import Path

    from hydra import compose, initialize_config_dir
    from omegaconf import OmegaConf

    from jaxhybrid import cli

    cli._register()
    configs = Path(jh.__file__).resolve().parent / "configs"
    dirs = []
    for _ in range(2):  # the same configuration, composed within one second
        with initialize_config_dir(config_dir=str(configs), version_base="1.3"):
            cfg = compose("run", overrides=["seed=0"], return_hydra_config=True)
        dirs.append(OmegaConf.to_container(cfg.hydra.run, resolve=True)["dir"])
    stamp = [d.rsplit("_", 1)[0] for d in dirs]
    assert dirs[0] != dirs[1], dirs
    assert len(dirs[0].rsplit("_", 1)[1]) == 8  # <date>_<random id>
    assert dirs[0].rsplit("_", 1)[1] != dirs[1].rsplit("_", 1)[1]  # the ids differ, whatever the clock says
    import datetime

    when = [datetime.datetime.strptime(st.rsplit("/", 1)[1], "%Y-%m-%d_%H-%M-%S") for st in stamp]
    assert abs((when[1] - when[0]).total_seconds()) < 30  # composed moments apart (a loaded machine takes seconds)
