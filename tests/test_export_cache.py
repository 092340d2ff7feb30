"""Traced programs kept on disk: equal results, no retrace on a hit, damaged files ignored."""

import jax
import jax.numpy as jnp
import numpy as np

from jaxhybrid.kinematics import ik
from jaxhybrid.app.export_cache import compile_exported
from jaxhybrid.kinematics.nullspace import ConstantVelocity
from jaxhybrid.kinematics.robot import planar_arm


def _setup():
    kin = planar_arm(3).chain()
    calls = {"n": 0}

    def fn(kin, key, thetas, path):
        calls["n"] += 1
        eps = 0.01 * jax.random.normal(key, thetas.shape)
        res = ik.ik_pass_batch(kin, jnp.asarray([0.3, -0.4, 0.5]), path, thetas + eps, ConstantVelocity(3),
                               jnp.ones(path.shape[0]), 0.01, ik.make_ik_params())
        return {"q": res.q_final, "err": res.final_error}

    p0 = np.asarray(kin.fk(jnp.asarray([0.3, -0.4, 0.5])))
    path = jnp.asarray(ik.straight_path(p0, p0 + [0.02, -0.03, 0.0], 12), jnp.float32)
    args = (kin, jax.random.key(3), jnp.zeros((5, 3)), path)
    return fn, args, calls


def test_exported_program_equals_jit_and_is_not_traced_again(tmp_path):
    fn, args, calls = _setup()
    want = jax.jit(fn)(*args)
    first, hit = compile_exported(fn, args, name="ik", key="k", folder=tmp_path)
    assert not hit and len(list(tmp_path.glob("ik-*.jaxexport"))) == 1
    traced = calls["n"]
    second, hit = compile_exported(fn, args, name="ik", key="k", folder=tmp_path)
    assert hit and calls["n"] == traced  # the Python function was not traced again
    for out in (first(*args), second(*args)):
        np.testing.assert_allclose(out["q"], want["q"], rtol=1e-6, atol=1e-7)
        np.testing.assert_allclose(out["err"], want["err"], rtol=1e-6, atol=1e-9)
    # other numbers of the same shapes run the same program; another key is another program
    other = (planar_arm(3).chain(), jax.random.key(4), jnp.full((5, 3), 0.1), args[3])
    np.testing.assert_allclose(second(*other)["q"], jax.jit(fn)(*other)["q"], rtol=1e-6, atol=1e-7)
    compile_exported(fn, args, name="ik", key="another config", folder=tmp_path)
    assert len(list(tmp_path.glob("ik-*.jaxexport"))) == 2


def test_damaged_program_file_is_ignored_and_rewritten(tmp_path):
    fn, args, _ = _setup()
    compile_exported(fn, args, name="ik", key="k", folder=tmp_path)
    (path,) = tmp_path.glob("ik-*.jaxexport")
    path.write_bytes(b"not a program")
    out, hit = compile_exported(fn, args, name="ik", key="k", folder=tmp_path)
    assert not hit
    np.testing.assert_allclose(out(*args)["q"], jax.jit(fn)(*args)["q"], rtol=1e-6, atol=1e-7)
    assert compile_exported(fn, args, name="ik", key="k", folder=tmp_path)[1]


def test_a_file_naming_other_classes_is_refused_not_run(tmp_path):
    """The program files are read with an unpickler limited to jax / jaxhybrid classes."""
    import os
    import pickle

    fn, args, _ = _setup()
    compile_exported(fn, args, name="ik", key="k", folder=tmp_path)
    (path,) = tmp_path.glob("ik-*.jaxexport")
    marker = tmp_path / "ran"

    class Evil:
        def __reduce__(self):
            return os.system, (f"touch {marker}",)

    path.write_bytes(pickle.dumps({"exported": b"", "out_tree": Evil()}))
    out, hit = compile_exported(fn, args, name="ik", key="k", folder=tmp_path)
    assert not hit and not marker.exists()
    np.testing.assert_allclose(out(*args)["q"], jax.jit(fn)(*args)["q"], rtol=1e-6, atol=1e-7)


def test_the_source_digest_covers_every_layer():
    """A change in any subpackage (the kinematics, a method, a primitive) must miss the cache."""
    from jaxhybrid.app import export_cache

    names = {str(p.relative_to(export_cache.PACKAGE_ROOT)) for p in export_cache.source_files()}
    for f in ("kinematics/chain.py", "methods/hybrid.py", "primitives/dmp.py", "app/policy.py", "cli.py"):
        assert f in names, f

