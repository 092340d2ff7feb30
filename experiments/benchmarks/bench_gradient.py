"""The gradient variant's cost: value_and_grad of J through the IK pass, chain vs MJX kinematics.

    python experiments/benchmarks/bench_gradient.py --steps 100 --runs 5 --out grad_cpu.json

COMAN (10 DoF), the teacher's hand-shake demos resampled to ``--steps`` samples, one goal.
Reports compile time apart and the median of ``--runs`` calls after a warm-up, per backend, in one
run (the machine is shared; compare the two numbers of the same run).
"""

import argparse
import json
import platform
import time

import jax
import jax.numpy as jnp
import numpy as np

import jaxhybrid as jh
from jaxhybrid.methods import hybrid


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--steps", type=int, default=100)
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--out", default=None)
    args = ap.parse_args()
    robot = jh.coman()
    teacher = jh.coman_teacher(robot, "handshake", duration=7.0, num_steps=args.steps)
    t, x, q, _ = teacher.demonstrations([0.25, -0.2, 0.15], 4)
    demos = jh.make_demonstrations(list(t), list(x), list(q))
    rows = {"device": str(jax.devices()[0]), "jax": jax.__version__, "dtype": "float32", "steps": args.steps,
            "python": platform.python_version()}
    for backend in ("chain", "mjx"):
        pol = jh.HybridPolicy.fit(demos, robot, tau=7.0, q_start="robot", kinematics=backend)
        problem = pol.problem(np.array([0.35, -0.2, 0.2]))
        cost = lambda th: hybrid.evaluate_rollout(pol.kin, pol.model, problem, th, pol.nullspace, pol.params,  # noqa: E731
                                                  pol.config).cost.total
        fn = jax.jit(jax.value_and_grad(cost))
        theta = jnp.zeros(pol.nullspace.num_params)
        t0 = time.perf_counter()
        compiled = fn.lower(theta).compile()
        compile_s = time.perf_counter() - t0
        jax.block_until_ready(compiled(theta))
        times = []
        for _ in range(args.runs):
            t0 = time.perf_counter()
            jax.block_until_ready(compiled(theta))
            times.append(time.perf_counter() - t0)
        rows[backend] = {"compile_s": compile_s, "median_s": float(np.median(times)),
                         "per_step_us": float(np.median(times)) / args.steps * 1e6}
        print(backend, rows[backend], flush=True)
    rows["mjx_over_chain"] = rows["mjx"]["median_s"] / rows["chain"]["median_s"]
    print(json.dumps(rows, indent=2))
    if args.out:
        with open(args.out, "w") as fh:
            json.dump(rows, fh, indent=2)


if __name__ == "__main__":
    main()
