"""The scripted teacher: both spaces consistent (MuJoCo C), goals reached, a style that the
theta = 0 IK does not reproduce."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxhybrid.kinematics import ik
from jaxhybrid.kinematics import nullspace
from jaxhybrid.errors import InvalidInputError
from jaxhybrid.paper.coman import coman
from jaxhybrid.paper.teacher import Teacher, coman_teacher, minimum_jerk


@pytest.fixture(scope="module")
def robot():
    return coman()


@pytest.mark.parametrize("task", ["handshake", "striking"])
def test_demos_are_consistent_and_reach_their_goals(robot, task):
    teacher = coman_teacher(robot, task, num_steps=150)
    t, x, q, goals = teacher.demonstrations([0.25, -0.2, 0.15], 4, seed=3)
    assert t.shape == (4, 150) and x.shape == (4, 150, 3) and q.shape == (4, 150, 10)
    for m in range(4):
        np.testing.assert_allclose(x[m, -1], goals[m], atol=1e-3)
        np.testing.assert_allclose(q[m, 0], robot.q_start, atol=1e-9)
        for n in (0, 70, 149):
            np.testing.assert_allclose(x[m, n], robot.reference_fk_and_jacobian(q[m, n])[0], atol=1e-12)
    assert np.all(q >= robot.lower - 1e-12) and np.all(q <= robot.upper + 1e-12)
    # controlled variation: demos differ, but not wildly
    spread = np.linalg.norm(goals - goals.mean(0), axis=1)
    assert 0.01 < spread.max() < 0.1


def test_handshake_waves_with_the_elbow(robot):
    teacher = coman_teacher(robot, "handshake", num_steps=300)
    q = teacher.joint_trajectory(np.array([0.3, -0.2, 0.18]))
    names = list(robot.joint_names)
    wave = slice(int(0.45 * 300), int(0.8 * 300))
    motion = np.ptp(q[wave], axis=0)
    assert np.argmax(motion) == names.index("RElbj")


def test_style_is_not_what_theta_zero_ik_does(robot):
    teacher = coman_teacher(robot, "handshake", num_steps=200)
    t, x, q = teacher.demonstrate(np.array([0.3, -0.2, 0.18]))
    kin = robot.chain()
    ns = nullspace.ConstantVelocity(robot.num_dofs)
    res = ik.ik_pass(kin, jnp.asarray(robot.q_start, jnp.float32), jnp.asarray(x, jnp.float32), jnp.zeros(10), ns,
                     jnp.ones(200), float(t[1] - t[0]), ik.make_ik_params())
    rms = np.sqrt(np.mean(np.sum((np.asarray(res.q) - q) ** 2, axis=-1)))
    assert rms > 0.15, rms  # rad: the minimum-norm IK moves differently from the teacher
    assert float(res.final_error) < 1e-3  # while following the same hand path


def test_bad_teacher_settings(robot):
    with pytest.raises(InvalidInputError, match="task"):
        coman_teacher(robot, "juggling")
    with pytest.raises(InvalidInputError, match="style"):
        Teacher(robot.reference_fk_and_jacobian, tuple(robot.joint_names), robot.q_start, robot.lower, robot.upper, style={"nope": 1.0})
    with pytest.raises(InvalidInputError, match="goal"):
        coman_teacher(robot).joint_trajectory(np.array([2.0, 0.0, 0.0]))


def test_minimum_jerk_profile():
    u = np.linspace(0, 1, 11)
    s = minimum_jerk(u)
    assert s[0] == 0 and s[-1] == 1 and np.all(np.diff(s) >= 0)
    np.testing.assert_allclose(minimum_jerk(np.array([0.5])), 0.5)


# ----------------------------------------------------------------------------- teacher families

from jaxhybrid.paper.teacher import FAMILIES, demo_sets, teacher_family  # noqa: E402

GOAL = np.array([0.3, -0.18, 0.17])


@pytest.mark.parametrize("family", FAMILIES)
def test_every_family_reaches_its_goals_within_limits(robot, family):
    sets = demo_sets(robot, family, num_sets=3, num_demos=2, num_steps=80)
    assert len(sets) == 3
    finals = []
    for teacher, (t, x, q, goals) in sets:
        assert teacher.family == family
        assert np.all(np.linalg.norm(x[:, -1] - goals, axis=1) < 1e-3)
        assert np.all(q >= robot.lower - 1e-12) and np.all(q <= robot.upper + 1e-12)
        np.testing.assert_allclose(q[:, 0], np.broadcast_to(robot.q_start, q[:, 0].shape), atol=1e-9)
        finals.append(q[0, -1])
    if family != "minimal":  # different demonstrators (persons) of one family differ
        assert np.ptp(np.array(finals), axis=0).max() > 0.02


def test_minimal_motion_moves_less_than_the_posture_style(robot):
    q_min = teacher_family(robot, "minimal", num_steps=60).joint_trajectory(GOAL)
    q_pos = teacher_family(robot, "posture", num_steps=60).joint_trajectory(GOAL)
    travel = lambda q: np.linalg.norm(q[-1] - q[0])  # noqa: E731
    assert travel(q_min) < 0.6 * travel(q_pos), (travel(q_min), travel(q_pos))


def test_goal_following_turns_the_torso_towards_the_goal(robot):
    teacher = teacher_family(robot, "goal_following", num_steps=40)
    yaw = robot.joint_names.index("WaistYaw")
    left, right = teacher.joint_trajectory([0.28, -0.12, 0.15]), teacher.joint_trajectory([0.22, -0.28, 0.15])
    assert left[-1, yaw] - right[-1, yaw] > 0.15  # posture family differs by much less
    post = teacher_family(robot, "posture", num_steps=40)
    assert abs(post.joint_trajectory([0.28, -0.12, 0.15])[-1, yaw] - post.joint_trajectory([0.22, -0.28, 0.15])[-1, yaw]) \
        < left[-1, yaw] - right[-1, yaw]


def test_time_varying_excursion_is_in_the_null_space(robot):
    tv, post = teacher_family(robot, "time_varying", num_steps=100), teacher_family(robot, "posture", num_steps=100)
    _, x_tv, q_tv = tv.demonstrate(GOAL)
    _, x_po, q_po = post.demonstrate(GOAL)
    np.testing.assert_allclose(q_tv[-1], q_po[-1], atol=1e-9)  # same end posture
    assert np.max(np.abs(q_tv[40] - q_po[40])) > 0.15  # a different posture mid-reach
    assert np.max(np.linalg.norm(x_tv - x_po, axis=1)) < 0.03  # nearly the same hand path


def test_bad_family(robot):
    with pytest.raises(InvalidInputError, match="family"):
        teacher_family(robot, "lazy")
