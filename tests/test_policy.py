"""HybridPolicy: data defaults and warnings, adapt from any start, save/load bitwise, dtype."""

import jax
import numpy as np
import pytest

import jaxhybrid as jh
from jaxhybrid.errors import InvalidInputError, JaxHybridError, UnknownNameError
from jaxhybrid.app.policy import DataWarning, HybridPolicy

SETTINGS = jh.MethodSettings(num_updates=4, num_rollouts=6)


def _planar_demos(robot, num=4, duration=2.0, n=60, lengths=None):
    ts, xs, qs = [], [], []
    for k in range(num):
        t = np.linspace(0.0, duration if lengths is None else lengths[k], n)
        u = t / t[-1]
        q = robot.q_start + np.outer(np.sin(0.5 * np.pi * u), [0.3 + 0.03 * k, -0.25 + 0.02 * k, 0.15])
        x = np.stack([robot.reference_fk_and_jacobian(qi)[0] for qi in q])
        ts.append(t), xs.append(x), qs.append(q)
    return jh.make_demonstrations(ts, xs, qs)


@pytest.fixture(scope="module")
def planar():
    robot = jh.planar_arm(3)
    demos = _planar_demos(robot)
    return robot, demos, HybridPolicy.fit(demos, robot, num_components=2, settings=SETTINGS)


def test_defaults_come_from_the_data(planar):
    robot, demos, policy = planar
    assert policy.info["tau"] == pytest.approx(2.0)  # mean duration, not the paper's 7 s
    assert policy.info["q_start_source"] == "demos"
    np.testing.assert_allclose(policy.model.q_start, demos.joints[:, 0].mean(0), atol=1e-6)
    assert policy.info["warnings"] == []


def test_warnings_when_data_and_settings_disagree():
    robot = jh.planar_arm(3)
    demos = _planar_demos(robot)
    with pytest.warns(DataWarning, match="tau"):
        HybridPolicy.fit(demos, robot, tau=7.0, num_components=2)
    far = np.asarray(robot.q_start) + 0.3
    with pytest.warns(DataWarning, match="cm from the demonstrations"):
        HybridPolicy.fit(demos, robot, q_start=far, num_components=2)
    uneven = _planar_demos(robot, lengths=[2.0, 2.0, 3.0, 2.0])
    with pytest.warns(DataWarning) as record:
        HybridPolicy.fit(uneven, robot, num_components=2)
    messages = [str(w.message) for w in record]
    assert any("20 %" in m for m in messages) and any("tau" in m for m in messages), messages


def test_adapt_every_method_reaches_the_goal_and_reports(planar):
    robot, demos, policy = planar
    goal = demos.cartesian[0, -1] + np.array([0.03, -0.02, 0.0])
    for method in ("hybrid", "theta0", "joint_prior", "joint_dmp0", "gradient", "cmaes"):
        res = policy.adapt(goal, jax.random.key(1), method=method)
        assert res.q.shape == (60, 3) and res.ik_q.shape == (60, 3) and res.ee.shape == (60, 3)
        assert float(res.goal_error) < 1e-3, method
        assert np.isfinite(res.cost.total) and res.trace.ndim == 1
        assert int(res.num_beyond_limits) == 0
        # the reported hand path is fk of the executed joints (MuJoCo C reference)
        ref = np.stack([robot.reference_fk_and_jacobian(q)[0] for q in res.q[::10]])
        np.testing.assert_allclose(res.ee[::10], ref, atol=1e-5)


def test_new_start_needs_no_refit_and_is_honoured(planar):
    robot, demos, policy = planar
    start = demos.joints[2, 0] + np.array([0.05, -0.05, 0.02])
    goal = demos.cartesian[1, -1]
    res = policy.adapt(goal, start=start, method="theta0")
    np.testing.assert_allclose(res.q[0], start, atol=1e-6)
    np.testing.assert_allclose(res.path[0], robot.reference_fk_and_jacobian(start)[0], atol=1e-5)
    assert float(res.goal_error) < 1e-3


def test_batched_adapt_matches_single(planar):
    robot, demos, policy = planar
    goals = demos.cartesian[:2, -1] + np.array([0.01, 0.01, 0.0])  # in the arm's plane: reachable
    key = jax.random.key(3)
    both = policy.adapt(goals, key, method="hybrid")
    keys = jax.random.split(key, 2)
    for i in range(2):
        one = policy.adapt(goals[i], keys[i], method="hybrid")
        np.testing.assert_allclose(both.q[i], one.q, atol=1e-5)


