"""The shared eager validators (issue 10): integers are integers, ranges are ranges, shapes name expected vs got."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxhybrid.kinematics import ik
from jaxhybrid._validate import as_finite_array, check_shape, in_range, integer, interval, positive, scalar
from jaxhybrid.errors import InvalidInputError
from jaxhybrid.primitives.gmm import EMConfig
from jaxhybrid.primitives.gmr import gmr
from jaxhybrid.kinematics.nullspace import ConstantVelocity, PostureAttractor, RBFVelocity
from jaxhybrid.kinematics.robot import planar_arm


@pytest.mark.parametrize("value", [2.5, 2.0, True, "3", None, np.float64(3.0), np.array([3])])
def test_integer_refuses_non_integers_naming_the_field(value):
    with pytest.raises(InvalidInputError, match=r"^num_things: must be an integer"):
        integer("num_things", value)


def test_integer_accepts_numpy_integers_and_checks_bounds():
    assert integer("n", np.int32(3)) == 3 and type(integer("n", np.int64(3))) is int
    assert integer("n", np.array(4)) == 4
    with pytest.raises(InvalidInputError, match=r"n: must be an integer >= 1, got 0"):
        integer("n", 0, minimum=1)
    with pytest.raises(InvalidInputError, match=r"n: must be an integer <= 5, got 6"):
        integer("n", 6, maximum=5)


def test_shapes_name_expected_and_got():
    with pytest.raises(InvalidInputError, match=r"goal: expected shape \(3,\), got \(4,\)"):
        check_shape("goal", np.zeros(4), (3,))
    with pytest.raises(InvalidInputError, match=r"path: expected shape \(\*, 3\), got \(5, 2\)"):
        as_finite_array("path", np.zeros((5, 2)), shape=(None, 3))
    with pytest.raises(InvalidInputError, match=r"x: contains 2 NaN/inf"):
        as_finite_array("x", [1.0, np.nan, np.inf])


def test_tracers_keep_shape_checks_and_skip_value_checks():
    @jax.jit
    def f(x):
        x = as_finite_array("x", x, shape=(3,))
        positive("x", x)
        in_range("x", x, 0.0, 1.0)
        return x * 2

    assert np.all(np.isnan(f(jnp.array([jnp.nan, -1.0, 5.0]))[:1]))  # values unknown at trace time: no error
    with pytest.raises(InvalidInputError, match=r"x: expected shape \(3,\), got \(4,\)"):
        f(jnp.zeros(4))


def test_ranges_are_ranges():
    with pytest.raises(InvalidInputError, match=r"ratio: must lie in \[0, 1\)"):
        in_range("ratio", 1.0, 0.0, 1.0, high_open=True)
    in_range("ratio", [0.0, 0.5], 0.0, 1.0)
    with pytest.raises(InvalidInputError, match=r"limits: lower bound above upper bound at \[1\]"):
        interval("limits", [0.0, 1.0], [1.0, -1.0])
    with pytest.raises(InvalidInputError, match="c: must be positive"):
        positive("c", [1.0, 0.0])
    with pytest.raises(InvalidInputError, match="c: must be a number"):
        scalar("c", True)
    with pytest.raises(InvalidInputError, match="c: expected 0 dimensions"):
        scalar("c", [1.0, 2.0])


@pytest.mark.parametrize("make,field", [
    (lambda: ConstantVelocity(2.5), "num_dofs"),
    (lambda: RBFVelocity(3, 2.0), "num_basis"),
    (lambda: RBFVelocity(3, 2, width=-1.0), "width"),
    (lambda: PostureAttractor(2, 1.0, (0.0,)), "q_preferred"),
    (lambda: PostureAttractor(2, float("nan"), (0.0, 0.0)), "gain"),
    (lambda: EMConfig(max_iter=10.5), "max_iter"),
    (lambda: planar_arm(2.0), "num_links"),
    (lambda: ik.straight_path(np.zeros(3), np.ones(3), 5.5), "num_steps"),
    (lambda: ik.make_ik_params(damping=[0.1, 0.2]), "damping"),
])
def test_builders_use_the_shared_validators(make, field):
    with pytest.raises(InvalidInputError) as exc:
        make()
    assert exc.value.field == field and str(exc.value).startswith(field)


def test_eager_ik_inputs_name_the_field():
    robot = planar_arm(3)
    kin, path = robot.chain(), np.zeros((4, 3))
    args = (ConstantVelocity(3), np.linspace(1, 0, 4), 0.01)
    with pytest.raises(InvalidInputError, match=r"theta: expected shape \(3,\), got \(2,\)"):
        ik.ik_pass_checked(kin, robot.q_start, path, np.zeros(2), *args)
    with pytest.raises(InvalidInputError, match=r"phase: expected shape \(4,\), got \(5,\)"):
        ik.ik_pass_checked(kin, robot.q_start, path, np.zeros(3), ConstantVelocity(3), np.linspace(1, 0, 5), 0.01)
    with pytest.raises(InvalidInputError, match="dt: expected 0 dimensions"):
        ik.ik_pass_checked(kin, robot.q_start, path, np.zeros(3), ConstantVelocity(3), np.linspace(1, 0, 4), [0.01])


def test_robot_check_posture_names_field_and_joint():
    robot = planar_arm(2)
    robot.check_posture([0.1, -0.1])
    with pytest.raises(InvalidInputError, match=r"q_start: outside the joint limits: joint1=3"):
        robot.check_posture([0.1, 3.0])
    with pytest.raises(InvalidInputError, match=r"q0: expected shape \(2,\), got \(3,\)"):
        robot.check_posture([0.1, 0.1, 0.1], "q0")


def test_gmr_in_dims_errors_name_the_field():
    from jaxhybrid.primitives.gmm import GMM

    gmm = GMM(jnp.ones(1), jnp.zeros((1, 2)), jnp.eye(2)[None])
    with pytest.raises(InvalidInputError, match="in_dims: .*out of range"):
        gmr(gmm, jnp.zeros((3, 1)), (5,))
    with pytest.raises(InvalidInputError, match="in_dims: must be distinct"):
        gmr(gmm, jnp.zeros((3, 2)), (0, 1))
