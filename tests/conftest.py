"""Test configuration: strict JAX settings and the optional ``../shared`` data folder."""

import atexit
import os
import shutil
import tempfile
from pathlib import Path

import jax
import pytest

jax.config.update("jax_numpy_rank_promotion", "raise")

# One compilation cache for the whole run: both xdist workers and every command-line child the tests
# start (they find it in $JAXHYBRID_TEST_CACHE), so a program that several tests, processes or children
# compile (the tiny command-line runs, a loaded policy's rollout) is compiled once and read back after.
# JAX locks the folder around each read and write when the cache has a size bound (cli.share_compile_cache),
# which makes it safe to share between processes. The controller (or a run without xdist) makes the
# folder and removes it at exit; the workers inherit its name.
_JIT_CACHE = os.environ.get("JAXHYBRID_TEST_CACHE")
if not _JIT_CACHE:
    _JIT_CACHE = tempfile.mkdtemp(prefix="jaxhybrid-test-jit-")
    os.environ["JAXHYBRID_TEST_CACHE"] = _JIT_CACHE
    atexit.register(shutil.rmtree, _JIT_CACHE, True)
jax.config.update("jax_compilation_cache_dir", _JIT_CACHE)
jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.5)
jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
from jaxhybrid.cli import share_compile_cache  # noqa: E402

share_compile_cache()

# xdist runs whole files per worker (pyproject: --dist loadfile), so module fixtures are built once;
# the files that take longest go first so the two workers end together (longest-first, from a full
# run's --durations on 2 cores). pyproject passes --no-loadscope-reorder: xdist's default reorders the
# files by their number of tests, which put the slow one-test files (submitit, panda, mjx) last.
_FIRST = ("test_readme.py", "test_resume.py", "test_pallas_cost.py", "test_pose_pipeline.py", "test_model_selection.py",
          "test_examples.py", "test_policy.py", "test_submitit.py", "test_experiment.py", "test_pose_ik.py",
          "test_sweep.py", "test_methods_mjx.py", "test_ik.py", "test_gmm_weighted.py", "test_axis_cone.py",
          "test_cli.py", "test_reliability_more.py", "test_panda_demos.py", "test_limits_ik.py", "test_pallas_ik.py",
          "test_evaluate.py", "test_kinematics.py", "test_run_outputs.py", "test_fusion.py", "test_variants.py",
          "test_pose_six_dof.py", "test_render.py", "pdmp.py", "test_search.py", "test_export_cache.py", "test_view.py",
          "test_gmm.py", "test_qdmp.py", "test_quaternion.py", "test_hybrid.py", "test_dmp.py")


def pytest_collection_modifyitems(items):
    rank = {name: i for i, name in enumerate(_FIRST)}
    items.sort(key=lambda item: rank.get(Path(str(item.fspath)).name, len(_FIRST)))  # stable: order kept within

_REPO = Path(__file__).resolve().parents[1]


def shared_data_dir() -> Path | None:
    """The ``shared/data`` folder beside the clone (or ``$JAXHYBRID_SHARED/data``), if present."""
    root = Path(os.environ.get("JAXHYBRID_SHARED", _REPO.parent / "shared"))
    data = root / "data"
    return data if data.is_dir() else None


@pytest.fixture
def shared_data() -> Path:
    """Path of ``../shared/data``; the test is skipped cleanly when it is absent (a user's clone)."""
    data = shared_data_dir()
    if data is None:
        pytest.skip("../shared/data is not present (only CI and developers have it)")
    return data