def test_joint_prior_tracks_its_reference_in_the_null_space(planar):
    robot, demos, policy = planar
    goal = demos.cartesian[:, -1].mean(0)
    prior = policy.adapt(goal, method="joint_prior")
    base = policy.adapt(goal, method="theta0")
    ref = np.asarray(jh.methods.registry.joint_reference(policy.model, policy.problem(goal), "pdmp"))
    # tracking the reference brings the executed joints closer to it than plain IK
    assert np.sqrt(np.mean((prior.q - ref) ** 2)) < np.sqrt(np.mean((base.q - ref) ** 2))


def test_save_load_adapt_is_bitwise(planar, tmp_path):
    robot, demos, policy = planar
    goal = demos.cartesian[0, -1] + np.array([0.01, 0.01, 0.0])  # in the arm's plane: reachable
    path = policy.save(tmp_path / "p.npz")
    for loaded in (HybridPolicy.load(path), HybridPolicy.load(path, robot=robot)):
        for method in ("hybrid", "joint_prior"):
            a = policy.adapt(goal, jax.random.key(5), method=method)
            b = loaded.adapt(goal, jax.random.key(5), method=method)
            for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b)):
                np.testing.assert_array_equal(x, y)
    assert not list(tmp_path.glob("*.tmp"))


def test_bad_files_and_versions_are_refused(planar, tmp_path):
    robot, demos, policy = planar
    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"not a zip")
    with pytest.raises(InvalidInputError, match="bad.npz"):
        HybridPolicy.load(bad)
    np.savez(tmp_path / "other.npz", x=np.zeros(3))
    with pytest.raises(InvalidInputError, match="not a jaxhybrid policy"):
        HybridPolicy.load(tmp_path / "other.npz")
    path = policy.save(tmp_path / "p.npz")
    with np.load(path) as data:
        arrays = {k: data[k] for k in data.files}
    import json

    header = json.loads(arrays["__header__"].tobytes())
    header["version"] = 99
    arrays["__header__"] = np.frombuffer(json.dumps(header).encode(), np.uint8)
    np.savez(tmp_path / "future.npz", **arrays)
    with pytest.raises(JaxHybridError, match="version 99"):
        HybridPolicy.load(tmp_path / "future.npz")


def test_bad_input_names_the_field(planar):
    robot, demos, policy = planar
    with pytest.raises(UnknownNameError, match="registered|hybrid"):
        policy.adapt([0.1, 0.2, 0.0], method="nope")
    with pytest.raises(InvalidInputError, match="goal"):
        policy.adapt([0.1, np.nan, 0.0])
    with pytest.raises(InvalidInputError, match="goal"):
        policy.adapt([0.1, 0.2])
    with pytest.raises(InvalidInputError, match="start"):
        policy.adapt([0.1, 0.2, 0.0], start=np.zeros(2))
    with pytest.raises(InvalidInputError, match="tau"):
        HybridPolicy.fit(demos, robot, tau=-1.0)
    with pytest.raises(InvalidInputError, match="q_start"):
        HybridPolicy.fit(demos, robot, q_start=np.full(3, 10.0))
    with pytest.raises(UnknownNameError, match="chain"):
        HybridPolicy.fit(demos, robot, kinematics="fast")
    with pytest.raises(InvalidInputError, match="method.c"):
        jh.MethodSettings(c=0.0)
    with pytest.raises(InvalidInputError, match="method.prior_gain"):
        jh.MethodSettings(prior_gain=-1.0)
    with pytest.raises(InvalidInputError, match="method.num_updates"):
        jh.MethodSettings(num_updates=2.5)


def test_registry_takes_a_new_method(planar):
    robot, demos, policy = planar

    @jh.register_method("double_theta0_for_test")
    def _m(ctx, model, problem, key):
        return jh.get_method("theta0")(ctx, model, problem, key)

    try:
        assert "double_theta0_for_test" in jh.registered_methods()
        goal = demos.cartesian[0, -1]
        a = policy.adapt(goal, method="double_theta0_for_test")
        b = policy.adapt(goal, method="theta0")
        np.testing.assert_array_equal(a.q, b.q)
    finally:
        jh.methods.registry._REGISTRY.pop("double_theta0_for_test")


def test_builders_keep_float64_under_x64():
    code = """
import jax; jax.config.update("jax_enable_x64", True)
import numpy as np, jaxhybrid as jh
from tests.test_policy import _planar_demos
robot = jh.planar_arm(3)
demos = _planar_demos(robot)
p = jh.HybridPolicy.fit(demos, robot, num_components=2, settings=jh.MethodSettings(num_updates=2, num_rollouts=4))
leaves = jax.tree.leaves(p.model) + jax.tree.leaves(p.params)
assert all(l.dtype == np.float64 for l in leaves if np.issubdtype(l.dtype, np.floating)), set(l.dtype for l in leaves)
r = p.adapt(demos.cartesian[0, -1], method="hybrid")
assert r.q.dtype == np.float64 and r.cost.total.dtype == np.float64
print("ok")
"""
    import subprocess
    import sys
    from pathlib import Path

    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         cwd=Path(__file__).resolve().parents[1], timeout=600)
    assert out.returncode == 0, out.stderr[-3000:]
    assert "ok" in out.stdout


