"""Scaling of the batched optimisation across the GPUs of one host (jax.sharding, batch mesh).

    python experiments/benchmarks/bench_sharding.py --total 1024 --per-device 256 --updates 50

For every device count n in 1, 2, 4, 8 (up to what the host has): fixed total batch (strong
scaling) and fixed per-device batch (weak scaling); median wall of ``--repeats`` runs after warm-up,
compile time separately, efficiency = speed-up / n (strong) or t1 / tn (weak).
On a CPU host, test it with XLA_FLAGS=--xla_force_host_platform_device_count=4.
"""

import argparse
import json
import time

import jax
import numpy as np

from hybrid_setup import build, env_info, random_goals
from jaxhybrid.app.sharding import batch_mesh, shard_batched


def timed(fn, *args, repeats):
    t0 = time.perf_counter()
    jax.block_until_ready(fn(*args))
    first = time.perf_counter() - t0
    walls = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(fn(*args))
        walls.append(time.perf_counter() - t0)
    return first, float(np.median(walls))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--total", type=int, default=1024)
    ap.add_argument("--per-device", type=int, default=256)
    ap.add_argument("--rollouts", type=int, default=32)
    ap.add_argument("--updates", type=int, default=50)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--out", default=None)
    args = ap.parse_args()
    optimise, center, num_steps = build(args.rollouts, args.updates)
    devices = jax.local_devices()
    counts = [n for n in (1, 2, 4, 8) if n <= len(devices)]
    rows = []
    for mode, batch_of in (("strong", lambda n: args.total), ("weak", lambda n: args.per_device * n)):
        base = None
        for n in counts:
            b = batch_of(n)
            fn = shard_batched(optimise, batch_mesh(devices[:n]))
            goals = random_goals(center, b)
            keys = jax.random.split(jax.random.key(0), b)
            first, wall = timed(fn, keys, goals, repeats=args.repeats)
            base = wall if base is None else base
            eff = (base / wall) / n if mode == "strong" else base / wall
            steps = b * (args.rollouts + 1) * args.updates * num_steps
            row = {"mode": mode, "devices": n, "batch": b, "first_call_s": first, "wall_s": wall,
                   "efficiency": eff, "rollout_steps_per_s": steps / wall}
            rows.append(row)
            print(json.dumps(row), flush=True)
    if args.out:
        with open(args.out, "w") as fh:
            json.dump({"env": env_info(), "rows": rows}, fh, indent=2)


if __name__ == "__main__":
    main()
