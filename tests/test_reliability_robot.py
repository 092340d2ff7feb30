"""Reliability of robot loading and IK (issue 10): every bad model or posture gets a clear error or warning."""

import warnings

import numpy as np
import pytest

from jaxhybrid.errors import InvalidInputError, ModelError, ModelWarning, UnknownNameError
from jaxhybrid.kinematics.robot import load_robot

KEYED_XML = """
<mujoco model="keyed">
  <compiler angle="radian"/>
  <worldbody>
    <body name="upper"><joint name="shoulder" axis="0 0 1" range="-1 1"/><geom size=".05"/>
      <body name="lower" pos="0.5 0 0"><joint name="elbow" axis="0 0 1" range="-2 0.5"/><geom size=".05"/>
        <site name="tip" pos="0.5 0 0"/></body></body>
  </worldbody>
  <keyframe>
    <key name="home" qpos="0.25 -0.75"/>
    <key name="wild" qpos="3.0 0.0"/>
  </keyframe>
</mujoco>
"""


def test_q_start_keyframe_name():
    robot = load_robot(KEYED_XML, ee="tip", q_start="home")
    assert robot.keyframe_names == ("home", "wild")
    np.testing.assert_array_equal(robot.q_start, [0.25, -0.75])
    np.testing.assert_array_equal(robot.keyframe_q("home"), [0.25, -0.75])
    np.testing.assert_array_equal(robot.keyframe_q("wild"), [3.0, 0.0])
    # only the chain joints are read, in chain order
    one = load_robot(KEYED_XML, ee="tip", joints=["elbow"], q_start="home")
    np.testing.assert_array_equal(one.q_start, [-0.75])


def test_q_start_unknown_keyframe_lists_names():
    with pytest.raises(UnknownNameError, match=r"keyframe 'rest'.*home, wild"):
        load_robot(KEYED_XML, ee="tip", q_start="rest")
    robot = load_robot(KEYED_XML, ee="tip")
    with pytest.raises(UnknownNameError, match=r"keyframe 'rest'.*home, wild"):
        robot.keyframe_q("rest")


def test_q_start_outside_limits_names_field_and_joint():
    with pytest.raises(InvalidInputError, match=r"q_start.*limits.*elbow=0\.9"):
        load_robot(KEYED_XML, ee="tip", q_start=[0.0, 0.9])
    with pytest.raises(InvalidInputError, match=r"q_start \(keyframe 'wild'\).*shoulder=3"):
        load_robot(KEYED_XML, ee="tip", q_start="wild")
    load_robot(KEYED_XML, ee="tip", q_start=[1.0, -2.0])  # on the limits is fine


def test_missing_file_names_the_file(tmp_path):
    missing = tmp_path / "nowhere.xml"
    with pytest.raises(ModelError, match="nowhere.xml.*does not exist"):
        load_robot(missing, ee="tip")


def test_uncompilable_file_names_the_file(tmp_path):
    bad = tmp_path / "broken.xml"
    bad.write_text("<mujoco><worldbody><body></worldbody></mujoco>")
    with pytest.raises(ModelError, match="broken.xml"):
        load_robot(bad, ee="tip")


def test_missing_site_names_file_and_lists_sites_and_bodies(tmp_path):
    path = tmp_path / "arm.xml"
    path.write_text(KEYED_XML)
    with pytest.raises(UnknownNameError, match=r"'hand' in '.*arm\.xml'.*site:tip.*body:upper.*body:lower"):
        load_robot(path, ee="hand")


def _arm(joint_a="", joint_b="", extra="", compiler='<compiler angle="radian"/>'):
    return f"""<mujoco model="two">{compiler}<worldbody>
      <body name="l0"><joint name="a" axis="0 0 1" {joint_a}/><geom size=".05"/>
        <body name="l1" pos="0.5 0 0"><joint name="b" axis="0 0 1" {joint_b}/><geom size=".05"/>
          <site name="tip" pos="0.5 0 0"/></body></body>
      <body name="side" pos="0 1 0"><joint name="c" axis="0 0 1"/><geom size=".05"/></body>
    </worldbody>{extra}</mujoco>"""


def test_inverted_range_names_the_joint():
    with pytest.raises(ModelError, match=r"joint 'b' in XML string has an inverted range \[1, -1\]"):
        load_robot(_arm(joint_b='range="1 -1"'), ee="tip")


def test_inverted_range_in_a_file_names_the_file(tmp_path):
    path = tmp_path / "inverted.xml"
    path.write_text(_arm(joint_a='range="0.5 -0.5"'))
    with pytest.raises(ModelError, match=r"joint 'a' in '.*inverted\.xml' has an inverted range"):
        load_robot(path, ee="tip")


@pytest.mark.parametrize("extra,element", [
    ('<equality><joint name="mimic" joint1="a" joint2="b"/></equality>', "equality constraint 'mimic'"),
    ('<equality><joint joint1="b"/></equality>', r"equality constraint #0 \(unnamed\)"),
    ('<tendon><fixed name="diff" limited="true" range="-0.1 0.1"><joint joint="a" coef="1"/>'
     '<joint joint="b" coef="-1"/></fixed></tendon>', "fixed tendon 'diff'"),
    ('<tendon><fixed name="sum"><joint joint="a" coef="1"/><joint joint="b" coef="1"/></fixed></tendon>'
     '<equality><tendon name="tie" tendon1="sum"/></equality>', "equality constraint 'tie'"),
])
def test_couplings_of_chain_joints_name_the_element(extra, element):
    with pytest.raises(ModelError, match=element + r".*(couples|limits) chain joint"):
        load_robot(_arm(extra=extra), ee="tip")


