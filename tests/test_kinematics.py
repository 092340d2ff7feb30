"""Both kinematics backends against MuJoCo C (mj_kinematics + mj_jacSite/mj_jacBody) and finite differences."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxhybrid.errors import InvalidInputError
from jaxhybrid.kinematics.robot import load_robot, planar_arm
from jaxhybrid.paper.coman import coman

# Offsets, quaternions, a slide, a joint anchor, a ref (qpos0 != 0), a held joint and a body ee.
ODD_XML = """
<mujoco model="odd">
  <compiler angle="radian"/>
  <worldbody>
    <body name="b0" pos="0.1 0.2 0.3" quat="0.9 0.1 0.3 0.2">
      <joint name="h0" axis="0.3 0.4 0.5" pos="0.05 0 0.02" range="-2 2" ref="0.3"/>
      <geom size="0.05"/>
      <body name="b1" pos="0.3 0 0" euler="0.4 0.1 -0.2">
        <joint name="s1" type="slide" axis="1 1 0" range="-0.2 0.2" ref="0.05"/>
        <joint name="h1" axis="0 1 0"/>
        <geom size="0.05"/>
        <body name="b2" pos="0 0.3 0.1" quat="0 1 0 0">
          <joint name="held" axis="1 0 0"/>
          <geom size="0.05"/>
          <body name="b3" pos="0.2 0 0">
            <joint name="h3" axis="0 0 -1" range="-1 1"/>
            <geom size="0.05"/>
            <site name="tip" pos="0.1 -0.05 0.2" quat="0.7 0 0.7 0"/>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
</mujoco>
"""


def _robots(shared=None):
    robots = {"coman": coman(), "planar4": planar_arm(4),
              "odd_site": load_robot(ODD_XML, ee="tip", joints=["h0", "s1", "h1", "h3"], held={"held": 0.7}),
              "odd_body": load_robot(ODD_XML, ee="b3", joints=["h0", "s1", "h1", "h3"], held={"held": -0.4})}
    if shared is not None:
        robots["panda"] = load_robot(shared / "menagerie-panda-kinematic" / "panda_nohand_kinematic.xml", ee="attachment_site")
        robots["iiwa14"] = load_robot(shared / "menagerie-iiwa14-kinematic" / "iiwa14_kinematic.xml", ee="attachment_site")
    return robots


def _reference(robot, qs):
    ref = [robot.reference_fk_and_jacobian(q) for q in qs]
    return np.array([r[0] for r in ref]), np.array([r[1] for r in ref])


def _check_backend(make_kin, robot, num, x64, vmap=True):
    qs = robot.random_q(np.random.default_rng(1), num)
    pos_ref, jac_ref = _reference(robot, qs)
    tol = 1e-9 if x64 else 5e-4
    with jax.enable_x64(x64):
        kin = make_kin()  # inside the context: MJX models take the dtype of their creation
        if vmap:
            pos, jac = jax.jit(jax.vmap(kin.fk_and_jacobian))(jnp.asarray(qs))
        else:  # MJX: vmapping its kinematics compiles slowly on CPU; one compiled call per q
            pos, jac = jax.jit(lambda qs: jax.lax.map(kin.fk_and_jacobian, qs))(jnp.asarray(qs))
        assert pos.dtype == (jnp.float64 if x64 else jnp.float32)
        np.testing.assert_allclose(pos, pos_ref, atol=tol)
        np.testing.assert_allclose(jac, jac_ref, atol=tol)
        if vmap:
            np.testing.assert_allclose(jax.jit(kin.fk)(jnp.asarray(qs[0])), pos_ref[0], atol=tol)
            np.testing.assert_allclose(kin.jacobian(jnp.asarray(qs[0])), jac_ref[0], atol=tol)


@pytest.mark.parametrize("x64", [False, True])
def test_chain_matches_mujoco_c(x64):
    for robot in _robots().values():
        _check_backend(robot.chain, robot, 100, x64)


@pytest.mark.parametrize("x64", [False, True])
def test_chain_matches_mujoco_c_menagerie(shared_data, x64):
    robots = _robots(shared_data)
    for name in ("panda", "iiwa14"):
        _check_backend(robots[name].chain, robots[name], 100, x64)


def test_chain_as_jit_argument_matches_closure():
    robot = coman()
    kin = robot.chain()
    q = jnp.asarray(robot.q_start, jnp.float32)
    p1, j1 = jax.jit(lambda k, q: k.fk_and_jacobian(q))(kin, q)  # traced constants
    p2, j2 = jax.jit(kin.fk_and_jacobian)(q)  # folded constants
    np.testing.assert_allclose(p1, p2, atol=1e-6)
    np.testing.assert_allclose(j1, j2, atol=1e-6)


@pytest.mark.parametrize("x64", [False, True])
def test_mjx_matches_mujoco_c(x64):
    """float64 on COMAN (to 1e-9); float32 on the odd chain (slide, joint ref, held joint, quats, site ee):
    an MJX compile is ~2x shorter on its 5 bodies than on COMAN's 12 (9 vs 22 s)."""
    robot = coman() if x64 else _robots()["odd_site"]
    _check_backend(robot.mjx, robot, 100, x64, vmap=False)


def test_mjx_jacobian_methods_agree():
    robot = load_robot(ODD_XML, ee="tip", joints=["h0", "s1", "h1", "h3"], held={"held": 0.7})
    qs = robot.random_q(np.random.default_rng(2), 4)
    _, jac_ref = _reference(robot, qs)
    for method in ("mjx", "jacfwd"):
        fn = jax.jit(robot.mjx(method).jacobian)
        jac = jnp.stack([fn(q) for q in jnp.asarray(qs, jnp.float32)])
        np.testing.assert_allclose(jac, jac_ref, atol=5e-4)
    with pytest.raises(InvalidInputError, match="geometric, mjx, jacfwd"):
        robot.mjx("magic")


