"""COMAN, the paper's robot: its 10-DoF waist + right arm, start posture and the two goals.

Frame: COMAN's ``Waist`` (= ``base_link``): x forward, y left, z up, origin at the waist link. The
paper's two Cartesian goals (Huang et al., ICRA 2018, Sec. V) are :data:`COMAN_GOALS`, in that frame;
both are reachable within the joint limits from :data:`COMAN_Q_START` (``tests/test_ik.py`` checks it).
The model itself (``jaxhybrid/paper/models/coman_right_arm.xml``) is built from IIT's URDF.
"""

from __future__ import annotations

from importlib import resources

import numpy as np

from jaxhybrid.kinematics.robot import Robot, load_robot

#: COMAN start posture (rad), order of ``coman().joint_names``: waist straight, right arm hanging
#: slightly forward and out (RShSag -0.3, RShLat -0.2) with the elbow bent 0.8 rad; every joint is
#: >= 0.2 rad from its limits (except RElbj, 0.8 from 0, 1.56 from -2.36) and the position Jacobian's
#: smallest singular value is ~0.14 m, far from singular.
COMAN_Q_START = np.array([0.0, 0.0, 0.0, -0.3, -0.2, 0.0, -0.8, 0.0, 0.0, 0.0])

#: The paper's two Cartesian goals (m) for COMAN's right hand, in the Waist (base_link) frame.
COMAN_GOALS = np.array([[0.35, -0.2, 0.2], [0.15, -0.15, 0.1]])



def coman() -> Robot:
    """COMAN's waist + right arm (10 DoF), end-effector site ``right_hand`` (the RSoftHand frame).

    Joints: WaistLat, WaistSag, WaistYaw, RShSag, RShLat, RShYaw, RElbj, RForearmPlate, RWrj1, RWrj2.
    Frame: Waist (= base_link). ``q_start`` is :data:`COMAN_Q_START`; goals :data:`COMAN_GOALS`.
    """
    xml = resources.files("jaxhybrid.paper.models").joinpath("coman_right_arm.xml").read_text()
    return load_robot(xml, ee="right_hand", q_start=COMAN_Q_START, name="coman_right_arm")