def test_couplings_outside_the_chain_are_accepted():
    robot = load_robot(_arm(extra='<equality><joint name="side_lock" joint1="c"/></equality>'), ee="tip")
    assert robot.joint_names == ("a", "b")
    inactive = '<equality><joint name="off" joint1="a" joint2="b" active="false"/></equality>'
    assert load_robot(_arm(extra=inactive), ee="tip").num_dofs == 2
    # leaving a coupled joint out of the chain is the documented way round
    coupled = '<equality><joint name="lock" joint1="b"/></equality>'
    assert load_robot(_arm(extra=coupled), ee="tip", joints=["a"]).joint_names == ("a",)


def test_degree_ranges_meant_as_radians_warn():
    xml = _arm('range="-2.6 2.6"', 'range="-1.5 2"', compiler="")  # degrees by default: +-0.045 rad
    with pytest.warns(ModelWarning, match=r"no <compiler angle=\.\.\.>.*joint 'a': \[-0\.04538, 0\.04538\]"):
        robot = load_robot(xml, ee="tip")
    assert np.all(np.abs(robot.upper) < 0.1)


def test_degree_ranges_that_are_real_degrees_or_explicit_units_do_not_warn(tmp_path):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        load_robot(_arm('range="-150 150"', 'range="-90 90"', compiler=""), ee="tip")  # real degrees
        load_robot(_arm('range="-0.05 0.05"', 'range="-0.05 0.05"'), ee="tip")  # explicit radians
        (tmp_path / "compiler.xml").write_text('<mujoco><compiler angle="degree"/></mujoco>')
        path = tmp_path / "main.xml"
        path.write_text(_arm('range="-2.6 2.6"', 'range="-2 2"', compiler='<include file="compiler.xml"/>'))
        load_robot(path, ee="tip")  # the unit is set in an included file


# ---------------------------------------------------------------- IK damping (rank of the task)

import jax.numpy as jnp  # noqa: E402

from jaxhybrid.kinematics import ik  # noqa: E402
from jaxhybrid.kinematics.nullspace import ConstantVelocity  # noqa: E402
from jaxhybrid.kinematics.robot import planar_arm  # noqa: E402


def test_planar_arm_step_is_the_undamped_pseudo_inverse():
    robot = planar_arm(3)
    kin, params = robot.chain(), ik.make_ik_params()
    q = jnp.asarray(robot.q_start, jnp.float32)
    _, jac = robot.reference_fk_and_jacobian(robot.q_start)
    dxi = np.array([-0.01, 0.004, 0.0])
    dq, sigma = ik.ik_increment(kin, q, jnp.asarray(dxi, jnp.float32), jnp.zeros(3), 0.01, params)
    want = np.linalg.pinv(jac) @ dxi
    np.testing.assert_allclose(dq, want, rtol=2e-4, atol=1e-7)  # full damping was ~4 % off
    np.testing.assert_allclose(sigma, np.linalg.svd(jac[:2], compute_uv=False).min(), rtol=1e-4)
    pinv, _ = ik.damped_pinv(jnp.asarray(jac, jnp.float32), params.damping, params.singular_threshold)
    np.testing.assert_allclose(pinv, np.linalg.pinv(jac), atol=2e-5)


def _planar_pass(robot, q0, offset, batch=False):
    start, _ = robot.reference_fk_and_jacobian(q0)
    path = ik.straight_path(start, start + np.asarray(offset), 20)
    fn = ik.ik_pass_batch_checked if batch else ik.ik_pass_checked
    theta = np.zeros((2, robot.num_dofs)) if batch else np.zeros(robot.num_dofs)
    return fn(robot.chain(), q0, path, theta, ConstantVelocity(robot.num_dofs), np.linspace(1, 0, 20), 0.01)


def test_ik_records_the_damping_used():
    robot = planar_arm(3)
    good = _planar_pass(robot, robot.q_start, [-0.1, -0.05, 0.0])
    assert float(good.max_damping) == 0.0 and float(good.min_sigma) > 0.1 and float(good.final_error) < 1e-4
    batch = _planar_pass(robot, robot.q_start, [-0.1, -0.05, 0.0], batch=True)
    np.testing.assert_array_equal(batch.max_damping, [0.0, 0.0])
    # nearly stretched, pulled outwards: the real singularity is still damped, and recorded
    q_near = np.array([0.02, 0.01, 0.01])
    stretched = _planar_pass(robot, q_near, [0.05, 0.0, 0.0])
    params = ik.make_ik_params()
    assert 0.0 < float(stretched.max_damping) <= float(params.damping) + 1e-7
    assert float(stretched.min_sigma) < float(params.singular_threshold)
    batch = _planar_pass(robot, q_near, [0.05, 0.0, 0.0], batch=True)
    np.testing.assert_allclose(batch.max_damping, float(stretched.max_damping), rtol=1e-5)
