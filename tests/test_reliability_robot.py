"""Reliability of robot loading and IK (issue 10): every bad model or posture gets a clear error or warning."""

import numpy as np
import pytest

from jaxhybrid.errors import InvalidInputError, ModelError, UnknownNameError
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
