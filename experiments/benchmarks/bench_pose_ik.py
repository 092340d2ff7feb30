"""6-D (pose) batched IK pass against the position-only fast path, same process, COMAN and the Sawyer.

For each robot: H rollouts (default 32) x N steps (default 700) of ``pose_ik.pose_ik_pass_batch``
(orientation goal, ``orientation_weight`` 0.5) and of ``ik.ik_pass_batch`` (position only) on the
same path, ConstantVelocity null space, float32; and the cost's per-step increments of H x (N - 1)
states (``pose_ik.pose_ik_increments`` against ``ik.ik_increments``, vmapped over the rollouts).
Compile time (``lower().compile()``) is reported separately. After one warm-up call each, the four
are called in turn ``--runs`` times (interleaved, so that the peers share the machine's load); each
time is the median of its runs, as wall-clock and as process CPU time (which leaves out waiting for a
core on a shared machine). The ratio pose / position per rollout-step is the issue's "within 2x" target.

    python experiments/benchmarks/bench_pose_ik.py --H 32 --steps 700 --runs 7
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))  # run from a clone without installing

import jax
import jax.numpy as jnp
import numpy as np

from jaxhybrid.kinematics import ik
from jaxhybrid.kinematics import pose_ik
from jaxhybrid.primitives import quaternion as qt
from jaxhybrid.demos.datasets import sawyer_robot
from jaxhybrid._files import atomic_write
from jaxhybrid.kinematics.nullspace import ConstantVelocity
from jaxhybrid.paper.coman import coman
from jaxhybrid.kinematics.pose import pose_kinematics


def _interleaved_times(fns, runs: int) -> list[dict]:
    """Wall-clock and process CPU seconds of ``runs`` rounds, each round calling every fn once in turn.

    Interleaving puts the peers under the same load; the process CPU time leaves out the time this
    process waited for a core (the machine is shared), the wall-clock time does not.
    """
    times = [dict(wall=[], cpu=[]) for _ in fns]
    for _ in range(runs):
        for fn, t in zip(fns, times):
            wall, cpu = time.perf_counter(), time.process_time()
            jax.block_until_ready(fn())
            t["cpu"].append(time.process_time() - cpu)
            t["wall"].append(time.perf_counter() - wall)
    return times


def _problem(robot, pkin, num_steps: int):
    """A reachable pose path: 8 cm of hand motion and a 20-degree turn from the start posture."""
    q0 = np.asarray(robot.q_start, dtype=np.float32)
    p0, quat0 = (np.asarray(a, dtype=np.float64) for a in pkin.fk_pose(jnp.asarray(q0)))
    path = ik.straight_path(p0, p0 + np.array([0.04, -0.04, 0.06]), num_steps)
    s = np.linspace(0.0, 1.0, num_steps)[:, None]
    turn = np.array([0.2, -0.15, 0.25]) * np.radians(20.0) / np.linalg.norm([0.2, -0.15, 0.25])
    quats = np.asarray(qt.quat_multiply(qt.quat_exp(s * turn), quat0))
    phase = np.exp(-4.0 * np.linspace(0.0, 1.0, num_steps))
    return q0, path.astype(np.float32), quats.astype(np.float32), phase.astype(np.float32)


def bench_robot(name, robot, num_rollouts, num_steps, runs):
    kin = robot.chain()
    pkin = pose_kinematics(robot, kin)
    q0, path, quats, phase = _problem(robot, pkin, num_steps)
    ns = ConstantVelocity(robot.num_dofs)
    dt = 7.0 / (num_steps - 1)
    thetas = jnp.asarray(np.random.default_rng(0).normal(scale=0.05, size=(num_rollouts, robot.num_dofs)), jnp.float32)
    ik_params, pose_params = ik.make_ik_params(), pose_ik.make_pose_ik_params()

    # kin / pkin closed over (constants fold at trace time), as the library recommends
    def position(th):
        return ik.ik_pass_batch(kin, q0, path, th, ns, phase, dt, ik_params).final_error

    def pose(th):
        r = pose_ik.pose_ik_pass_batch(pkin, q0, path, quats, th, ns, phase, dt, pose_params)
        return r.final_error, r.final_angle_error

    # the cost's per-step IK increments of H rollouts x (N - 1) states, vmapped over the rollouts
    rng = np.random.default_rng(1)
    q_states = jnp.asarray(q0 + 0.05 * rng.normal(size=(num_rollouts, num_steps - 1, robot.num_dofs)), jnp.float32)
    r_states = jnp.asarray(1e-3 * rng.normal(size=(2, num_rollouts, num_steps - 1, 3)), jnp.float32)
    v_states = jnp.asarray(0.05 * rng.normal(size=(num_rollouts, num_steps - 1, robot.num_dofs)), jnp.float32)

    def position_increments(q, r, v):
        return jax.vmap(lambda a, b, c: ik.ik_increments(kin, a, b, c, dt, ik_params))(q, r[0], v)

    def pose_increments(q, r, v):
        return jax.vmap(lambda a, b, c, d: pose_ik.pose_ik_increments(pkin, a, b, c, d, dt, pose_params))(q, r[0], r[1], v)

    out, compiled = {}, {}
    cases = (("position_only", position, (thetas,)), ("pose_6d", pose, (thetas,)),
             ("position_increments", position_increments, (q_states, r_states, v_states)),
             ("pose_increments", pose_increments, (q_states, r_states, v_states)))
    for label, fn, args in cases:
        t = time.perf_counter()
        compiled[label] = jax.jit(fn).lower(*args).compile()
        out[label] = dict(compile_s=time.perf_counter() - t)
        jax.block_until_ready(compiled[label](*args))  # warm-up
    times = _interleaved_times([lambda c=compiled[lab], a=args: c(*a) for lab, _, args in cases], runs)
    per = num_rollouts * (num_steps - 1)
    for (label, _, args), t in zip(cases, times):
        out[label].update(run_s=float(np.median(t["wall"])), cpu_s=float(np.median(t["cpu"])),
                          us_per_rollout_step=float(np.median(t["wall"])) / per * 1e6,
                          cpu_us_per_rollout_step=float(np.median(t["cpu"])) / per * 1e6)
    res = compiled["position_only"](thetas)
    out["position_only"]["max_final_error_m"] = float(jnp.max(res))
    res = compiled["pose_6d"](thetas)
    out["pose_6d"]["max_final_error_m"] = float(jnp.max(res[0]))
    out["pose_6d"]["max_final_angle_error_deg"] = float(np.degrees(jnp.max(res[1])))
    ratio = lambda a, b, key: out[a][key] / out[b][key]  # noqa: E731
    out["ratio_pose_over_position"] = ratio("pose_6d", "position_only", "us_per_rollout_step")
    out["ratio_pose_over_position_cpu"] = ratio("pose_6d", "position_only", "cpu_us_per_rollout_step")
    out["ratio_per_round_median"] = float(np.median(np.array(times[1]["wall"]) / np.array(times[0]["wall"])))
    out["ratio_increments"] = ratio("pose_increments", "position_increments", "us_per_rollout_step")
    out["ratio_increments_cpu"] = ratio("pose_increments", "position_increments", "cpu_us_per_rollout_step")
    out["num_dofs"] = robot.num_dofs
    print(f"{name}: pass position {out['position_only']['us_per_rollout_step']:.3f} us, pose "
          f"{out['pose_6d']['us_per_rollout_step']:.3f} us per rollout-step (ratio {out['ratio_pose_over_position']:.2f}, "
          f"CPU time {out['ratio_pose_over_position_cpu']:.2f}, per round {out['ratio_per_round_median']:.2f}); "
          f"increments {out['position_increments']['us_per_rollout_step']:.3f} / "
          f"{out['pose_increments']['us_per_rollout_step']:.3f} us (ratio {out['ratio_increments']:.2f}, CPU time "
          f"{out['ratio_increments_cpu']:.2f}); compile {out['position_only']['compile_s']:.1f} s / "
          f"{out['pose_6d']['compile_s']:.1f} s; load {os.getloadavg()[0]:.1f}", flush=True)
    return out


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--H", type=int, default=32)
    parser.add_argument("--steps", type=int, default=700)
    parser.add_argument("--runs", type=int, default=7)
    parser.add_argument("--robots", nargs="+", default=["coman", "sawyer"])
    parser.add_argument("--out", default=str(Path(__file__).parent / "results" / "bench_pose_ik.json"))
    args = parser.parse_args(argv)
    makers = {"coman": coman, "sawyer": sawyer_robot}
    result = dict(H=args.H, steps=args.steps, runs=args.runs, dtype="float32",
                  device=str(jax.devices()[0]), platform=platform.platform(), processor=platform.processor(),
                  cpu_count=os.cpu_count(), jax=jax.__version__,
                  load_average_at_start=list(os.getloadavg()), robots={})
    for name in args.robots:
        result["robots"][name] = bench_robot(name, makers[name](), args.H, args.steps, args.runs)
    result["load_average_at_end"] = list(os.getloadavg())
    with atomic_write(args.out) as tmp:
        Path(tmp).write_text(json.dumps(result, indent=2) + "\n")
    print("wrote", args.out)


if __name__ == "__main__":
    main()
