"""The axis-cone constraint on the adapted pose path (issue 13): the swing correction against SciPy
rotations, the flag activation against a direct NumPy computation, the real Sawyer pouring demos
through policy, methods, save/load and leave-one-out folds, bad settings."""

import dataclasses
import warnings

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.ndimage import gaussian_filter1d
from scipy.spatial.transform import Rotation

from jaxhybrid.methods import axis_cone
from jaxhybrid.methods import hybrid
from jaxhybrid.errors import InvalidInputError
from jaxhybrid.methods.registry import MethodSettings
from jaxhybrid.primitives.quaternion import from_xyzw, quat_to_matrix, to_xyzw


def _random_quats(n, seed):
    return Rotation.random(n, random_state=seed)


def test_limit_axis_is_the_minimal_swing_into_the_cone():
    rot = _random_quats(200, 0)
    ref = np.array([0.2, -0.3, 0.93])
    ref /= np.linalg.norm(ref)
    half = np.deg2rad(20.0)
    w = np.random.default_rng(1).uniform(0, 1, 200)
    w[:50] = 1.0
    q = jnp.asarray(from_xyzw(rot.as_quat()))
    out = np.asarray(axis_cone.limit_axis(q, jnp.asarray(ref), jnp.asarray([0.0, 1.0, 0.0]), half, jnp.asarray(w)))
    np.testing.assert_allclose(np.linalg.norm(out, axis=-1), 1.0, atol=1e-6)
    got = Rotation.from_quat(np.asarray(to_xyzw(out)))
    a_in = rot.as_matrix()[:, :, 1]
    a_out = got.as_matrix()[:, :, 1]
    phi_in = np.arccos(np.clip(a_in @ ref, -1, 1))
    phi_out = np.arccos(np.clip(a_out @ ref, -1, 1))
    # the excess beyond the cone is removed in proportion to w; inside the cone nothing changes
    expect = np.where(phi_in > half, phi_in - w * (phi_in - half), phi_in)
    ok = phi_in < np.pi - 1e-3
    np.testing.assert_allclose(phi_out[ok], expect[ok], atol=1e-5)
    inside = phi_in <= half
    np.testing.assert_allclose(np.abs(np.sum(out[inside] * np.asarray(q)[inside], -1)), 1.0, atol=1e-6)
    # a swing: the correction's rotation axis is perpendicular to the hand axis (SciPy's relative rotation)
    delta = (got * rot.inv()).as_rotvec()
    moved = np.linalg.norm(delta, axis=-1) > 1e-4
    np.testing.assert_allclose(np.einsum("ni,ni->n", delta[moved], a_in[moved]), 0.0, atol=1e-5)
    # its angle is exactly the removed excess
    np.testing.assert_allclose(np.linalg.norm(delta, axis=-1)[ok], (phi_in - expect)[ok], atol=1e-5)


def test_activation_is_the_smoothed_flagged_fraction_doubled_and_clipped():
    rng = np.random.default_rng(0)
    flags = np.zeros((5, 100), bool)
    for k in range(5):
        a, b = rng.integers(0, 30), rng.integers(60, 100)
        flags[k, a:b] = True
    got = axis_cone.activation(flags, 100, smoothing=0.03)
    p = gaussian_filter1d(flags.mean(0), 3.0, mode="reflect")
    np.testing.assert_allclose(got, np.clip(2 * p, 0, 1), atol=1e-12)
    assert got.min() >= 0 and got.max() <= 1
    wts = np.array([1.0, 1.0, 0.0, 0.0, 2.0])
    got_w = axis_cone.activation(flags, 100, weights=wts, smoothing=0.0)
    np.testing.assert_allclose(got_w, np.clip(2 * (wts @ flags) / wts.sum(), 0, 1), atol=1e-12)
    with pytest.raises(InvalidInputError, match="cone.flag"):
        axis_cone.activation(flags[:, :50], 100)
    with pytest.raises(InvalidInputError, match="cone.flag"):
        axis_cone.activation(np.full((2, 100), 2.0), 100)


