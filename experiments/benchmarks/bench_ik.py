"""Benchmark of the null-space IK pass on COMAN's 10-DoF chain (700 steps) vs a MuJoCo C + NumPy loop.

Reports, per backend/variant and batch size H: compile time (``lower().compile()``), median run
time of several runs, time per sequential step and per rollout-step. Runs on CPU or GPU unchanged.

    python experiments/benchmarks/bench_ik.py --H 1 16 1024 4096 --backend both --out results.json
"""

from __future__ import annotations

import argparse
import json
import platform
import time

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))  # run from a clone without installing

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from jaxhybrid.kinematics import ik
from jaxhybrid.kinematics.nullspace import ConstantVelocity
from jaxhybrid.paper.coman import COMAN_GOALS, coman


def _median_time(fn, runs: int) -> float:
    times = []
    for _ in range(runs):
        t = time.perf_counter()
        jax.block_until_ready(fn())
        times.append(time.perf_counter() - t)
    return float(np.median(times))


def mujoco_c_loop(robot, path, theta, dt, params) -> float:
    """The peer: Python loop over mj_kinematics + mj_jacSite + NumPy pinv; seconds per step."""
    m, d = robot.model, mujoco.MjData(robot.model)
    d.qpos[:] = robot.full_qpos(robot.q_start)
    adr, dof = list(robot.qpos_adr), list(robot.dof_adr)
    jacp = np.zeros((3, m.nv))
    q = robot.q_start.copy()
    t = time.perf_counter()
    for n in range(1, len(path)):
        d.qpos[adr] = q
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        mujoco.mj_jacSite(m, d, jacp, None, robot.ee_id)
        jac = jacp[:, dof]
        pinv = np.linalg.pinv(jac)
        q = q + pinv @ (path[n] - d.site_xpos[robot.ee_id]) + (theta - pinv @ (jac @ theta)) * dt
    return (time.perf_counter() - t) / (len(path) - 1)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--H", type=int, nargs="+", default=[1, 16, 1024, 4096])
    parser.add_argument("--backend", choices=["chain", "mjx", "both"], default="both")
    parser.add_argument("--steps", type=int, default=700)
    parser.add_argument("--runs", type=int, default=5)
    parser.add_argument("--mjx-max-H", type=int, default=16, help="largest H timed with MJX")
    parser.add_argument("--variants", nargs="+", choices=["batch-last", "vmap"], default=["batch-last", "vmap"],
                        help="chain variants to time (MJX always runs vmap)")
    parser.add_argument("--unroll", choices=["auto", "rolled", "unrolled", "both"], default="auto",
                        help="the chain walk over the joints: the backend's default, a loop, fully unrolled, or both")
    parser.add_argument("--out", default=None)
    args = parser.parse_args(argv)

    robot = coman()
    kin_chain = robot.chain()
    start, _ = robot.reference_fk_and_jacobian(robot.q_start)
    n = args.steps
    path_np = ik.straight_path(start, COMAN_GOALS[0], n)
    path, phase = jnp.asarray(path_np, jnp.float32), jnp.linspace(1.0, 0.0, n)
    q0 = jnp.asarray(robot.q_start, jnp.float32)
    nsp, dt, params = ConstantVelocity(10), 0.01, ik.make_ik_params()
    meta = dict(device=str(jax.devices()[0]), platform=jax.default_backend(), jax=jax.__version__,
                mujoco=mujoco.__version__, cpu=platform.processor() or platform.machine(), dtype="float32",
                steps=n, dofs=robot.num_dofs)
    print(json.dumps(meta))
    rows = []
    peer = mujoco_c_loop(robot, path_np, np.full(10, 0.05), dt, params)
    rows.append(dict(variant="mujoco-c-python-loop", H=1, compile_s=0.0, run_s=peer * (n - 1),
                     us_per_step=peer * 1e6, ns_per_rollout_step=peer * 1e9))

    def variants(kin, tag):
        yield f"{tag}/batch-last", lambda th: ik.ik_pass_batch(kin, q0, path, th, nsp, phase, dt, params)
        yield f"{tag}/vmap", jax.vmap(lambda th: ik.ik_pass(kin, q0, path, th, nsp, phase, dt, params,
                                                            store_trajectory=False))

    from jaxhybrid.kinematics import chain as _chain

    backends = []
    if args.backend in ("chain", "both"):
        modes = {"auto": [None], "rolled": [1], "unrolled": [True], "both": [1, True]}[args.unroll]
        for mode in modes:
            tag = "chain" if mode is None else f"chain-{'unrolled' if mode is True else 'rolled'}"
            backends.append((tag, kin_chain, mode))
    if args.backend in ("mjx", "both"):
        backends.append(("mjx", robot.mjx(), None))
    default_unroll = _chain.joint_unroll
    for tag, kin, mode in backends:
        _chain.joint_unroll = default_unroll if mode is None else (lambda mode=mode: mode)
        for h in args.H:
            if tag == "mjx" and h > args.mjx_max_H:
                continue
            thetas = 0.05 * jax.random.normal(jax.random.key(0), (h, nsp.num_params))
            for name, fn in variants(kin, tag):
                if tag == "mjx" and name.endswith("batch-last"):
                    continue  # MJX falls back to vmap
                if tag.startswith("chain") and name.split("/")[1] not in args.variants:
                    continue
                t = time.perf_counter()
                compiled = jax.jit(fn).lower(thetas).compile()
                comp = time.perf_counter() - t
                res = compiled(thetas)
                run = _median_time(lambda: compiled(thetas), args.runs if tag.startswith("chain") else 1)
                row = dict(variant=name, H=h, compile_s=comp, run_s=run, us_per_step=run / (n - 1) * 1e6,
                           ns_per_rollout_step=run / (n - 1) / h * 1e9,
                           max_final_error_m=float(jnp.max(res.final_error)))
                rows.append(row)
                print(json.dumps(row))
    print(f"\n{'variant':24s} {'H':>8s} {'compile s':>9s} {'run ms':>9s} {'us/step':>9s} {'ns/rollout-step':>15s}")
    for r in rows:
        print(f"{r['variant']:24s} {r['H']:8d} {r['compile_s']:9.2f} {r['run_s'] * 1e3:9.2f} "
              f"{r['us_per_step']:9.2f} {r['ns_per_rollout_step']:15.1f}")
    if args.out:
        with open(args.out, "w") as f:
            json.dump(dict(meta=meta, rows=rows), f, indent=1)


if __name__ == "__main__":
    main()