def test_numeric_settings_are_traced_not_compiled_in(planar):
    """c and sigma_eps reach the compiled method as arguments: a multirun over c compiles once, and
    each c still gives its own result (the search really sees it)."""
    import dataclasses

    _, demos, policy = planar
    goal = demos.cartesian[0, -1] + np.array([0.01, 0.0, 0.0])
    key = jax.random.key(0)
    key_settings = jh.methods.registry.program_settings(SETTINGS)

    def hybrid_programs():
        return [fn for (method, settings, batched), fn in policy._compiled.items()
                if method == "hybrid" and settings == key_settings and not batched]

    runs = [policy.adapt(goal, key, method="hybrid", settings=dataclasses.replace(SETTINGS, c=3.0, sigma_eps=1e-4))]
    (program,) = hybrid_programs()
    # JAX keeps one executable cache per function: other policies of this process (other tests) add their
    # shapes to it, so the check is that the second setting adds nothing
    compiled_before = program._cache_size()
    runs.append(policy.adapt(goal, key, method="hybrid", settings=dataclasses.replace(SETTINGS, c=30.0, sigma_eps=1e-2)))
    assert len(hybrid_programs()) == 1 and program._cache_size() == compiled_before
    assert not np.allclose(runs[0].theta, runs[1].theta)
    # the same run with the context closed over (constants compiled in) gives the same numbers
    ctx = policy.context(dataclasses.replace(SETTINGS, c=30.0, sigma_eps=1e-2))
    closed = jax.jit(lambda m, p, k: jh.methods.registry.get_method("hybrid")(ctx, m, p, k))(policy.model, policy.problem(goal), key)
    np.testing.assert_allclose(closed.theta, runs[1].theta, rtol=1e-5, atol=1e-7)
    np.testing.assert_allclose(closed.q, runs[1].q, rtol=1e-5, atol=1e-6)


def test_save_keeps_the_name_and_never_overwrites_silently(planar, tmp_path):
    _, _, policy = planar
    first = policy.save(tmp_path / "pour_v1.5")
    assert first.name == "pour_v1.5.npz"
    second = policy.save(tmp_path / "pour_v1.6")
    assert second.name == "pour_v1.6.npz" and first.exists()
    with pytest.raises(InvalidInputError, match="pour_v1.5.npz exists"):
        policy.save(tmp_path / "pour_v1.5")
    assert policy.save(tmp_path / "pour_v1.5.npz", overwrite=True) == first


def test_load_refuses_damaged_arrays_and_a_changed_robot(planar, tmp_path):
    robot, _, policy = planar
    path = policy.save(tmp_path / "ok.npz")
    with np.load(path) as data:
        arrays = {k: data[k] for k in data.files}
    for name in ("model.precisions", "model.joint_affine.offset"):
        key = next(k for k in arrays if k.startswith(name))
        bad = dict(arrays)
        bad[key] = arrays[key].copy()
        bad[key].flat[0] = np.nan
        np.savez(tmp_path / "bad.npz", **bad)
        with pytest.raises(InvalidInputError, match=f"bad.npz: array '{key}' holds NaN"):
            HybridPolicy.load(tmp_path / "bad.npz")
    bad = dict(arrays)
    bad["model.precisions"] = -arrays["model.precisions"]
    np.savez(tmp_path / "neg.npz", **bad)
    with pytest.raises(InvalidInputError, match="not symmetric positive definite"):
        HybridPolicy.load(tmp_path / "neg.npz")
    assert HybridPolicy.load(path, robot=robot).num_dofs == 3  # the same robot is fine
    longer = jh.load_robot(jh.kinematics.robot.planar_xml(3, link_length=0.5), ee="ee")
    with pytest.raises(InvalidInputError, match="changed: link offsets"):
        HybridPolicy.load(path, robot=longer)


def test_demos_in_other_units_get_a_warning_naming_the_likely_cause():
    robot = jh.planar_arm(3)
    demos = _planar_demos(robot)
    in_degrees = demos._replace(joints=np.degrees(demos.joints) + 90.0)
    with pytest.warns(DataWarning, match="in degrees"):
        with pytest.raises(JaxHybridError):  # the demos' mean start posture is then beyond the limits
            HybridPolicy.fit(in_degrees, robot, num_components=2)
    import warnings

    in_mm = demos._replace(cartesian=demos.cartesian * 1000.0)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            HybridPolicy.fit(in_mm, robot, num_components=2)
        except JaxHybridError:
            pass
    assert any("are they in mm or cm" in str(w.message) for w in caught)
