"""The whole pipeline on real human-teleoperated Panda joint trajectories (robosuite, ../shared)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxhybrid.methods import hybrid
from jaxhybrid.kinematics import nullspace
from jaxhybrid.demos.demonstrations import make_demonstrations
from jaxhybrid.kinematics.robot import load_robot
from jaxhybrid.methods.search import SearchConfig, make_search_params, run_search


def test_hybrid_pipeline_on_robosuite_panda_demos(shared_data):
    h5py = pytest.importorskip("h5py")
    robot = load_robot(shared_data / "menagerie-panda-kinematic" / "panda_nohand_kinematic.xml", ee="attachment_site")
    times, carts, joints = [], [], []
    for task in ("lift", "stack"):
        with h5py.File(shared_data / "robosuite-panda-teleop" / f"{task}.hdf5", "r") as f:
            states = f["data"]["demo_1"]["states"][()]
        t, q = states[:, 0] - states[0, 0], states[:, 1:8]  # time, the 7 arm joints
        times.append(t)
        joints.append(q)
        carts.append(np.stack([robot.reference_fk_and_jacobian(qi)[0] for qi in q]))
    demos = make_demonstrations(times, carts, joints, num_steps=150)
    # both recordings start from robosuite's home posture; the robot starts from their mean
    q_start = demos.joints[:, 0].mean(0)
    kin = robot.chain()
    params = hybrid.make_hybrid_params()
    model, (cart_info, joint_info) = hybrid.fit_model(demos, robot, kin, q_start=q_start, tau=float(demos.time[0, -1]), params=params)
    assert np.isfinite(float(cart_info.log_likelihood)) and np.isfinite(float(joint_info.log_likelihood))
    goal = jnp.asarray(demos.cartesian[0, -1] + np.array([0.03, -0.02, 0.02]), jnp.float32)
    problem = hybrid.make_problem(model, goal)
    ns = nullspace.ConstantVelocity(robot.num_dofs)
    base = hybrid.baseline(kin, model, problem, ns, params)
    assert float(base.goal_error) < 1e-3
    fn = lambda th: hybrid.batch_cost(kin, model, problem, th, ns, params)  # noqa: E731
    theta, trace = jax.jit(lambda k: run_search(k, fn, jnp.zeros(7), make_search_params(7), SearchConfig(16, 40)))(jax.random.key(0))
    assert np.all(np.isfinite(np.asarray(trace.cost)))
    assert float(trace.cost[-1]) <= float(trace.cost[0])
    res = hybrid.evaluate_rollout(kin, model, problem, theta, ns, params)
    assert float(res.goal_error) < 1e-3