@pytest.mark.parametrize("kw, field", [({"cone_deg": 0.0}, "cone.cone_deg"), ({"cone_deg": 180.0}, "cone.cone_deg"),
                                       ({"cone_deg": float("nan")}, "cone.cone_deg"), ({"axis": 3}, "cone.axis"),
                                       ({"axis": True}, "cone.axis"), ({"smoothing": -0.1}, "cone.smoothing"),
                                       ({"flag": 3}, "cone.flag"),
                                       ({"margin_deg": 15.0}, "cone.margin_deg"), ({"margin_deg": -1.0}, "cone.margin_deg")])
def test_bad_settings_name_the_field(kw, field):
    with pytest.raises(InvalidInputError, match=field.replace(".", r"\.")):
        axis_cone.AxisCone(**kw)


# ---------------------------------------------------------------- through the pipeline (real Sawyer demos)

@pytest.fixture(scope="module")
def sawyer():
    import jaxhybrid as jh
    from jaxhybrid.demos.datasets import sawyer_file

    robot = jh.load_robot(sawyer_file("sawyer_kinematic.urdf"), ee="right_hand")
    src = jh.DemoSource(path=str(sawyer_file()), group="participants",
                        keys={"time": "t", "joints": "q", "quats": "ee_quat_xyzw"}, quat_order="xyzw",
                        flag_keys={"upright": "constraints[0]"}, cartesian="fk", num_steps=60)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # duration/EM notes of this short resampling
        demos = jh.load_demos(src, robot)
        cone = axis_cone.AxisCone(flag="upright", cone_deg=15.0)
        settings = MethodSettings(num_updates=2, num_rollouts=4)
        # a fixed number of states: the automatic choice (its own tests: test_model_selection) would add
        # its compiles to the fit and to every fold's fit here
        with_cone = jh.HybridPolicy.fit(demos, robot, orientation=True, cone=cone, settings=settings, num_components=6)
    # the same fit without the constraint (the constraint is computed apart from the GMM fits)
    without = dataclasses.replace(with_cone, model=with_cone.model._replace(cone=None), cone=None, _compiled={})
    return robot, demos, with_cone, without


def _hand_z_angle_deg(quats, direction):
    z = quat_to_matrix(jnp.asarray(quats))[..., :, 2]
    return np.degrees(np.arccos(np.clip(np.asarray(z @ direction), -1.0, 1.0)))


def test_policy_path_and_execution_keep_the_flagged_cone(sawyer, tmp_path):
    from jaxhybrid.methods.scores import reference_from_first_samples

    robot, demos, pol, plain = sawyer
    cm = pol.model.cone
    # the learned constraint: the reference is the start orientation's z axis; the weight the doubled flagged fraction
    ref = reference_from_first_samples(jnp.asarray(demos.quats))
    np.testing.assert_allclose(cm.direction, np.asarray(quat_to_matrix(ref))[:, 2], atol=1e-6)
    np.testing.assert_allclose(cm.weight, axis_cone.activation(demos.flags["upright"], 60), atol=1e-6)
    k = 3  # a participant who tilts the hand out of the cone (p2_d0)
    goal, goal_quat = demos.cartesian[k, -1], demos.quats[k, -1]
    p_on = hybrid.make_problem(pol.model, jnp.asarray(goal, jnp.float32), pol.config, goal_quat=jnp.asarray(goal_quat))
    p_off = hybrid.make_problem(plain.model, jnp.asarray(goal, jnp.float32), plain.config,
                                goal_quat=jnp.asarray(goal_quat))
    full, off = np.asarray(cm.weight) >= 1.0, np.asarray(cm.weight) == 0.0
    assert full.mean() > 0.5 and _hand_z_angle_deg(p_off.quat, cm.direction)[full].max() > 30  # the GMR mean leaves it
    assert _hand_z_angle_deg(p_on.quat, cm.direction)[full].max() <= 14.0 + 1e-3  # cone 15 less the 1-degree margin
    np.testing.assert_allclose(np.asarray(p_on.quat)[off], np.asarray(p_off.quat)[off], atol=1e-6)
    np.testing.assert_allclose(p_on.path, p_off.path)  # positions untouched
    # every method tracks the constrained path: the executed hand stays in the cone where it is fully active
    res = pol.adapt(goal, jax.random.key(0), method="theta0", goal_quat=goal_quat)
    assert float(res.goal_error) < 1e-3 and float(np.degrees(res.goal_angle_error)) < 0.5
    assert _hand_z_angle_deg(res.ee_quat, cm.direction)[full].max() <= 15.0
    # saved and loaded with its constraint
    back = type(pol).load(pol.save(tmp_path / "cone.npz"))
    assert back.cone == pol.cone
    for a, b in zip(back.model.cone, cm):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


