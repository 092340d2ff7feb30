"""Full-pose tasks through the pipeline (issue 13): policy, methods, leave-one-out, command-line config.

COMAN's right arm (10 DoF) with the scripted teacher's demonstrations, whose hand orientations come
from the chain's pose FK (``teacher_demos``); short demos (80 samples) keep the compiles small.
"""

from __future__ import annotations

import warnings

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from jaxhybrid.app import evaluate
from jaxhybrid.methods import hybrid
from jaxhybrid.errors import InvalidInputError
from jaxhybrid.methods.registry import MethodSettings
from jaxhybrid.kinematics.pose import reference_pose_and_jacobian
from jaxhybrid.paper.coman import coman
from jaxhybrid.paper.teacher import coman_teacher, teacher_demos
from jaxhybrid.app.policy import HybridPolicy
from jaxhybrid.primitives.quaternion import quat_angle, quat_exp, quat_multiply, quat_to_matrix

SETTINGS = MethodSettings(num_updates=3, num_rollouts=4)
GOAL = np.array([0.30, -0.22, 0.18])


@pytest.fixture(scope="module")
def setup():
    robot = coman()
    teacher = coman_teacher(robot, "handshake", duration=2.0, num_steps=80)
    demos, _ = teacher_demos(robot, teacher, [0.25, -0.20, 0.15], 4, seed=0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # EM convergence notes on these tiny demos
        policy = HybridPolicy.fit(demos, robot, tau=2.0, orientation=True, num_components=3, settings=SETTINGS)
    # a goal orientation 11 degrees from the demos' mean final one (about a tilted axis)
    goal_quat = np.asarray(quat_multiply(quat_exp(jnp.array([0.1, -0.1, 0.12])), policy.model.quat_final_mean))
    return robot, demos, policy, goal_quat


def test_every_method_reaches_the_goal_pose(setup):
    robot, demos, policy, goal_quat = setup
    for method in ("theta0", "joint_prior", "joint_dmp0", "hybrid", "hybrid_residual"):
        res = policy.adapt(GOAL, method=method, goal_quat=goal_quat)
        assert res.goal_error < 1e-3, method
        assert np.degrees(res.goal_angle_error) < 0.5, method
        assert bool(res.reached), method
        np.testing.assert_allclose(np.linalg.norm(res.ee_quat, axis=-1), 1.0, atol=1e-5)
        # the reported angles are those of the executed joints, independently (MuJoCo C's hand frame)
        final = Rotation.from_matrix(reference_pose_and_jacobian(robot, np.asarray(res.q[-1], float))[1])
        np.testing.assert_allclose(np.degrees((final * Rotation.from_quat(goal_quat, scalar_first=True).inv()).magnitude()),
                                   np.degrees(float(res.goal_angle_error)), atol=1e-3)
        if method in ("theta0", "joint_prior", "hybrid_residual"):  # the IK pass itself is executed
            assert np.degrees(res.path_angle_rms) < 0.5, method


def test_pose_path_starts_at_the_hand_and_ends_on_the_goal_pose(setup):
    robot, demos, policy, goal_quat = setup
    prob = policy.problem(GOAL, goal_quat=goal_quat)
    pos0, quat0 = policy.kin.fk_pose(policy.model.q_start)
    np.testing.assert_allclose(prob.path[0], pos0, atol=1e-6)
    assert float(quat_angle(prob.quat[0], quat0)) < 1e-5
    np.testing.assert_allclose(prob.path[-1], GOAL, atol=1e-5)
    assert float(quat_angle(prob.quat[-1], goal_quat)) < np.radians(0.01)
    np.testing.assert_allclose(np.linalg.norm(prob.quat, axis=-1), 1.0, atol=1e-6)
    # q and -q are one goal: the same path, number for number
    neg = policy.problem(GOAL, goal_quat=-goal_quat)
    np.testing.assert_allclose(neg.quat, prob.quat, atol=1e-6)
    np.testing.assert_allclose(neg.path, prob.path, atol=1e-7)
    # the default goal orientation is the demos' mean final one
    default = policy.problem(GOAL)
    assert float(quat_angle(default.quat[-1], policy.model.quat_final_mean)) < np.radians(0.01)


def test_batched_goals_equal_one_goal_at_a_time(setup):
    """Goals and orientations batched through adapt's vmap, with the default method of full-pose policies
    (joint_prior; its single-goal program is test_every_method's). The batched search with its per-goal
    keys is checked on the planar arm (test_policy); the batched pose search compiled in 53 s here."""
    robot, demos, policy, goal_quat = setup
    assert policy.default_method == "joint_prior"
    goals = np.stack([GOAL, GOAL + [0.02, 0.01, -0.02]])
    quats = np.stack([goal_quat, np.asarray(policy.model.quat_final_mean)])
    key = jax.random.key(3)
    batch = policy.adapt(goals, key, goal_quat=quats)
    keys = jax.random.split(key, 2)
    for i in range(2):
        one = policy.adapt(goals[i], keys[i], method="joint_prior", goal_quat=quats[i])
        np.testing.assert_allclose(batch.q[i], one.q, atol=1e-4)
        np.testing.assert_allclose(batch.goal_angle_error[i], one.goal_angle_error, atol=1e-5)


def test_pose_cost_mismatch_matches_a_numpy_reference(setup):
    """J_e of theta = 0 from the 6-D IK increments against NumPy's pseudo-inverse (no damping acts)."""
    robot, demos, policy, goal_quat = setup
    prob = policy.problem(GOAL, goal_quat=goal_quat)
    # joint_dmp0 is evaluate_rollout at theta = 0 (the joint DMP towards g_q*(0) and its cost), compiled
    # for test_every_method already
    res = policy.adapt(GOAL, method="joint_dmp0", goal_quat=goal_quat)
    np.testing.assert_array_equal(res.theta, 0.0)
    np.testing.assert_allclose(res.path, prob.path)
    q = np.asarray(res.q, float)
    quats = np.asarray(prob.quat, float)
    path = np.asarray(prob.path, float)
    w = float(hybrid.pose_ik_params(policy.params).orientation_weight)
    weight = np.diag([1, 1, 1, w, w, w])
    jac = np.array([reference_pose_and_jacobian(robot, qn)[2] for qn in q[:-1]])  # MuJoCo C
    prec = np.asarray(policy.model.precisions, float)
    total = 0.0
    for n in range(1, len(q)):
        # open-loop residual of eq. 8: the path's own step in position and orientation (world frame)
        drot = (Rotation.from_quat(quats[n], scalar_first=True) * Rotation.from_quat(quats[n - 1], scalar_first=True).inv()).as_rotvec()
        r = np.concatenate([path[n] - path[n - 1], drot])
        jw = weight @ jac[n - 1]
        assert np.linalg.svd(jw, compute_uv=False)[-1] > 0.04  # no damping on this path
        dq_ik = np.linalg.pinv(jw) @ (weight @ r)  # theta = 0: no null-space term
        e = (q[n] - q[n - 1]) - dq_ik
        total += e @ prec[n] @ e
    np.testing.assert_allclose(float(res.cost.mismatch), total, rtol=2e-3)


def test_save_load_roundtrip_is_bitwise(setup, tmp_path):
    robot, demos, policy, goal_quat = setup
    path = policy.save(tmp_path / "pose.npz")
    with_robot = HybridPolicy.load(path, robot=robot)
    assert with_robot.orientation and with_robot.kin.num_dofs == 10
    for loaded in (HybridPolicy.load(path),):  # the arrays-only path (the robot path builds the same kinematics)
        assert loaded.orientation and loaded.config == policy.config
        a = policy.adapt(GOAL, method="joint_prior", goal_quat=goal_quat)
        b = loaded.adapt(GOAL, method="joint_prior", goal_quat=goal_quat)
        np.testing.assert_array_equal(a.q, b.q)
        np.testing.assert_array_equal(a.ee_quat, b.ee_quat)


def test_leave_one_out_scores_the_orientation(setup):
    robot, demos, policy, goal_quat = setup
    res = evaluate.leave_one_out(policy, demos, methods=("joint_prior",), num_seeds=1, cone_deg=15.0)
    held = np.asarray(hybrid.check_demo_quats(demos, policy.kin))
    ref = res["orientation"]["reference_wxyz"]
    axis_ref = np.asarray(quat_to_matrix(jnp.asarray(ref)))[:, 2]
    in_cone = lambda quats: np.mean(np.degrees(np.arccos(np.clip(  # noqa: E731  (SciPy, independently)
        Rotation.from_quat(np.asarray(quats, float), scalar_first=True).as_matrix()[:, :, 2] @ axis_ref, -1, 1))) <= 15.0)
    fk_quat = jax.jit(jax.vmap(lambda q: policy.kin.fk_pose(q)[1]))
    for k, fold in enumerate(res["folds"]):
        assert fold["methods"]["joint_prior"]["E_angle_deg"][0] < 0.5
        for m in ("joint_prior", "mean_of_demos"):
            executed = fk_quat(jnp.asarray(res["arrays"][m][k, 0], jnp.float32))
            assert abs(fold["methods"][m]["cone_fraction"][0] - in_cone(executed)) < 1e-6, m
        assert abs(res["orientation"]["demos_cone_fraction"][k] - in_cone(held[k])) < 1e-6
    table = evaluate.format_table(res)
    assert "angle max" in table and "in cone" in table


def test_bad_orientation_input_names_the_field(setup):
    robot, demos, policy, goal_quat = setup
    with pytest.raises(InvalidInputError, match="goal_quat"):
        policy.adapt(GOAL, method="theta0", goal_quat=goal_quat * 1.01)  # not unit length
    with pytest.raises(InvalidInputError, match="goal_quat"):
        policy.adapt(GOAL, method="theta0", goal_quat=[1.0, 0.0, np.nan, 0.0])
    with pytest.raises(InvalidInputError, match="goal_quat"):
        policy.adapt(np.stack([GOAL, GOAL]), method="theta0", goal_quat=np.stack([goal_quat] * 3))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        position_only = HybridPolicy.fit(demos._replace(quats=None), robot, tau=2.0, num_components=3, settings=SETTINGS)
        with pytest.raises(InvalidInputError, match="goal_quat"):
            position_only.adapt(GOAL, goal_quat=goal_quat)
        with pytest.raises(InvalidInputError, match="demos.quats"):
            HybridPolicy.fit(demos._replace(quats=None), robot, tau=2.0, orientation=True, num_components=3)
        with pytest.raises(InvalidInputError, match="kinematics"):
            HybridPolicy.fit(demos, robot, tau=2.0, orientation=True, kinematics="mjx", num_components=3)
        with pytest.raises(InvalidInputError, match="orientation_weight"):
            HybridPolicy.fit(demos, robot, tau=2.0, orientation=True, orientation_weight=-1.0, num_components=3)


def test_fewer_than_six_dofs_is_refused_naming_the_robot():
    import jaxhybrid as jh

    robot = jh.planar_arm(3)
    t = np.linspace(0.0, 1.0, 30)
    q = [robot.q_start + np.outer(np.sin(np.pi * t / 2), [0.3, -0.2, 0.1 + 0.02 * k]) for k in range(2)]
    x = [np.stack([robot.reference_fk_and_jacobian(qi)[0] for qi in qk]) for qk in q]
    quats = np.tile([1.0, 0.0, 0.0, 0.0], (2, 30, 1))
    demos = jh.make_demonstrations([t] * 2, x, q, quats=quats, quat_order="wxyz")
    with pytest.raises(InvalidInputError, match="robot: an orientation goal needs at least 6 DoF"):
        HybridPolicy.fit(demos, robot, orientation=True, num_components=2)


def test_command_line_goal_quats_need_a_stated_order():
    from jaxhybrid import cli

    cfg = {"task": {"orientation": True, "goal_quats": [[0.0, 0.0, 0.0, 1.0]], "goal_quat_order": None}}
    with pytest.raises(InvalidInputError, match="task.goal_quat_order"):
        cli.goal_quats(cfg, 1)
    cfg["task"]["goal_quat_order"] = "xyzw"
    np.testing.assert_allclose(cli.goal_quats(cfg, 2), [[1.0, 0.0, 0.0, 0.0]] * 2)  # converted to wxyz
    cfg["task"]["orientation"] = False
    with pytest.raises(InvalidInputError, match="task.goal_quats"):
        cli.goal_quats(cfg, 1)
