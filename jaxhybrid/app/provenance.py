"""Where a result came from: the versions of Python, the libraries and the device, written into every
result file (``metrics.json``, sweep and random-goal results)."""

from __future__ import annotations

import platform
from importlib import metadata

import jax


def versions() -> dict:
    """Python, platform, the versions of the libraries a result depends on, and the first JAX device."""
    out = {"python": platform.python_version(), "platform": platform.platform()}
    for pkg in ("jax", "jaxlib", "mujoco", "mujoco-mjx", "optax", "numpy", "evosax", "hydra-core"):
        try:
            out[pkg] = metadata.version(pkg)
        except metadata.PackageNotFoundError:
            out[pkg] = None
    out["device"] = str(jax.devices()[0])
    return out
