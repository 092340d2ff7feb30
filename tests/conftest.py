"""Test configuration: strict JAX settings and the optional ``../shared`` data folder."""

import os
from pathlib import Path

import jax
import pytest

jax.config.update("jax_numpy_rank_promotion", "raise")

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