def test_leave_one_out_folds_learn_their_own_constraint(sawyer):
    from jaxhybrid.app import evaluate

    robot, demos, pol, _ = sawyer
    models, _ = evaluate.fit_folds(pol, demos)
    m = demos.quats.shape[0]
    for k in (0, 7):
        rest = [j for j in range(m) if j != k]
        own = axis_cone.fit_cone(pol.cone, demos.quats[rest], {"upright": demos.flags["upright"][rest]})
        for a, b in zip(jax.tree.map(lambda x: x[k], models.cone), own):
            np.testing.assert_allclose(np.asarray(a), np.asarray(b), atol=1e-6)


def test_cone_bad_input_names_the_field(sawyer):
    import jaxhybrid as jh
    from jaxhybrid import cli

    robot, demos, _, _ = sawyer
    with pytest.raises(InvalidInputError, match="^cone: an axis-cone constraint needs a full-pose task"):
        jh.HybridPolicy.fit(demos, robot, cone=axis_cone.AxisCone())
    with pytest.raises(InvalidInputError, match="^cone.flag: the demonstrations have no flag 'level'"):
        jh.HybridPolicy.fit(demos, robot, orientation=True, cone=axis_cone.AxisCone(flag="level"))
    with pytest.raises(InvalidInputError, match="^task.cone_flag: given, but task.cone_deg is null"):
        cli._cone_setting({"orientation": True, "cone_flag": "upright"})
    with pytest.raises(InvalidInputError, match="^task.cone_deg: an axis-cone constraint needs a full-pose"):
        cli._cone_setting({"cone_deg": 15.0})
    with pytest.raises(InvalidInputError, match="^task.cone_axis: must be 0"):
        cli._cone_setting({"orientation": True, "cone_deg": 15.0, "cone_axis": 5})
    assert cli._cone_setting({"orientation": True, "cone_deg": 10.0, "cone_flag": "upright"}) == \
        axis_cone.AxisCone(flag="upright", cone_deg=10.0)


def test_command_line_settings_compose_into_the_constraint():
    from pathlib import Path

    from hydra import compose, initialize_config_dir
    from omegaconf import OmegaConf

    from jaxhybrid import cli

    cli._register()
    root = Path(cli.__file__).resolve().parent / "configs"
    with initialize_config_dir(config_dir=str(root), version_base="1.3"):
        cfg = OmegaConf.to_container(compose("evaluate", overrides=[
            "task.orientation=true", "task.cone_deg=12.5", "task.cone_flag=upright", "task.cone_margin_deg=0.5"]),
            resolve=True)
        plain = OmegaConf.to_container(compose("evaluate"), resolve=True)
    assert cli._cone_setting(cfg["task"]) == axis_cone.AxisCone(flag="upright", cone_deg=12.5, margin_deg=0.5)
    assert cli._cone_setting(plain["task"]) is None
    # `jaxhybrid run` on a position-only task refuses the cone before any work (never silently ignored)
    plain["task"]["cone_deg"] = 15.0
    with pytest.raises(InvalidInputError, match="^task.cone_deg: an axis-cone constraint needs a full-pose"):
        cli.run_command(plain, "/nonexistent/never-written")
