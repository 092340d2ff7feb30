"""Tests of jaxhybrid.kinematics.robot: loading, name errors, limits, COMAN vs IIT's URDF."""

import mujoco
import numpy as np
import pytest

from jaxhybrid.errors import InvalidInputError, ModelError, UnknownNameError
from jaxhybrid.kinematics.robot import load_robot, planar_arm, planar_xml
from jaxhybrid.paper.coman import COMAN_GOALS, COMAN_Q_START, coman

TREE_XML = """
<mujoco model="tree">
  <worldbody>
    <body name="base">
      <joint name="free" type="free"/>
      <geom size="0.1"/>
      <body name="arm" pos="0 0 0.1">
        <joint name="ball" type="ball"/>
        <geom size="0.1"/>
        <site name="tip" pos="0 0 0.2"/>
      </body>
    </body>
    <body name="other" pos="1 0 0">
      <joint name="slider" type="slide" axis="1 0 0"/>
      <joint name="unlimited" axis="0 1 0"/>
      <geom size="0.1"/>
      <site name="other_tip" pos="0 0 0.3"/>
    </body>
    <body name="static" pos="0 1 0"><geom size="0.1"/><site name="static_tip"/></body>
  </worldbody>
</mujoco>
"""


def test_coman_description():
    robot = coman()
    assert robot.joint_names == ("WaistLat", "WaistSag", "WaistYaw", "RShSag", "RShLat", "RShYaw", "RElbj",
                                 "RForearmPlate", "RWrj1", "RWrj2")
    assert robot.num_dofs == 10 and robot.ee_name == "right_hand"
    np.testing.assert_allclose(robot.lower[[0, 4, 6]], [-0.5236, -2.094, -2.3562])
    np.testing.assert_allclose(robot.upper[[0, 4, 6]], [0.5235, 0.31415, 0.0])
    np.testing.assert_array_equal(robot.q_start, COMAN_Q_START)
    assert np.all(robot.q_start > robot.lower) and np.all(robot.q_start <= robot.upper)
    assert COMAN_GOALS.shape == (2, 3)
    _, jac = robot.reference_fk_and_jacobian(robot.q_start)
    assert np.linalg.svd(jac, compute_uv=False).min() > 0.1  # far from singular


def test_coman_matches_iit_urdf(shared_data):
    urdf = mujoco.MjModel.from_xml_path(str(shared_data / "coman-urdf-kinematic" / "coman_kinematic.urdf"))
    data = mujoco.MjData(urdf)
    robot = coman()
    hand = urdf.body("RSoftHand").id
    adr = [urdf.joint(n).qposadr[0] for n in robot.joint_names]
    for q in robot.random_q(np.random.default_rng(0), 50):
        data.qpos[:] = 0.0
        data.qpos[adr] = q
        mujoco.mj_kinematics(urdf, data)
        pos, _ = robot.reference_fk_and_jacobian(q)
        np.testing.assert_allclose(pos, data.xpos[hand], atol=1e-9)
    lo = urdf.jnt_range[[urdf.joint(n).id for n in robot.joint_names]]
    np.testing.assert_allclose(np.stack([robot.lower, robot.upper], 1), lo)


def test_planar_arm():
    robot = planar_arm(4)
    assert robot.num_dofs == 4 and robot.ee_name == "ee"
    pos, _ = robot.reference_fk_and_jacobian(np.zeros(4))
    np.testing.assert_allclose(pos, [1.0, 0.0, 0.0], atol=1e-12)
    with pytest.raises(InvalidInputError, match="num_links"):
        planar_arm(0)


def test_menagerie_arms_load(shared_data):
    panda = load_robot(shared_data / "menagerie-panda-kinematic" / "panda_nohand_kinematic.xml", ee="attachment_site")
    iiwa = load_robot(str(shared_data / "menagerie-iiwa14-kinematic" / "iiwa14_kinematic.xml"), ee="attachment_site")
    assert panda.num_dofs == 7 and iiwa.num_dofs == 7
    assert np.all(np.isfinite(panda.lower)) and np.all(panda.upper > panda.lower)


def test_subset_of_joints_and_held_values():
    xml = planar_xml(3)
    robot = load_robot(xml, ee="ee", joints=["joint2", "joint0"], held={"joint1": 0.5})
    assert robot.joint_names == ("joint0", "joint2")  # sorted root to tip
    full = load_robot(xml, ee="ee")
    p_sub, j_sub = robot.reference_fk_and_jacobian([0.1, 0.2])
    p_full, j_full = full.reference_fk_and_jacobian([0.1, 0.5, 0.2])
    np.testing.assert_allclose(p_sub, p_full)
    np.testing.assert_allclose(j_sub, j_full[:, [0, 2]])


def test_body_end_effector_and_unlimited_joints():
    robot = load_robot(TREE_XML, ee="other")
    assert robot.ee_kind == "body" and robot.joint_types == ("slide", "hinge")
    assert robot.lower[0] == -np.inf and robot.upper[1] == np.inf


def test_name_errors_list_valid_names():
    with pytest.raises(UnknownNameError, match="site:ee"):
        load_robot(planar_xml(2), ee="hand")
    with pytest.raises(UnknownNameError, match="joint0, joint1"):
        load_robot(planar_xml(2), ee="ee", joints=["elbow"])
    with pytest.raises(UnknownNameError, match="joint0"):
        load_robot(planar_xml(2), ee="ee", held={"nope": 0.0})
    with pytest.raises(ModelError, match="does not move"):
        load_robot(TREE_XML, ee="other_tip", joints=["ball"])


def test_model_errors():
    with pytest.raises(ModelError, match="free joint; only hinge and slide"):
        load_robot(TREE_XML, ee="tip")
    with pytest.raises(ModelError, match="no hinge/slide"):
        load_robot(TREE_XML, ee="static_tip")
    with pytest.raises(ModelError, match="does not exist"):
        load_robot("/no/such/robot.xml", ee="ee")
    with pytest.raises(ModelError, match="could not compile"):
        load_robot("<mujoco><worldbody><body><joint type='nonsense'/></body></worldbody></mujoco>", ee="ee")
    with pytest.raises(InvalidInputError, match="q_start"):
        load_robot(planar_xml(2), ee="ee", q_start=[0.0, np.nan])
    with pytest.raises(InvalidInputError, match="q_start"):
        load_robot(planar_xml(2), ee="ee", q_start=[0.0])
    with pytest.raises(InvalidInputError, match="in the chain"):
        load_robot(planar_xml(2), ee="ee", held={"joint0": 0.0})
    with pytest.raises(InvalidInputError, match=r"^q: "):
        planar_arm(2).reference_fk_and_jacobian([0.0, 0.0, 0.0])


def test_an_end_effector_name_of_a_site_and_a_body_is_refused_unless_qualified():
    from jaxhybrid.errors import InvalidInputError

    xml = """<mujoco><worldbody><body name="tip"><joint name="j0" axis="0 0 1"/><geom size="0.05"/>
      <body name="b1" pos="0.3 0 0"><joint name="j1" axis="0 0 1"/><geom size="0.05"/>
      <site name="tip" pos="0.2 0 0"/></body></body></worldbody></mujoco>"""
    with pytest.raises(InvalidInputError, match="both a site and a body.*ee='site:tip'"):
        load_robot(xml, ee="tip")
    site = load_robot(xml, ee="site:tip")
    body = load_robot(xml, ee="body:tip")
    assert (site.ee_kind, body.ee_kind) == ("site", "body")
    assert site.num_dofs == 2 and body.num_dofs == 1
