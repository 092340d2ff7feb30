"""The Pallas single-kernel IK pass (interpret mode on CPU) against the chain backend's ik_pass_batch.

Every comparison is against the independent XLA chain path (``jaxhybrid.kinematics.ik.ik_pass_batch`` with a
``ChainKinematics``): final joints to 1e-4 rad, final hand position to 1e-5 m, float32. Paths are
short (40 steps) to keep the interpret-mode compiles cheap; the GPU command
(experiments/benchmarks/bench_gpu.py) repeats the check at 700 steps on the device.
"""

import warnings

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxhybrid.kinematics import ik
from jaxhybrid.errors import InvalidInputError, JaxHybridError
from jaxhybrid.kinematics.nullspace import ConstantVelocity, PostureAttractor, RBFVelocity
from jaxhybrid.kinematics.pallas import PallasKinematics, ik_pass_batch_pallas, make_kinematics, pallas_from_robot
from jaxhybrid.paper.coman import coman
from jaxhybrid.kinematics.robot import load_robot, planar_arm

TOL_Q, TOL_X = 1e-4, 1e-5
N = 40


def _compile(fn, *args):
    """jit with XLA's backend optimisation off: same arithmetic, about a third less CPU compile time."""
    return jax.jit(fn).lower(*args).compile(compiler_options={"xla_backend_optimization_level": 0})


def _start(robot):
    q = np.asarray(robot.q_start, float) + 0.3 * (-1.0) ** np.arange(robot.num_dofs)
    lo, hi = np.asarray(robot.lower, float), np.asarray(robot.upper, float)
    return np.clip(q, np.where(np.isfinite(lo), lo + 0.05, -np.inf), np.where(np.isfinite(hi), hi - 0.05, np.inf))


def _case(robot, nspace, h=6, seed=0, scale=0.2):
    q0 = _start(robot)
    start, _ = robot.reference_fk_and_jacobian(q0)
    path = ik.straight_path(start, start + np.array([0.05, -0.04, 0.03]), N)
    thetas = scale * np.random.default_rng(seed).standard_normal((h, nspace.num_params))
    f32 = lambda x: jnp.asarray(x, jnp.float32)  # noqa: E731
    return f32(q0), f32(path), f32(thetas), jnp.linspace(1.0, 0.0, N, dtype=jnp.float32)


def _nullspaces(robot):
    d = robot.num_dofs
    return {"constant": ConstantVelocity(d), "rbf": RBFVelocity(d, 3),
            "posture": PostureAttractor(d, 2.0, tuple(np.asarray(robot.q_start) + 0.2))}


def _compare(robot, nspace, feedback=True, h=6, block_lanes=4):
    """Both backends in one jit (one compile); returns the worst joint and hand differences."""
    chain = robot.chain()
    pk = pallas_from_robot(robot, block_lanes=block_lanes, num_warps=1, interpret=True)
    q0, path, thetas, phase = _case(robot, nspace, h)
    params = ik.make_ik_params()

    def both(th):
        run = lambda kin: ik.ik_pass_batch(kin, q0, path, th, nspace, phase, 0.01, params, feedback=feedback)  # noqa: E731
        return run(chain), run(pk)

    a, b = _compile(both, thetas)(thetas)
    assert b.q is None and b.q_final.shape == (h, robot.num_dofs) and b.ee_final.shape == (h, 3)
    assert b.q_final.dtype == jnp.float32
    for field in ("final_error", "max_error", "min_sigma", "max_limit_violation", "max_damping"):
        assert getattr(b, field).shape == (h,)
        # sigma_min is the square root of a float32 eigenvalue: near a singularity it carries ~sqrt(1e-7) of
        # rounding in either backend, hence its looser tolerance
        np.testing.assert_allclose(getattr(b, field), getattr(a, field), atol=1e-3 if field in ("min_sigma", "max_damping") else 1e-5,
                                   err_msg=field)
    np.testing.assert_allclose(b.q_final, a.q_final, atol=TOL_Q, rtol=0)
    np.testing.assert_allclose(b.ee_final, a.ee_final, atol=TOL_X, rtol=0)
    # the rollouts really moved apart (the comparison is not between identical trivial states)
    assert float(jnp.max(jnp.std(a.q_final, axis=0))) > 1e-3


def test_matches_chain_coman():
    robot = coman()
    _compare(robot, _nullspaces(robot)["constant"], h=5, block_lanes=8)  # 5 lanes padded to 8


def _menagerie(shared, name):
    if name == "panda":
        return load_robot(shared / "menagerie-panda-kinematic" / "panda_nohand_kinematic.xml", ee="attachment_site")
    return load_robot(shared / "menagerie-iiwa14-kinematic" / "iiwa14_kinematic.xml", ee="attachment_site")


# every parameterisation on two robots (COMAN's larger chain compiles slowly in interpret mode; the GPU
# command, experiments/benchmarks/bench_gpu.py, checks all nine robot x parameterisation pairs at 700 steps)
@pytest.mark.parametrize("name,nspace_name", [("panda", "rbf"), ("panda", "posture"), ("iiwa14", "constant"),
                                              ("iiwa14", "posture")])
def test_matches_chain_menagerie(shared_data, name, nspace_name):
    robot = _menagerie(shared_data, name)
    _compare(robot, _nullspaces(robot)[nspace_name])


