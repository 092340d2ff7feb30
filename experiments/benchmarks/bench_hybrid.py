"""Throughput of the whole optimisation: B goals x H rollouts x U updates in one call.

    python experiments/benchmarks/bench_hybrid.py --goals 1 8 --updates 10 --out hybrid_cpu.json
    python experiments/benchmarks/bench_hybrid.py --goals 1024 --updates 250      # the GPU figure
    python experiments/benchmarks/bench_hybrid.py --goals 1 1024 --updates 250 --backend pallas
    python experiments/benchmarks/bench_hybrid.py --goals 1 1024 --updates 250 --backend pallas --pallas-cost xla fused

``--pallas-cost`` (Pallas rows only): ``split`` = an IK kernel then a cost kernel with the steps spread
over ``--cost-step-blocks`` programs (the default of the Pallas backend), ``fused`` = the IK pass and the
cost's per-step increments in one kernel, ``xla`` = the kernel for the IK pass only, the cost as XLA
(jaxhybrid.kinematics.pallas_cost). Several values give one row each in the same process.

Reports compile time separately, the median wall time of ``--repeats`` runs after warm-up, and
rollout-steps per second = B * (H + 1) * U * N / wall (N = 700 IK steps per rollout; the cost's
per-step increments are evaluated in parallel on top and are not counted).
"""

import argparse
import json
import time

import jax
import numpy as np

from hybrid_setup import build, env_info, random_goals


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--goals", type=int, nargs="+", default=[1, 8])
    ap.add_argument("--rollouts", type=int, default=32)
    ap.add_argument("--updates", type=int, default=10)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--backend", choices=["chain", "pallas"], nargs="+", default=["chain"])
    ap.add_argument("--max-timed-s", type=float, default=None,
                    help="stop repeating once the timed runs of one size took this long (at least one run)")
    ap.add_argument("--block-lanes", type=int, default=128, help="Pallas: rollouts per kernel program")
    ap.add_argument("--num-warps", type=int, default=4, help="Pallas: warps per kernel program")
    ap.add_argument("--pallas-cost", choices=["split", "fused", "xla"], nargs="+", default=["split"],
                    help="Pallas: where the cost's per-step increments run (one row each)")
    ap.add_argument("--cost-step-blocks", type=int, default=16, help="Pallas, --pallas-cost split: programs per lane block")
    ap.add_argument("--out", default=None)
    args = ap.parse_args()
    rows = []
    for backend in args.backend:
        for cost in (args.pallas_cost if backend == "pallas" else [None]):
            rows += run_backend(args, backend, cost)
    env = env_info()
    env.update(device=str(jax.devices()[0]), platform=jax.default_backend(), jax=jax.__version__)
    result = {"env": env, "rows": rows}
    if args.out:
        with open(args.out, "w") as fh:
            json.dump(result, fh, indent=2)


def run_backend(args, backend, pallas_cost=None):
    opts = {}
    if backend == "pallas":
        opts = dict(block_lanes=args.block_lanes, num_warps=args.num_warps, cost_kernel=pallas_cost)
        if pallas_cost == "split":
            opts["cost_step_blocks"] = args.cost_step_blocks
    optimise, center, num_steps = build(args.rollouts, args.updates, backend, **opts)
    rows = []
    for b in args.goals:
        goals = random_goals(center, b)
        keys = jax.random.split(jax.random.key(0), b)
        t0 = time.perf_counter()
        compiled = jax.jit(optimise).lower(keys, goals).compile()
        compile_s = time.perf_counter() - t0
        jax.block_until_ready(compiled(keys, goals))
        walls = []
        for _ in range(max(1, args.repeats)):
            t0 = time.perf_counter()
            jax.block_until_ready(compiled(keys, goals))
            walls.append(time.perf_counter() - t0)
            if args.max_timed_s is not None and sum(walls) >= args.max_timed_s:
                break
        wall = float(np.median(walls))
        steps = b * (args.rollouts + 1) * args.updates * num_steps
        row = {"backend": backend, **opts, "goals": b, "rollouts": args.rollouts, "updates": args.updates, "compile_s": compile_s,
               "wall_s": wall, "walls_s": walls, "rollout_steps_per_s": steps / wall, "ns_per_rollout_step": wall / steps * 1e9}
        rows.append(row)
        print(json.dumps(row), flush=True)
    return rows


if __name__ == "__main__":
    main()
