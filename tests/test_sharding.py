"""Sharding over several (virtual) devices gives the single-device result."""

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from jaxhybrid.app.sharding import batch_mesh, shard_batched

REPO = Path(__file__).resolve().parents[1]


def test_single_device_equals_plain():
    f = lambda x, y: jnp.sin(x) * y[:, None]  # noqa: E731
    x = jnp.arange(21.0).reshape(7, 3)
    y = jnp.linspace(0, 1, 7)
    np.testing.assert_array_equal(np.asarray(shard_batched(f)(x, y)), np.asarray(jax.jit(f)(x, y)))
    assert batch_mesh().devices.size == len(jax.local_devices())


SCRIPT = textwrap.dedent(
    """
    import jax, jax.numpy as jnp, numpy as np
    from jaxhybrid.app.sharding import shard_batched, batch_mesh
    from jaxhybrid.methods.search import SearchConfig, make_search_params, run_search
    assert len(jax.devices()) == 4, jax.devices()
    target = jnp.linspace(-1, 1, 30).reshape(10, 3)         # 10 "goals": not a multiple of 4
    params = make_search_params(3, c=3.0, sigma_eps=1e-2)
    config = SearchConfig(8, 20)
    def optimise(keys, goals):
        def one(key, goal):
            return run_search(key, lambda th: jnp.sum((th - goal) ** 2, -1), jnp.zeros(3), params, config)[0]
        return jax.vmap(one)(keys, goals)
    keys = jax.random.split(jax.random.key(0), 10)
    plain = jax.jit(optimise)(keys, target)
    sharded_fn = shard_batched(optimise)
    sharded = sharded_fn(keys, target)
    assert len(sharded.sharding.device_set) == 4, sharded.sharding
    np.testing.assert_allclose(np.asarray(sharded), np.asarray(plain), rtol=1e-6, atol=1e-7)
    print("OK")
    """
)


def test_four_virtual_devices_match_single_device():
    env = dict(os.environ)
    env["XLA_FLAGS"] = env.get("XLA_FLAGS", "") + " --xla_force_host_platform_device_count=4"
    env["JAX_PLATFORMS"] = "cpu"
    env["PYTHONPATH"] = str(REPO) + os.pathsep + env.get("PYTHONPATH", "")
    res = subprocess.run([sys.executable, "-c", SCRIPT], env=env, capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stdout + res.stderr
    assert "OK" in res.stdout
