"""A full-pose policy on a robot with exactly 6 DoF: fitted, with a NoNullSpaceWarning (issue 13)."""

import warnings

import numpy as np
import pytest

from jaxhybrid.demos.demonstrations import make_demonstrations
from jaxhybrid.demos.loading import fk_orientations
from jaxhybrid.app.policy import HybridPolicy
from jaxhybrid.kinematics.pose_ik import NoNullSpaceWarning
from jaxhybrid.kinematics.robot import planar_arm


def test_six_dof_full_pose_policy_warns_that_no_null_space_is_left():
    robot = planar_arm(6)
    t = np.linspace(0.0, 1.0, 30)
    joints = [robot.q_start + np.outer(np.sin(np.pi * t / 2), np.full(6, 0.1 * (1 + k))) for k in range(3)]
    cart = [np.stack([robot.reference_fk_and_jacobian(qi)[0] for qi in q]) for q in joints]
    quats = fk_orientations(robot, np.stack(joints))
    demos = make_demonstrations([t] * 3, cart, joints, quats=list(quats), quat_order="wxyz")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # EM notes of these tiny demos; the warning under test is caught below
        with pytest.warns(NoNullSpaceWarning, match="exactly 6 DoF"):
            policy = HybridPolicy.fit(demos, robot, orientation=True, num_components=2)
    assert policy.orientation and any("exactly 6 DoF" in w for w in policy.info["warnings"])
    assert not any("exactly 6 DoF" in w for w in HybridPolicy.fit(demos, robot, num_components=2).info["warnings"])