def test_vmap_over_goals_folds_into_lanes_open_loop():
    """vmap (per-goal paths and thetas, open-loop eq. 6, RBF) matches the chain, 3 lanes padded to 8.

    On a planar arm, whose Jacobian has a zero row (the chain leaves it out of sigma_min and the damping).
    """
    robot = planar_arm(4)
    nspace = RBFVelocity(robot.num_dofs, 3)
    q0, path, thetas, phase = _case(robot, nspace, h=3)
    path = path.at[:, 2].set(path[0, 2])  # stay in the arm's plane
    pk = pallas_from_robot(robot, block_lanes=8, interpret=True)
    paths = jnp.stack([path, path + 0.01 * jnp.linspace(0.0, 1.0, N)[:, None] * jnp.array([[1.0, -1.0, 0.0]])])
    ths = jnp.stack([thetas, -thetas])
    params = ik.make_ik_params()
    run = lambda kin: jax.vmap(lambda p, th: ik.ik_pass_batch(kin, q0, p, th, nspace, phase, 0.01, params,  # noqa: E731
                                                               feedback=False))(paths, ths)
    assert str(jax.make_jaxpr(lambda: run(pk))()).count("pallas_call") == 1  # goals folded into lanes: one launch
    ref, got = _compile(lambda: (run(robot.chain()), run(pk)))()
    assert got.q_final.shape == (2, 3, robot.num_dofs)
    np.testing.assert_allclose(got.q_final, ref.q_final, atol=TOL_Q, rtol=0)
    np.testing.assert_allclose(got.ee_final, ref.ee_final, atol=TOL_X, rtol=0)
    np.testing.assert_allclose(got.min_sigma, ref.min_sigma, atol=1e-3)
    assert float(jnp.max(jnp.abs(got.q_final[0] - got.q_final[1]))) > 1e-3  # the two goals differ


def test_wrapper_interface_and_pytree():
    robot = coman()
    pk = pallas_from_robot(robot, interpret=True)
    chain = robot.chain()
    q = jnp.asarray(_start(robot), jnp.float32)
    np.testing.assert_allclose(pk.fk(q), chain.fk(q), atol=1e-6)
    np.testing.assert_allclose(pk.jacobian(q), chain.jacobian(q), atol=1e-6)
    assert pk.num_dofs == 10 and pk.backend == "pallas"
    assert jax.tree_util.tree_leaves(pk) == []  # all constants static: stays concrete through jit
    assert hash(pk) == hash(pallas_from_robot(robot, interpret=True))
    np.testing.assert_allclose(jax.jit(lambda k, q: k.fk(q))(pk, q), chain.fk(q), atol=1e-6)
    assert isinstance(make_kinematics(robot, "pallas"), PallasKinematics)


# ---------------------------------------------------------------- bad input (all raised before tracing)


def _args(robot, nspace, h=2):
    q0, path, thetas, phase = _case(robot, nspace, h)
    return q0, path, thetas, nspace, phase, 0.01, ik.make_ik_params()


def test_unknown_backend_names_field():
    with pytest.raises(InvalidInputError, match="backend"):
        make_kinematics(coman(), "cuda-magic")


def test_unsupported_nullspace_names_field():
    robot = coman()

    class Custom(ConstantVelocity):  # a subclass could change velocity(): refused, not silently mis-computed
        pass

    pk = pallas_from_robot(robot, interpret=True)
    q0, path, thetas, _, phase, dt, params = _args(robot, ConstantVelocity(10))
    with pytest.raises(InvalidInputError, match="^nullspace:.*supports"):
        ik.ik_pass_batch(pk, q0, path, thetas, Custom(10), phase, dt, params)
    with pytest.raises(InvalidInputError, match="^nullspace:.*num_dofs"):
        ik.ik_pass_batch(pk, q0, path, jnp.zeros((2, 7)), ConstantVelocity(7), phase, dt, params)


@pytest.mark.parametrize("opts,field", [(dict(block_lanes=48), "block_lanes"), (dict(num_warps=3), "num_warps"),
                                        (dict(interpret="yes"), "interpret")])
def test_bad_kernel_options_name_field(opts, field):
    with pytest.raises(InvalidInputError, match=f"^{field}:"):
        pallas_from_robot(coman(), **opts)


def test_bad_shapes_and_flags_name_field():
    robot = coman()
    pk = pallas_from_robot(robot, interpret=True)
    q0, path, thetas, nspace, phase, dt, params = _args(robot, ConstantVelocity(10))
    call = lambda **kw: ik_pass_batch_pallas(pk, **{**dict(q0=q0, path=path, thetas=thetas, nullspace=nspace,  # noqa: E731
                                                        phase=phase, dt=dt, params=params), **kw})
    for kw, field in ((dict(thetas=thetas[0]), "thetas"), (dict(q0=q0[:5]), "q0"), (dict(path=path[:, :2]), "path"),
                      (dict(phase=phase[:-1]), "phase"), (dict(dt=jnp.ones(3)), "dt"), (dict(feedback="yes"), "feedback"),
                      (dict(params=(0.05, 0.04)), "params")):
        with pytest.raises(InvalidInputError, match=f"^{field}:"):
            call(**kw)
    with pytest.raises(InvalidInputError, match="^kin:"):
        ik_pass_batch_pallas(object(), q0, path, thetas, nspace, phase, dt, params)


@pytest.mark.skipif(jax.default_backend() == "gpu", reason="checks the no-GPU behaviour")
def test_no_gpu_compiled_mode_refused_interpret_auto_warns():
    robot = coman()
    q0, path, thetas, nspace, phase, dt, params = _args(robot, ConstantVelocity(10))
    with pytest.raises(JaxHybridError, match="^interpret:.*GPU"):
        ik_pass_batch_pallas(pallas_from_robot(robot, interpret=False), q0, path, thetas, nspace, phase, dt, params)
    import jaxhybrid.kinematics.pallas as mod

    mod._warned_interpret = False
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        mod._resolve_interpret(None)
    assert any("interpret mode" in str(w.message) for w in caught)
