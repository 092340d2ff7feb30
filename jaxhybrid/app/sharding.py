"""Batch sharding across every local accelerator through ``jax.sharding`` (no hand-written comms).

A 1-D mesh over the batch axis: every batched input is laid out with its leading axis split over
the devices, the vmapped function is jitted once, and GSPMD runs each shard where it lives. The
batch is padded to a multiple of the device count with copies of its last element and trimmed
afterwards, so any batch size works and results equal the single-device run.

Examples:
    >>> import jax.numpy as jnp
    >>> f = shard_batched(lambda x: x ** 2)
    >>> f(jnp.arange(5.0)).tolist()
    [0.0, 1.0, 4.0, 9.0, 16.0]
"""

from __future__ import annotations

from typing import Callable, Sequence

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

BATCH_AXIS = "batch"


def batch_mesh(devices: Sequence | None = None) -> Mesh:
    """A 1-D mesh named ``"batch"`` over ``devices`` (default: all local devices)."""
    devices = list(jax.local_devices() if devices is None else devices)
    return Mesh(np.asarray(devices), (BATCH_AXIS,))


def _pad(x, multiple):
    n = x.shape[0]
    extra = (-n) % multiple
    if extra == 0:
        return x
    return jnp.concatenate([x, jnp.repeat(x[-1:], extra, axis=0)], axis=0)


def shard_batched(fn: Callable, mesh: Mesh | None = None) -> Callable:
    """Wrap ``fn`` (whose array arguments all carry the batch as their leading axis, e.g. a
    ``jax.vmap``-ed optimisation over goals) so that the batch is split across ``mesh``.

    Returns a function with the same signature; outputs keep the batch as leading axis, trimmed to
    the input batch size. Leaves of non-array type are passed through as static.
    """
    mesh = mesh or batch_mesh()
    num = mesh.devices.size
    sharding = NamedSharding(mesh, PartitionSpec(BATCH_AXIS))
    jitted = jax.jit(fn, out_shardings=sharding)

    def wrapped(*args):
        leaves = jax.tree.leaves(args)
        if not leaves:
            return jitted(*args)
        size = leaves[0].shape[0]
        padded = jax.tree.map(lambda a: jax.device_put(_pad(jnp.asarray(a), num), sharding), args)
        out = jitted(*padded)
        return jax.tree.map(lambda a: a[:size], out)

    return wrapped
