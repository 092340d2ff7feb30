"""The hybrid cost inside the Pallas kernel (interpret mode on CPU) against the XLA cost on the chain backend.

Every comparison is with :func:`jaxhybrid.methods.hybrid.batch_cost_parts` on a ``ChainKinematics`` (the chain's
XLA IK pass and the XLA cost): total, J_e, J_l and J_s to a relative 1e-4 (:data:`RTOL`), float32. The two
differ by the IK passes' rounding (their joint goals agree to ~1e-6 rad) and by the order of the sums;
measured here: at most 2e-6 relative. 1e-4 leaves room for other CPUs and XLA versions and still fails an
error of 1 % in one precision entry (``test_injected_precision_error_fails``). Paths are short (40 steps)
to keep the interpret-mode compiles cheap.
"""

import warnings

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxhybrid.demos.demonstrations import make_demonstrations
from jaxhybrid.errors import InvalidInputError
from jaxhybrid.kinematics.nullspace import ConstantVelocity, PostureAttractor, RBFVelocity
from jaxhybrid.kinematics.pallas import pallas_from_robot
from jaxhybrid.kinematics.pallas_cost import cost_parts_pallas
from jaxhybrid.kinematics.robot import planar_arm
from jaxhybrid.methods import hybrid
from jaxhybrid.methods.search import SearchConfig, make_search_params, run_search
from jaxhybrid.paper.coman import coman
from jaxhybrid.paper.teacher import coman_teacher
from tests.test_policy import _planar_demos

RTOL = 1e-4
N = 40
FIELDS = ("total", "mismatch", "limits", "smoothness")


def _compile(fn, *args):
    """jit with XLA's backend optimisation off: same arithmetic, less CPU compile time (as test_pallas_ik)."""
    return jax.jit(fn).lower(*args).compile(compiler_options={"xla_backend_optimization_level": 0})


def _pallas(robot, **options):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the one-time interpret-mode warning
        return pallas_from_robot(robot, block_lanes=4, num_warps=1, interpret=True, **options)


@pytest.fixture(scope="module")
def coman_task():
    robot = coman()
    teacher = coman_teacher(robot, num_steps=N)
    t, x, q, _ = teacher.demonstrations([0.25, -0.2, 0.15])
    params = hybrid.make_hybrid_params()
    model, _ = hybrid.fit_model(make_demonstrations(list(t), list(x), list(q)), robot, robot.chain(), params=params)
    return robot, model, params, jnp.asarray([0.3, -0.2, 0.18], jnp.float32)


@pytest.fixture(scope="module")
def planar_task():
    robot = planar_arm(3)
    demos = _planar_demos(robot, num=3, n=N)
    params = hybrid.make_hybrid_params()
    model, _ = hybrid.fit_model(demos, robot, robot.chain(), tau=2.0, config=hybrid.HybridConfig(num_components=2),
                                params=params)
    goal = jnp.asarray(demos.cartesian[0, -1] + np.array([0.02, -0.01, 0.0]), jnp.float32)
    return robot, model, params, goal


def _nullspace(robot, name):
    d = robot.num_dofs
    return {"constant": ConstantVelocity(d), "rbf": RBFVelocity(d, 3),
            "posture": PostureAttractor(d, 2.0, tuple(np.asarray(robot.q_start) + 0.2))}[name]


def _thetas(nspace, h=6, scale=0.05, seed=0):
    return jnp.asarray(scale * np.random.default_rng(seed).standard_normal((h, nspace.num_params)), jnp.float32)


def _assert_parts_close(got, ref, rtol=RTOL):
    for field in FIELDS:
        np.testing.assert_allclose(getattr(got, field), getattr(ref, field), rtol=rtol, atol=0, err_msg=field)


