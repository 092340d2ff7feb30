"""Test configuration: strict JAX settings, one compilation cache per session, the ``../shared`` data folder.

One persistent JAX compilation cache serves the whole test session: the xdist controller (or the
only process, with ``-n 0``) creates a fresh temporary folder before any test runs and names it in
``$JAXHYBRID_TEST_CACHE``; the workers inherit the variable, and so do the subprocesses the tests
start (the CLI's ``$JAXHYBRID_CACHE_DIR`` points there too). A program that several tests or
processes compile identically is then compiled once. ``$JAXHYBRID_TEST_CACHE`` set beforehand
names a lasting folder instead (repeated local runs); it is never deleted.
"""

import os
import shutil
import tempfile
from pathlib import Path

import jax
import pytest

jax.config.update("jax_numpy_rank_promotion", "raise")

_REPO = Path(__file__).resolve().parents[1]
_CACHE_ENV = "JAXHYBRID_TEST_CACHE"
_OWNED_ENV = "JAXHYBRID_TEST_CACHE_OWNED"  # set where this session created (and later removes) the folder


def _session_cache() -> str:
    """The session's compilation-cache folder: inherited from the controller, else created here."""
    folder = os.environ.get(_CACHE_ENV)
    if not folder:
        folder = tempfile.mkdtemp(prefix="jaxhybrid_test_jax_cache_")
        os.environ[_CACHE_ENV] = folder
        os.environ[_OWNED_ENV] = str(os.getpid())
    os.makedirs(folder, exist_ok=True)
    os.environ.setdefault("JAXHYBRID_CACHE_DIR", folder)  # subprocesses running the CLI without their own
    return folder


# at import, before any test module compiles (the controller imports this before it starts workers)
_CACHE_DIR = _session_cache()
jax.config.update("jax_compilation_cache_dir", _CACHE_DIR)
jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)  # small programs too: many per test
jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)


def pytest_unconfigure(config):
    """The controller removes the folder it created (workers and a lasting folder: left alone)."""
    if not hasattr(config, "workerinput") and os.environ.get(_OWNED_ENV) == str(os.getpid()):
        shutil.rmtree(_CACHE_DIR, ignore_errors=True)


#: test files whose tests take longest (compiles of the COMAN rollout, CLI subprocesses), run first so that
#: xdist's workers do not end the session on one long file while the other waits; the rest keep their order
_SLOW_FIRST = ("test_resume.py", "test_experiment.py", "test_hybrid.py", "test_readme.py", "test_methods_mjx.py",
               "test_ik.py", "test_policy.py", "test_cli.py", "test_pose_pipeline.py", "test_pose_ik.py")


def pytest_collection_modifyitems(session, config, items):
    """Slowest files first (a stable sort: the same order in every xdist worker, as xdist requires)."""
    rank = {name: i for i, name in enumerate(_SLOW_FIRST)}
    items.sort(key=lambda item: rank.get(item.path.name, len(rank)))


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
