"""The gradient variant through MJX's differentiable kinematics: float64 reverse-mode gradient vs finite
differences and vs the chain backend's (forward-mode) gradient (short horizon, CPU)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest


import jaxhybrid as jh
from jaxhybrid.methods import hybrid
from tests.test_policy import _planar_demos


@pytest.fixture(scope="module")
def policies():
    with jax.enable_x64(True):
        robot = jh.planar_arm(3)
        demos = _planar_demos(robot, num=3, n=40)
        out = {k: jh.HybridPolicy.fit(demos, robot, num_components=2, kinematics=k) for k in ("chain", "mjx")}
        goal = demos.cartesian[0, -1] + np.array([0.02, -0.01, 0.0])
        yield out, goal


def _cost_fn(policy, goal):
    problem = policy.problem(goal)
    return lambda th: hybrid.evaluate_rollout(policy.kin, policy.model, problem, th, policy.nullspace, policy.params,
                                              policy.config).cost.total


def test_mjx_gradient_matches_finite_differences_and_chain(policies):
    pols, goal = policies
    with jax.enable_x64(True):
        theta = jnp.array([0.05, -0.03, 0.02], jnp.float64)
        grads = {}
        for name, pol in pols.items():
            assert pol.model.q_start.dtype == jnp.float64
            # one float64 compile per backend: the gradient and, at the shifted thetas, the costs of the
            # central differences come from the same program. MJX (the subject) in reverse mode, as the
            # gradient method differentiates; the chain backend's reference in forward mode (a compile half
            # as long: 36 vs 73 s on a loaded CPU; the chain's reverse mode through the IK pass: test_ik)
            cost = _cost_fn(pol, goal)
            value_and_grad = jax.jit(jax.value_and_grad(cost) if name == "mjx" else
                                     (lambda th, cost=cost: (cost(th), jax.jacfwd(cost)(th))))
            g = np.asarray(value_and_grad(theta)[1])
            fn = lambda th: value_and_grad(th)[0]  # noqa: E731
            eps = 1e-6
            fd = np.array([(fn(theta + eps * e) - fn(theta - eps * e)) / (2 * eps) for e in np.eye(3)])
            np.testing.assert_allclose(g, fd, rtol=1e-5, atol=1e-6 * np.max(np.abs(fd)))
            grads[name] = g
        np.testing.assert_allclose(grads["mjx"], grads["chain"], rtol=1e-8, atol=1e-9 * np.max(np.abs(grads["chain"])))