def _compare(task, nspace_name, cost_kernel, cost_feedback, exact_endpoint, h=6):
    robot, model, params, goal = task
    nspace = _nullspace(robot, nspace_name)
    config = hybrid.HybridConfig(cost_feedback=cost_feedback, exact_endpoint=exact_endpoint)
    problem = hybrid.make_problem(model, goal, config)
    pk = _pallas(robot, cost_kernel=cost_kernel, cost_step_blocks=3)
    thetas = _thetas(nspace, h)
    run = lambda kin, th: hybrid.batch_cost_parts(kin, model, problem, th, nspace, params, config)  # noqa: E731
    assert str(jax.make_jaxpr(lambda th: run(pk, th))(thetas)).count("pallas_call") == (1 if cost_kernel == "fused" else 2)
    ref, got = _compile(lambda th: (run(robot.chain(), th), run(pk, th)), thetas)(thetas)
    _assert_parts_close(got, ref)
    for field in FIELDS:
        assert getattr(got, field).shape == (h,)
        assert np.all(np.isfinite(getattr(got, field))), field
    assert float(jnp.std(ref.total)) > 1e-3 * float(jnp.mean(ref.total))  # the rollouts' costs really differ


def test_coman_constant_open_loop_exact_endpoint_fused(coman_task):
    """The paper's settings (eq. 8 open loop, exact end) on COMAN's 10 joints, 6 rollouts padded to 8 lanes."""
    _compare(coman_task, "constant", "fused", cost_feedback=False, exact_endpoint=True)


def test_coman_rbf_closed_loop_attractor_goal_split(coman_task):
    _compare(coman_task, "rbf", "split", cost_feedback=True, exact_endpoint=False)


@pytest.mark.parametrize("nspace_name,cost_kernel,cost_feedback,exact_endpoint", [
    ("posture", "fused", True, True), ("rbf", "fused", False, False), ("constant", "split", False, True),
    ("posture", "split", True, False)])
def test_planar_arm(planar_task, nspace_name, cost_kernel, cost_feedback, exact_endpoint):
    """A 3-link planar arm (its Jacobian's z row is zero: left out of the task, as in the chain backend)."""
    _compare(planar_task, nspace_name, cost_kernel, cost_feedback, exact_endpoint, h=5)


@pytest.mark.parametrize("cost_kernel", ["split", "fused"])
def test_vmap_over_goals_folds_into_lanes(planar_task, cost_kernel):
    """Goals vmapped through the custom_vmap rule: 3 goals x 5 rollouts in the same launches as one goal."""
    robot, model, params, goal = planar_task
    nspace = _nullspace(robot, "rbf")
    config = hybrid.HybridConfig()
    goals = goal[None] + jnp.asarray([[0.0, 0.0, 0.0], [0.02, 0.01, 0.0], [-0.01, 0.02, 0.0]], jnp.float32)
    thetas = jnp.stack([_thetas(nspace, 5, seed=s) for s in range(3)])
    pk = _pallas(robot, cost_kernel=cost_kernel)

    def run(kin):
        return jax.vmap(lambda g, th: hybrid.batch_cost_parts(kin, model, hybrid.make_problem(model, g, config), th,
                                                              nspace, params, config))(goals, thetas)

    assert str(jax.make_jaxpr(lambda: run(pk))()).count("pallas_call") == (1 if cost_kernel == "fused" else 2)
    ref, got = _compile(lambda: (run(robot.chain()), run(pk)))()
    assert got.total.shape == (3, 5)
    _assert_parts_close(got, ref)
    assert float(jnp.max(jnp.abs(got.total[0] - got.total[1]))) > 1e-3 * float(jnp.max(got.total))  # goals differ


