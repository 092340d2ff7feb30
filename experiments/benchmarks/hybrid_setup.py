"""Shared set-up of the hybrid benchmarks: the paper's hand-shake model and a batched search."""

import functools
import os
import sys

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", ".."))

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

from jaxhybrid.methods import hybrid  # noqa: E402
from jaxhybrid.paper.experiment import DEFAULTS, make_goal_search, make_nullspace, merge, setup, versions  # noqa: E402
from jaxhybrid.methods.search import SearchConfig, make_search_params  # noqa: E402


@functools.lru_cache(maxsize=1)
def _setup():
    cfg = merge(DEFAULTS, {})
    return cfg, setup(cfg)


def build(num_rollouts=32, num_updates=250, backend="chain", **kernel_options):
    """``backend``: "chain" (XLA, the default) or "pallas" (the IK pass as one kernel, jaxhybrid.kinematics.pallas)."""
    cfg, (robot, kin, teacher, demos, demo_goals, model, em_info, params, hconfig) = _setup()
    if backend == "pallas":
        from jaxhybrid.kinematics.pallas import PallasKinematics  # noqa: E402

        kin = PallasKinematics.from_chain(kin, **kernel_options)
    elif backend != "chain":
        raise ValueError(f"backend: unknown {backend!r}; valid: chain, pallas")
    nspace = make_nullspace(cfg["nullspace"], robot)
    sparams = make_search_params(nspace.num_params, c=3.0, sigma_eps=1e-4)
    sconfig = SearchConfig(num_rollouts, num_updates)

    search = make_goal_search(kin, model, nspace, params, hconfig, sparams, sconfig)

    def optimise(keys, goals):
        """Whole optimisation for a batch of goals (B,3) with keys (B,): final thetas (B, P)."""
        def one(key, goal):
            theta, trace = search(key, jnp.zeros(nspace.num_params), hybrid.make_problem(model, goal, hconfig))
            return theta, trace.cost[-1]
        return jax.vmap(one)(keys, goals)

    num_steps = model.joint.phase.shape[0]
    return optimise, np.asarray(cfg["task"]["demo_goal"]), num_steps


def random_goals(center, num, seed=0, radius=0.05):
    rng = np.random.default_rng(seed)
    return jnp.asarray(center + rng.uniform(-radius, radius, (num, 3)), jnp.float32)


def env_info():
    info = versions()
    info["dtype"] = "float32"
    return info
