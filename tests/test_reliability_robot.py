"""Reliability of robot loading and IK (issue 10): every bad model or posture gets a clear error or warning."""

import warnings

import numpy as np
import pytest

from jaxhybrid.errors import InvalidInputError, ModelError, ModelWarning, UnknownNameError
from jaxhybrid.robot import load_robot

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