def test_injected_precision_error_fails(planar_task):
    """The kernel's inputs with one precision entry 1 % off (P[:, 0, 0], every step): the comparison fails."""
    robot, model, params, goal = planar_task
    nspace = _nullspace(robot, "constant")
    config = hybrid.HybridConfig()
    problem = hybrid.make_problem(model, goal, config)
    pk = _pallas(robot)
    thetas = _thetas(nspace, 5)
    aff = model.joint_affine

    def kernel(th, precisions):
        res = cost_parts_pallas(pk, problem.q_start, problem.path, th, nspace, model.joint.phase, model.joint.params.dt,
                                params.ik, aff.offset, aff.start, aff.goal, precisions, model.lower, model.upper,
                                ik_feedback=config.ik_feedback, cost_feedback=config.cost_feedback,
                                exact_endpoint=config.exact_endpoint)
        return hybrid._costs.hybrid_cost(params.gamma, res.mismatch, res.limits, res.smoothness), res

    def chain(th):
        one = jax.vmap(lambda t: hybrid.evaluate_rollout(robot.chain(), model, problem, t, nspace, params, config))(th)
        return hybrid.batch_cost_parts(robot.chain(), model, problem, th, nspace, params, config), one

    both = _compile(lambda th, p: (chain(th), kernel(th, p)), thetas, model.precisions)
    (ref, rollouts), (good, res) = both(thetas, model.precisions)
    _assert_parts_close(good, ref)
    # the other fields of the kernel's result: the joint goal (the IK pass's last state) and the smallest
    # sigma_min over the IK pass and the cost's steps (RolloutResult.min_sigma)
    np.testing.assert_allclose(res.joint_goal, rollouts.joint_goal, rtol=0, atol=1e-5)
    np.testing.assert_allclose(res.min_sigma, rollouts.min_sigma, rtol=0, atol=1e-4)
    (_, _), (bad, _) = both(thetas, model.precisions.at[:, 0, 0].multiply(1.01))
    with pytest.raises(AssertionError, match="total"):
        _assert_parts_close(bad, ref)
    with pytest.raises(AssertionError, match="mismatch"):
        np.testing.assert_allclose(bad.mismatch, ref.mismatch, rtol=RTOL, err_msg="mismatch")
    assert float(jnp.max(jnp.abs(bad.mismatch / ref.mismatch - 1.0))) > 10 * RTOL


def test_vmap_over_model_arrays_runs_one_launch_per_index(planar_task):
    """Mapping over the model's arrays (here the precisions) is not folded into lanes: lax.map of the call."""
    robot, model, params, goal = planar_task
    nspace = _nullspace(robot, "posture")
    args = _direct_args(planar_task, h=3)
    args["nullspace"], args["thetas"] = nspace, _thetas(nspace, 3)
    call = lambda p: cost_parts_pallas(**{**args, "precisions": p}).mismatch  # noqa: E731
    stacked = jnp.stack([model.precisions, 2.0 * model.precisions])
    jaxpr = str(jax.make_jaxpr(jax.vmap(call))(stacked))
    assert "scan" in jaxpr and jaxpr.count("pallas_call") == 2  # the split launches, inside lax.map's scan
    mapped, single = _compile(lambda ps: (jax.vmap(call)(ps), call(ps[0])), stacked)(stacked)
    np.testing.assert_allclose(mapped[0], single, rtol=1e-6)
    np.testing.assert_allclose(mapped[1], 2.0 * single, rtol=1e-5)  # J_e is linear in P


def test_search_trace_matches_chain(planar_task):
    """run_search with the kernels' cost (the default, split) reproduces the chain backend's trace over 3
    updates (H = 4)."""
    robot, model, params, goal = planar_task
    nspace = _nullspace(robot, "constant")
    config = hybrid.HybridConfig()
    problem = hybrid.make_problem(model, goal, config)
    sparams = make_search_params(nspace.num_params, c=3.0, sigma_eps=1e-2)
    sconfig = SearchConfig(num_rollouts=4, num_updates=3)
    pk = _pallas(robot)

    def search(kin):
        cost = lambda th: hybrid.batch_cost_parts(kin, model, problem, th, nspace, params, config)  # noqa: E731
        return run_search(jax.random.key(3), cost, jnp.zeros(nspace.num_params, jnp.float32), sparams, sconfig)

    (theta_ref, ref), (theta, got) = _compile(lambda: (search(robot.chain()), search(pk)))()
    np.testing.assert_allclose(got.cost, ref.cost, rtol=RTOL)
    np.testing.assert_allclose(got.parts, ref.parts, rtol=RTOL)
    np.testing.assert_allclose(got.rollout_cost, ref.rollout_cost, rtol=RTOL)
    # the weights exp(-c (J_h - min J)) turn the costs' relative rounding (~1e-6) into c J ~ 40 times that in the
    # weights, hence in the step: theta to 1e-3 of its size (measured: 1.2e-4)
    scale = float(jnp.max(jnp.abs(theta_ref)))
    assert scale > 1e-2  # the search moved
    np.testing.assert_allclose(got.theta, ref.theta, rtol=0, atol=1e-3 * scale)
    np.testing.assert_allclose(theta, theta_ref, rtol=0, atol=1e-3 * scale)