def test_jacobian_matches_finite_differences():
    eps = 1e-6

    def everything(kin, q):  # one compile per robot (eagerly, every fk call dispatched its chain walk again)
        shifts = eps * jnp.eye(kin.num_dofs, dtype=q.dtype)
        fd = (jax.vmap(kin.fk)(q[None] + shifts) - jax.vmap(kin.fk)(q[None] - shifts)).T / (2 * eps)
        return kin.jacobian(q), fd, jax.jacfwd(kin.fk)(q)

    with jax.enable_x64(True):
        for name, robot in _robots().items():
            q = jnp.asarray(robot.random_q(np.random.default_rng(3), 1)[0])
            jac, fd, fwd = jax.jit(everything)(robot.chain(), q)
            np.testing.assert_allclose(jac, fd, atol=1e-8, err_msg=name)
            np.testing.assert_allclose(fwd, jac, atol=1e-12, err_msg=name)


def test_pytree_and_interface():
    robot = planar_arm(3)
    for kin in (robot.chain(), robot.mjx()):
        assert kin.num_dofs == 3
        np.testing.assert_array_equal(kin.lower, robot.lower)
        leaves, treedef = jax.tree_util.tree_flatten(kin)
        again = jax.tree_util.tree_unflatten(treedef, leaves)
        fk = jax.jit(lambda k, q: k.fk(q))  # the backend as a jit argument (pytree)
        np.testing.assert_allclose(fk(again, jnp.zeros(3)), fk(kin, jnp.zeros(3)), atol=1e-6)
        with pytest.raises(InvalidInputError, match=r"q: expected shape \(3,\)"):
            kin.fk(jnp.zeros(4))


def test_vmap_equals_loop():
    kin = coman().chain()
    qs = jnp.asarray(coman().random_q(np.random.default_rng(4), 5), jnp.float32)
    pos, jac = jax.vmap(kin.fk_and_jacobian)(qs)
    for i in range(5):
        p, j = kin.fk_and_jacobian(qs[i])
        np.testing.assert_allclose(pos[i], p, atol=1e-6)
        np.testing.assert_allclose(jac[i], j, atol=1e-6)


def test_polynomial_sincos_matches_numpy():
    from jaxhybrid.kinematics.chain import sincos

    x = np.linspace(-20.0, 20.0, 20001)
    with jax.enable_x64(True):
        s, c = sincos(jnp.asarray(x))
        assert np.max(np.abs(np.asarray(s) - np.sin(x))) < 1e-13
        assert np.max(np.abs(np.asarray(c) - np.cos(x))) < 1e-13
    s, c = jax.jit(sincos)(jnp.asarray(x, jnp.float32))
    assert np.max(np.abs(np.asarray(s) - np.sin(x))) < 3e-6
    assert np.max(np.abs(np.asarray(c) - np.cos(x))) < 3e-6


def _num_eqns(jaxpr) -> int:
    """Equations of a jaxpr, sub-jaxprs (scan/cond bodies) included."""
    n = 0
    for eqn in jaxpr.eqns:
        n += 1
        for v in eqn.params.values():
            for sub in (v if isinstance(v, (list, tuple)) else [v]):
                if hasattr(sub, "jaxpr") and hasattr(sub.jaxpr, "eqns"):
                    n += _num_eqns(sub.jaxpr)
                elif hasattr(sub, "eqns"):
                    n += _num_eqns(sub)
    return n


def test_traced_program_does_not_grow_with_the_number_of_joints():
    """The chain walk is a scan over joints: a 3-link and a 12-link arm trace to the same program size,
    for FK + Jacobian and for the batched IK pass (the scalar-list form grew ~linearly with D)."""
    from jaxhybrid.kinematics import ik
    from jaxhybrid.kinematics.nullspace import ConstantVelocity

    sizes = {}
    for d in (3, 12):
        kin = planar_arm(d).chain()
        q = jnp.zeros((d, 8))
        fk_size = _num_eqns(jax.make_jaxpr(lambda k, q: kin_fk(k, q))(kin, q).jaxpr)
        path = jnp.zeros((20, 3))
        ik_size = _num_eqns(jax.make_jaxpr(lambda k, th: ik.ik_pass_batch(
            k, jnp.zeros(d), path, th, ConstantVelocity(d), jnp.ones(20), 0.01, ik.make_ik_params()))(
                kin, jnp.zeros((8, d))).jaxpr)
        sizes[d] = (fk_size, ik_size)
    assert sizes[3] == sizes[12], sizes


def kin_fk(kin, q):
    from jaxhybrid.kinematics.chain import fk_jacobian

    return fk_jacobian(kin, q)


def test_robots_of_one_joint_layout_share_one_compiled_program():
    """The chain's constants are jit arguments: another robot with the same joint types (other link
    lengths, other limits) runs the compiled program, with its own numbers."""
    from jaxhybrid.kinematics.robot import planar_xml

    a, b = planar_arm(4).chain(), load_robot(planar_xml(4, link_length=0.5), ee="ee").chain()
    f = jax.jit(lambda kin, q: kin.fk_and_jacobian(q))
    q = jnp.asarray([0.3, -0.2, 0.5, 0.1])
    pa, pb = f(a, q)[0], f(b, q)[0]
    assert f._cache_size() == 1
    assert not np.allclose(pa, pb)
    np.testing.assert_allclose(pb, b.fk(q), atol=1e-6)