def test_selection(planar_task):
    """Which path batch_cost_parts takes: the IK kernel + the cost kernel by default; cost_kernel="fused" one
    kernel; cost_kernel="xla" the XLA cost; the chain backend never a kernel."""
    robot, model, params, goal = planar_task
    nspace = _nullspace(robot, "constant")
    problem = hybrid.make_problem(model, goal)
    thetas = _thetas(nspace, 3)

    def ops(kin):
        jaxpr = str(jax.make_jaxpr(lambda th: hybrid.batch_cost_parts(kin, model, problem, th, nspace, params))(thetas))
        return jaxpr.count("pallas_call"), jaxpr.count("name=hybrid_cost_steps"), jaxpr.count("name=ik_pass_and_cost")

    assert _pallas(robot).cost_kernel == "split"
    assert ops(_pallas(robot)) == (2, 1, 0)
    assert ops(_pallas(robot, cost_kernel="fused")) == (1, 0, 1)
    assert ops(_pallas(robot, cost_kernel="xla")) == (1, 0, 0)
    assert ops(robot.chain()) == (0, 0, 0)


# ---------------------------------------------------------------- bad input (all raised before tracing)


def _direct_args(task, h=2):
    robot, model, params, goal = task
    nspace = _nullspace(robot, "constant")
    problem = hybrid.make_problem(model, goal)
    aff = model.joint_affine
    args = dict(kin=_pallas(robot), q0=problem.q_start, path=problem.path, thetas=_thetas(nspace, h), nullspace=nspace,
                phase=model.joint.phase, dt=model.joint.params.dt, params=params.ik, coef_offset=aff.offset,
                coef_start=aff.start, coef_goal=aff.goal, precisions=model.precisions, lower=model.lower,
                upper=model.upper)
    return args


def test_bad_inputs_name_field(planar_task):
    args = _direct_args(planar_task)
    d = args["q0"].shape[0]
    cases = [(dict(precisions=args["precisions"][1:]), "precisions"), (dict(coef_goal=args["coef_goal"][:, :2]), "coef_goal"),
             (dict(coef_offset=args["coef_offset"][:-1]), "coef_offset"), (dict(coef_start=args["coef_start"].T), "coef_start"),
             (dict(lower=jnp.zeros(d + 1)), "lower"), (dict(upper=jnp.zeros((1, d))), "upper"),
             (dict(nullspace=ConstantVelocity(d + 1)), "nullspace"), (dict(thetas=args["thetas"][0]), "thetas"),
             (dict(phase=args["phase"][:-1]), "phase"), (dict(kin=object()), "kin")]
    for change, field in cases:
        with pytest.raises(InvalidInputError, match=f"^{field}:"):
            cost_parts_pallas(**{**args, **change})
    for flag in ("ik_feedback", "cost_feedback", "exact_endpoint"):
        with pytest.raises(InvalidInputError, match=f"^{flag}:"):
            cost_parts_pallas(**args, **{flag: "yes"})
    with pytest.raises(InvalidInputError, match="^launch:"):
        cost_parts_pallas(**args, launch="xla")


@pytest.mark.parametrize("opts,field", [(dict(cost_kernel="triton"), "cost_kernel"), (dict(cost_step_blocks=0), "cost_step_blocks"),
                                        (dict(cost_step_blocks=2.5), "cost_step_blocks")])
def test_bad_cost_options_name_field(opts, field):
    with pytest.raises(InvalidInputError, match=f"^{field}:"):
        pallas_from_robot(planar_arm(3), interpret=True, **opts)
