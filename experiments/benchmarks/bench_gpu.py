"""All GPU figures of issue 12 in one command: the Pallas IK kernel (checked against the chain
backend, then timed), ``bench_ik.py`` (chain, MJX) and ``bench_hybrid.py`` (chain, Pallas).

    python experiments/benchmarks/bench_gpu.py --out $OUT --budget 560 \
        --sections env pallas_check pallas_ik hybrid bench_ik_chain bench_ik_mjx
    python experiments/benchmarks/bench_gpu.py --out $OUT --budget 300 --sections env hybrid_cost

``hybrid_cost`` (issue 22, not in the default sections) runs ``bench_hybrid.py --backend pallas
--pallas-cost xla fused split --goals 1 1024 --updates 250``: the whole optimisation with the cost as XLA
and with the cost inside the kernels (:mod:`jaxhybrid.kinematics.pallas_cost`), in one process
(``--hybrid-cost-modes`` picks the modes; ``--smoke``: 1 goal, 3 rollouts, 2 updates). Before that it
checks on the device one update's cost parts of every mode against the chain backend's XLA cost (paper
model, 700 steps, 33 rollouts; relative 1e-4 on total, J_e, J_l, J_s), and exits non-zero if one fails.

Each section writes its JSON under ``--out`` as soon as it ends; a section is skipped (and listed
as such) when the remaining time budget is too small for it. The existing benchmarks run as
subprocesses with their own time limits. The correctness section checks, on the device itself,
the kernel (float32) against two references, the chain backend in float32 and the chain backend
in float64 (same inputs): a rollout (lane) passes when, in its final joints, the kernel is within
1e-4 rad of the float32 chain, or no farther from the float64 chain than the float32 chain is
(times 2, plus 1e-5 rad); the same for the final hand position with 1e-5 m and 1e-6 m. A case
passes when every lane does; the command exits non-zero otherwise. "How far the float32 chain is"
is, per lane, the largest distance to the float64 chain of the float32 chain on the inputs and on
16 copies of them moved by one float32 ulp (random directions): a float32 result is no better than
its sensitivity to rounding its inputs, and some near-singular lanes jump between two outcomes
1e-4..1e-3 rad apart at such perturbations. The second branch admits those lanes; a kernel error
of 1e-3 rad still fails in every well-conditioned lane. ``--inject-kernel-dq 1e-3`` adds such an
error to the kernel's final joints, to see the check fail.)
"""

from __future__ import annotations

import argparse
import functools
import json
import os
import subprocess
import sys
import time
import traceback
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))
HERE = Path(__file__).resolve().parent

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

from jaxhybrid.kinematics import ik  # noqa: E402
from jaxhybrid.kinematics.nullspace import ConstantVelocity, PostureAttractor, RBFVelocity  # noqa: E402
from jaxhybrid.kinematics.pallas import PallasKinematics  # noqa: E402

T0 = time.perf_counter()
TOL_Q, TOL_X = 1e-4, 1e-5  # kernel vs the float32 chain
SLACK_Q, SLACK_X = 1e-5, 1e-6  # kernel vs the float64 chain: <= 2 x (float32 chain vs float64 chain) + slack
ULP_RUNS = 16  # float32 chain runs on inputs moved by one ulp (the float32 sensitivity of each lane)
INJECT_DQ = 0.0  # --inject-kernel-dq: added to the kernel's final joints before the check (to see it fail)
SMOKE = False  # --smoke: tiny sizes, to check the script itself on a CPU


def remaining(budget):
    return budget - (time.perf_counter() - T0)


def _median(fn, runs):
    jax.block_until_ready(fn())  # warm-up
    times = []
    for _ in range(runs):
        t = time.perf_counter()
        jax.block_until_ready(fn())
        times.append(time.perf_counter() - t)
    return float(np.median(times)), [float(x) for x in times]


def _data_dir():
    for d in (ROOT / ".devdata", Path(os.environ.get("JAXHYBRID_SHARED", ROOT.parent / "shared")) / "data"):
        if (d / "menagerie-panda-kinematic").is_dir():
            return d
    return None


def robots():
    from jaxhybrid.paper.coman import coman
    from jaxhybrid.kinematics.robot import load_robot

    out = {"coman": coman()}
    data = _data_dir()
    if data is not None:
        out["panda"] = load_robot(data / "menagerie-panda-kinematic" / "panda_nohand_kinematic.xml", ee="attachment_site")
        out["iiwa14"] = load_robot(data / "menagerie-iiwa14-kinematic" / "iiwa14_kinematic.xml", ee="attachment_site")
    return out


def nullspaces(robot):
    d = robot.num_dofs
    qp = tuple(np.asarray(robot.q_start, float) + 0.2)
    return {"constant": ConstantVelocity(d), "rbf": RBFVelocity(d, 5), "posture": PostureAttractor(d, 1.5, qp)}


def start_posture(robot):
    """q_start bent by +-0.3 rad a joint (away from the stretched, singular mid-range posture of some arms)."""
    q = np.asarray(robot.q_start, float) + 0.3 * (-1.0) ** np.arange(robot.num_dofs)
    lo, hi = np.asarray(robot.lower, float), np.asarray(robot.upper, float)
    return np.clip(q, np.where(np.isfinite(lo), lo + 0.05, -np.inf), np.where(np.isfinite(hi), hi - 0.05, np.inf))


def case(robot, n, h, nspace, seed=0, offset=(0.06, -0.05, 0.04), scale=0.3):
    q_start = start_posture(robot)
    start, _ = robot.reference_fk_and_jacobian(q_start)
    path = ik.straight_path(start, np.asarray(start) + np.asarray(offset), n)
    rng = np.random.default_rng(seed)
    thetas = scale * rng.standard_normal((h, nspace.num_params))
    return (jnp.asarray(q_start, jnp.float32), jnp.asarray(path, jnp.float32), jnp.asarray(thetas, jnp.float32),
            jnp.linspace(1.0, 0.0, n, dtype=jnp.float32))


def _x64():
    """Context in which jax computes in float64."""
    if hasattr(jax, "enable_x64"):
        return jax.enable_x64(True)
    from jax.experimental import enable_x64

    return enable_x64()


@functools.partial(jax.jit, static_argnames=("nspace", "feedback"))
def _chain_pass(kin, q0, path, thetas, phase, params, nspace, feedback):
    """Chain-backend IK pass; ``kin`` is a jit argument (robots of the same joint layout share it)."""
    return ik.ik_pass_batch(kin, q0, path, thetas, nspace, phase, 0.01, params, feedback=feedback)


@functools.partial(jax.jit, static_argnames=("nspace",))
def _chain_pass_goals(kin, q0, paths, thetas, phase, params, nspace):
    """:func:`_chain_pass` vmapped over goals (per-goal paths and parameters)."""
    return jax.vmap(lambda p, th: ik.ik_pass_batch(kin, q0, p, th, nspace, phase, 0.01, params))(paths, thetas)


def _chain_f64(chain, nspace, q0, path, thetas, phase, feedback=True, goals=False):
    """The chain backend in float64 on the same (float32) inputs, as numpy arrays."""
    with _x64():
        f = lambda x: jnp.asarray(np.asarray(x, np.float64))  # noqa: E731
        params = ik.make_ik_params()
        if goals:
            r = _chain_pass_goals(chain, f(q0), f(path), f(thetas), f(phase), params, nspace)
        else:
            r = _chain_pass(chain, f(q0), f(path), f(thetas), f(phase), params, nspace, feedback)
        assert r.q_final.dtype == jnp.float64, r.q_final.dtype
        return dict(q_final=np.asarray(r.q_final), ee_final=np.asarray(r.ee_final), min_sigma=np.asarray(r.min_sigma))


def ulp_moved(x, rng):
    """``x`` (float32) with every entry moved one ulp up or down (random)."""
    x = np.asarray(x, np.float32)
    up = rng.random(x.shape) < 0.5
    return jnp.asarray(np.where(up, np.nextafter(x, np.float32(np.inf)), np.nextafter(x, np.float32(-np.inf))))


def judge(kernel, chain32, chain64, chain32_ulp=()):
    """The kernel-vs-chain check of one case. Each argument: dict or result with ``q_final`` (..., D)
    and ``ee_final`` (..., 3), the leading axes being the lanes (rollouts, or goals x rollouts);
    ``chain32_ulp``: float32 chain results on inputs moved by one ulp.

    Per lane and per quantity (q: max over joints, x: max over the 3 coordinates): ok when the kernel is
    within TOL of the float32 chain, or its distance to the float64 chain is at most twice the float32
    chain's (the largest over ``chain32`` and ``chain32_ulp``), plus SLACK. Returns the row fields (the
    three distances, max over lanes) and the verdict."""
    get = lambda r, k: np.asarray(r[k] if isinstance(r, dict) else getattr(r, k), np.float64)  # noqa: E731
    out, ok = {}, True
    for tag, key, tol, slack in (("q", "q_final", TOL_Q, SLACK_Q), ("x", "ee_final", TOL_X, SLACK_X)):
        k, a, c = get(kernel, key), get(chain32, key), get(chain64, key)
        d_k32, d_k64, d_32_64 = (np.max(np.abs(u - v), axis=-1) for u, v in ((k, a), (k, c), (a, c)))
        d_f32 = d_32_64
        for r in chain32_ulp:
            d_f32 = np.maximum(d_f32, np.max(np.abs(get(r, key) - c), axis=-1))
        lane_ok = (d_k32 <= tol) | (d_k64 <= 2.0 * d_f32 + slack)
        out[f"max_d{tag}"] = float(np.max(d_k32))  # kernel vs float32 chain
        out[f"max_d{tag}_kernel_vs_f64"] = float(np.max(d_k64))
        out[f"max_d{tag}_chain32_vs_f64"] = float(np.max(d_32_64))
        out[f"max_d{tag}_chain32_ulp_vs_f64"] = float(np.max(d_f32))  # incl. the one-ulp runs
        out[f"lanes_d{tag}_over_tol"] = int(np.sum(d_k32 > tol))  # lanes that needed the float64 branch
        out[f"lanes_d{tag}_failing"] = int(np.sum(~lane_ok))
        ok &= bool(np.all(lane_ok))
    out["lanes"] = int(np.prod(get(kernel, "q_final").shape[:-1]))
    out["ulp_runs"] = len(chain32_ulp)
    out["pass_vs_chain32_only"] = out["max_dq"] <= TOL_Q and out["max_dx"] <= TOL_X  # the former criterion
    out["finite"] = bool(np.all(np.isfinite(get(kernel, "q_final"))))
    out["pass"] = bool(ok and out["finite"])
    return out


def env_section():
    info = dict(jax=jax.__version__, jaxlib=getattr(jax.lib, "__version__", None), devices=[str(d) for d in jax.devices()],
                platform=jax.default_backend(), dtype="float32", python=sys.version.split()[0])
    try:
        smi = subprocess.run(["nvidia-smi", "--query-gpu=name,driver_version,memory.total,clocks.max.sm",
                              "--format=csv,noheader"], capture_output=True, text=True, timeout=30).stdout.strip()
        info["nvidia_smi"] = smi
    except Exception as e:  # noqa: BLE001
        info["nvidia_smi"] = f"unavailable: {e}"
    try:
        import jaxlib

        info["jaxlib"] = jaxlib.__version__
    except Exception:  # noqa: BLE001
        pass
    return info


def pallas_check_section(kernel_opts):
    """Kernel vs chain (float32 and float64) on every robot and null-space parameterisation
    (+ open loop, + vmapped goals); see :func:`judge`."""
    rows, ok = [], True
    params = ik.make_ik_params()
    for rname, robot in robots().items():
        chain = robot.chain()
        pk = PallasKinematics.from_chain(chain, **kernel_opts)
        for nname, nspace in nullspaces(robot).items():
            if SMOKE and nname != "constant":
                continue
            for feedback in ((True, False) if nname == "constant" and rname == "coman" else (True,)):
                steps, lanes = (30, 8) if SMOKE else (700, 256)
                q0, path, thetas, phase = case(robot, steps, lanes, nspace, seed=len(rows))
                row = dict(robot=rname, nullspace=nname, feedback=feedback, steps=steps, H=lanes)
                try:
                    t = time.perf_counter()
                    a = jax.block_until_ready(_chain_pass(chain, q0, path, thetas, phase, params, nspace, feedback))
                    row["chain32_compile_and_run_s"] = time.perf_counter() - t
                    t = time.perf_counter()
                    b = jax.jit(lambda th: ik.ik_pass_batch(pk, q0, path, th, nspace, phase, 0.01, params,
                                                            feedback=feedback))(thetas)
                    jax.block_until_ready(b)
                    row["kernel_compile_and_run_s"] = time.perf_counter() - t
                    t = time.perf_counter()
                    c = _chain_f64(chain, nspace, q0, path, thetas, phase, feedback)
                    row["chain64_compile_and_run_s"] = time.perf_counter() - t
                    t, rng = time.perf_counter(), np.random.default_rng(1000 + len(rows))
                    ulp = [_chain_pass(chain, ulp_moved(q0, rng), ulp_moved(path, rng), ulp_moved(thetas, rng), phase,
                                       params, nspace, feedback) for _ in range(ULP_RUNS)]
                    row["chain32_ulp_runs_s"] = time.perf_counter() - t
                    row.update(judge(dict(q_final=np.asarray(b.q_final, np.float64) + INJECT_DQ, ee_final=b.ee_final),
                                     a, c, ulp))
                    row.update(max_dsigma=float(jnp.max(jnp.abs(a.min_sigma - b.min_sigma))),
                               min_sigma_f64=float(np.min(c["min_sigma"])),
                               max_d_final_error=float(jnp.max(jnp.abs(a.final_error - b.final_error))),
                               max_d_violation=float(jnp.max(jnp.abs(a.max_limit_violation - b.max_limit_violation))),
                               max_d_damping=(float(jnp.max(jnp.abs(a.max_damping - b.max_damping)))
                                              if a.max_damping is not None else None))
                except Exception as e:  # noqa: BLE001
                    row.update(error=f"{type(e).__name__}: {e}"[:2000], traceback=traceback.format_exc()[-3000:])
                    row["pass"] = False
                ok &= row["pass"]
                rows.append(row)
                print(json.dumps({k: v for k, v in row.items() if k != "traceback"}), flush=True)
    # vmapped over goals (per-goal paths: the lane-folding batching rule)
    robot = robots()["coman"]
    chain, pk = robot.chain(), PallasKinematics.from_chain(robot.chain(), **kernel_opts)
    nspace = nullspaces(robot)["rbf"]
    n = 30 if SMOKE else 700
    q0, path, thetas, phase = case(robot, n, 33, nspace, seed=99)
    goals = 8
    paths = path[None] + jnp.linspace(-0.03, 0.03, goals)[:, None, None] * jnp.linspace(0.0, 1.0, n)[None, :, None]
    th_b = thetas[None] * jnp.linspace(0.5, 1.5, goals)[:, None, None]
    row = dict(robot="coman", nullspace="rbf", feedback=True, steps=n, H=33, goals=goals, vmapped=True)
    try:
        a = _chain_pass_goals(chain, q0, paths, th_b, phase, params, nspace)
        b = jax.jit(jax.vmap(lambda p, th: ik.ik_pass_batch(pk, q0, p, th, nspace, phase, 0.01, params)))(paths, th_b)
        c = _chain_f64(chain, nspace, q0, paths, th_b, phase, goals=True)
        rng = np.random.default_rng(2000)
        ulp = [_chain_pass_goals(chain, ulp_moved(q0, rng), ulp_moved(paths, rng), ulp_moved(th_b, rng), phase, params,
                                 nspace) for _ in range(ULP_RUNS)]
        row.update(judge(dict(q_final=np.asarray(b.q_final, np.float64) + INJECT_DQ, ee_final=b.ee_final), a, c, ulp))
        row["min_sigma_f64"] = float(np.min(c["min_sigma"]))
    except Exception as e:  # noqa: BLE001
        row.update(error=f"{type(e).__name__}: {e}"[:2000], traceback=traceback.format_exc()[-3000:], **{"pass": False})
    ok &= row["pass"]
    rows.append(row)
    print(json.dumps({k: v for k, v in row.items() if k != "traceback"}), flush=True)
    rule = ("per lane and per quantity: |kernel - chain32| <= tol, or |kernel - chain64| <= 2 max(|chain32 - chain64|, "
            f"|chain32(inputs moved 1 ulp) - chain64| over {ULP_RUNS} runs) + slack; a case passes when every lane does")
    return dict(tolerance=dict(q_rad=TOL_Q, x_m=TOL_X), slack_vs_f64=dict(q_rad=SLACK_Q, x_m=SLACK_X), rule=rule,
                ulp_runs=ULP_RUNS, injected_kernel_dq=INJECT_DQ, all_pass=bool(ok), rows=rows), ok


def pallas_ik_section(budget, runs=5):
    """IK-pass throughput: kernel (several launch shapes) vs chain, COMAN, 700 steps."""
    from jaxhybrid.paper.coman import coman

    robot = coman()
    chain = robot.chain()
    params = ik.make_ik_params()
    nspace = ConstantVelocity(10)
    n = 30 if SMOKE else 700
    rows = []

    def record(name, kin, h, goals=None, extra=None):
        if remaining(budget) < 20:
            rows.append(dict(variant=name, H=h, goals=goals, skipped="time budget"))
            return
        q0, path, thetas, phase = case(robot, n, h, nspace, scale=0.05)
        row = dict(variant=name, H=h, goals=goals or 1, **(extra or {}))
        try:
            if goals:
                paths = path[None] + jnp.linspace(-0.03, 0.03, goals)[:, None, None] * jnp.linspace(0.0, 1.0, n)[None, :, None]
                th_b = jnp.broadcast_to(thetas[None], (goals,) + thetas.shape) * jnp.linspace(0.5, 1.5, goals)[:, None, None]
                fn = jax.jit(jax.vmap(lambda p, th: ik.ik_pass_batch(kin, q0, p, th, nspace, phase, 0.01, params)))
                args = (paths, th_b)
            else:
                fn = jax.jit(lambda th: ik.ik_pass_batch(kin, q0, path, th, nspace, phase, 0.01, params))
                args = (thetas,)
            t = time.perf_counter()
            compiled = fn.lower(*args).compile()
            row["compile_s"] = time.perf_counter() - t
            run, all_runs = _median(lambda: compiled(*args), runs)
            res = compiled(*args)
            lanes = h * (goals or 1)
            row.update(run_s=run, runs_s=all_runs, us_per_step=run / (n - 1) * 1e6,
                       ns_per_rollout_step=run / (n - 1) / lanes * 1e9, rollout_steps_per_s=lanes * (n - 1) / run,
                       max_final_error_m=float(jnp.max(res.final_error)))
        except Exception as e:  # noqa: BLE001
            row.update(error=f"{type(e).__name__}: {e}"[:1500])
        rows.append(row)
        print(json.dumps(row), flush=True)

    # launch-shape sweep at the hybrid size (1024 goals x 33 rollouts = 33792 lanes)
    big_goals = 4 if SMOKE else 1024
    sweep = ((128, 4), (32, 1)) if SMOKE else ((128, 4), (32, 1), (64, 2), (256, 4))
    for bl, nw in sweep:
        record("pallas", PallasKinematics.from_chain(chain, block_lanes=bl, num_warps=nw), 33, goals=big_goals,
               extra=dict(block_lanes=bl, num_warps=nw))
    best = min((r for r in rows if "run_s" in r), key=lambda r: r["run_s"], default=None)
    bl, nw = (best["block_lanes"], best["num_warps"]) if best else (128, 4)
    pk = PallasKinematics.from_chain(chain, block_lanes=bl, num_warps=nw)
    pk_small = PallasKinematics.from_chain(chain, block_lanes=32, num_warps=1)
    record("chain", chain, 33, goals=big_goals)
    for h in (1, 33):
        record("pallas", pk_small, h, extra=dict(block_lanes=32, num_warps=1))
        record("chain", chain, h)
    for h in ((256,) if SMOKE else (1024, 32768, 262144, 1048576)):
        record("pallas", pk, h, extra=dict(block_lanes=bl, num_warps=nw))
    # (the chain at large H: bench_ik_chain, same machine)
    return dict(robot="coman", steps=n, nullspace="ConstantVelocity", best_launch=dict(block_lanes=bl, num_warps=nw),
                rows=rows), (bl, nw)


COST_RTOL = 1e-4  # hybrid_cost check: each cost part vs the chain backend's XLA cost, relative


def hybrid_cost_check(kernel_opts, modes):
    """The cost inside the kernel against the XLA cost on the device, before the timing: one update's costs
    (``hybrid.batch_cost_parts``) of the paper's COMAN model (700 steps, H = 33 rollouts) on the chain backend
    vs the Pallas backend with each ``cost_kernel`` of ``modes``; a mode passes when total, J_e, J_l and J_s are
    all within a relative COST_RTOL of the float32 chain's, or all within COST_RTOL of the chain backend in
    float64 on the same inputs. Every row gives its distance to that float64 chain (``*_vs_f64``; the chain
    row: float32's own error, which on a GPU includes TF32 in the XLA cost's einsum)."""
    from hybrid_setup import _setup
    from jaxhybrid.methods import hybrid
    from jaxhybrid.paper.experiment import make_nullspace

    cfg, (robot, kin, _, _, _, model, _, params, hconfig) = _setup()
    nspace = make_nullspace(cfg["nullspace"], robot)
    problem = hybrid.make_problem(model, jnp.asarray(np.asarray(cfg["task"]["demo_goal"]) + 0.02, jnp.float32), hconfig)
    h = 3 if SMOKE else 33
    thetas = jnp.asarray(1e-2 * np.random.default_rng(0).standard_normal((h, nspace.num_params)), jnp.float32)
    parts = ("total", "mismatch", "limits", "smoothness")
    rows, ok, ref = [], True, None
    try:  # the chain backend in float64 on the same (float32) inputs: how far float32 itself is
        with _x64():
            up = lambda tree: jax.tree_util.tree_map(  # noqa: E731
                lambda x: jnp.asarray(np.asarray(x, np.float64)) if jnp.issubdtype(jnp.asarray(x).dtype, jnp.floating) else x, tree)
            r64 = jax.jit(lambda m, p, pr, th: hybrid.batch_cost_parts(kin, m, p, th, nspace, pr, hconfig))(
                up(model), up(problem), up(params), up(thetas))
            f64 = {f: np.asarray(getattr(r64, f)) for f in parts}
    except Exception as e:  # noqa: BLE001
        f64 = None
        rows.append(dict(cost="chain64", error=f"{type(e).__name__}: {e}"[:2000]))
    for mode in ["chain"] + [m for m in modes if m != "chain"]:
        k = kin if mode == "chain" else PallasKinematics.from_chain(kin, cost_kernel=mode, **kernel_opts)
        row = dict(cost=mode, steps=int(model.joint.phase.shape[0]), H=h)
        try:
            t = time.perf_counter()
            lowered = jax.jit(lambda th: hybrid.batch_cost_parts(k, model, problem, th, nspace, params, hconfig)).lower(thetas)
            row["trace_lower_s"] = time.perf_counter() - t
            t = time.perf_counter()
            compiled = lowered.compile()
            row["compile_s"] = time.perf_counter() - t
            out = jax.block_until_ready(compiled(thetas))
            row["run_ms"] = _median(lambda: compiled(thetas), 3)[0] * 1e3
            for f in parts:
                b = np.asarray(getattr(out, f), np.float64)
                if f64 is not None:
                    row[f"max_rel_d_{f}_vs_f64"] = float(np.max(np.abs(b - f64[f]) / np.abs(f64[f])))
                if mode != "chain":
                    a = np.asarray(getattr(ref, f), np.float64)
                    row[f"max_rel_d_{f}"] = float(np.max(np.abs(b - a) / np.abs(a)))  # vs the float32 chain
            if mode == "chain":
                ref = out
            else:
                # vs the float32 chain, or (where the XLA cost's own float32 error is larger: on a GPU its
                # einsum of e^T P e runs in TF32 at the default matmul precision) vs the float64 chain
                row["pass"] = bool(all(row[f"max_rel_d_{f}"] <= COST_RTOL for f in parts) or
                                   (f64 is not None and all(row[f"max_rel_d_{f}_vs_f64"] <= COST_RTOL for f in parts)))
                ok &= row["pass"]
        except Exception as e:  # noqa: BLE001
            row.update(error=f"{type(e).__name__}: {e}"[:2000], traceback=traceback.format_exc()[-3000:])
            row["pass"] = ok = False
        rows.append(row)
        print(json.dumps({k_: v for k_, v in row.items() if k_ != "traceback"}), flush=True)
    return dict(rtol=COST_RTOL, all_pass=bool(ok), rows=rows), ok


def subprocess_section(cmd, timeout, out_json):
    t = time.perf_counter()
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, env=env, cwd=str(ROOT))
        rc, stdout, stderr = proc.returncode, proc.stdout, proc.stderr
    except subprocess.TimeoutExpired as e:
        rc = "timeout"
        stdout = e.stdout.decode() if isinstance(e.stdout, bytes) else (e.stdout or "")
        stderr = e.stderr.decode() if isinstance(e.stderr, bytes) else (e.stderr or "")
    result = dict(cmd=cmd, rc=rc, wall_s=time.perf_counter() - t, stdout_tail=stdout[-4000:], stderr_tail=stderr[-3000:])
    if out_json and Path(out_json).exists():
        result["result"] = json.loads(Path(out_json).read_text())
        Path(out_json).unlink()
    else:  # keep the JSON rows printed so far (a timed-out run)
        result["rows_printed"] = [json.loads(line) for line in stdout.splitlines() if line.startswith("{")]
    print(f"[{cmd[1]} rc={rc} {result['wall_s']:.0f}s]\n{stdout[-1500:]}\n{stderr[-800:]}", flush=True)
    return result


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", default=os.environ.get("OUT", "."))
    ap.add_argument("--budget", type=float, default=560.0, help="seconds for the whole command")
    ap.add_argument("--sections", nargs="+", default=["env", "pallas_check", "pallas_ik", "hybrid", "bench_ik_chain",
                                                        "bench_ik_mjx"])
    ap.add_argument("--hybrid-backends", nargs="+", default=["pallas", "chain"])
    ap.add_argument("--hybrid-goals", type=int, nargs="+", default=[1, 1024])
    ap.add_argument("--hybrid-updates", type=int, default=250)
    ap.add_argument("--hybrid-cost-modes", nargs="+", default=["xla", "fused", "split"], choices=["xla", "fused", "split"],
                    help="hybrid_cost: bench_hybrid --pallas-cost values")
    ap.add_argument("--launch", type=int, nargs=2, default=None, metavar=("BLOCK_LANES", "NUM_WARPS"),
                    help="kernel launch of the hybrid sections when pallas_ik does not run first (default 128 4)")
    ap.add_argument("--tag", default="gpu")
    ap.add_argument("--smoke", action="store_true", help="tiny sizes (checks the script on a CPU)")
    ap.add_argument("--inject-kernel-dq", type=float, default=0.0,
                    help="add this (rad) to the kernel's final joints in pallas_check (to see the check fail)")
    args = ap.parse_args()
    global SMOKE, INJECT_DQ
    SMOKE, INJECT_DQ = args.smoke, args.inject_kernel_dq
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    results = {"sections": {}}
    path = out / f"{args.tag}_results.json"
    ok = True
    launch = tuple(args.launch) if args.launch else (128, 4)

    def save():
        path.write_text(json.dumps(results, indent=1, default=str))

    # minimum seconds each section needs to be started
    need = dict(env=1, pallas_check=60, pallas_ik=60, hybrid=60, hybrid_cost=60, bench_ik_chain=45, bench_ik_mjx=40)
    py = sys.executable
    for sec in args.sections:
        left = remaining(args.budget)
        if left < need.get(sec, 30):
            results["sections"][sec] = dict(skipped=f"only {left:.0f} s of the budget left")
            save()
            continue
        t = time.perf_counter()
        print(f"=== {sec} ({left:.0f} s left)", flush=True)
        try:
            if sec == "env":
                results["sections"][sec] = env_section()
            elif sec == "pallas_check":
                results["sections"][sec], good = pallas_check_section(dict(block_lanes=128, num_warps=4))
                ok &= good
            elif sec == "pallas_ik":
                results["sections"][sec], launch = pallas_ik_section(args.budget)
            elif sec == "hybrid":
                tmp = out / f"_{sec}.json"
                cmd = [py, str(HERE / "bench_hybrid.py"), "--goals", *map(str, args.hybrid_goals), "--updates",
                       str(args.hybrid_updates), "--repeats", "3", "--max-timed-s", "12", "--backend",
                       *args.hybrid_backends, "--out", str(tmp), "--block-lanes", str(launch[0]),
                       "--num-warps", str(launch[1])]
                budget_here = remaining(args.budget) - (100 if "bench_ik_chain" in args.sections else 15)
                results["sections"][sec] = subprocess_section(cmd, max(60, budget_here), tmp)
            elif sec == "hybrid_cost":  # the cost in the kernel checked against the XLA cost, then timed vs it
                check, good = hybrid_cost_check(dict(block_lanes=launch[0], num_warps=launch[1]),
                                                ["split"] if SMOKE else args.hybrid_cost_modes)
                ok &= good
                tmp = out / f"_{sec}.json"
                goals, updates = (["1"], "2") if SMOKE else (map(str, args.hybrid_goals), str(args.hybrid_updates))
                cmd = [py, str(HERE / "bench_hybrid.py"), "--goals", *goals, "--updates", updates,
                       "--repeats", "1" if SMOKE else "3", "--max-timed-s", "12", "--backend", "pallas",
                       "--pallas-cost", *args.hybrid_cost_modes, "--out", str(tmp), "--block-lanes", str(launch[0]),
                       "--num-warps", str(launch[1])]
                if SMOKE:
                    cmd += ["--rollouts", "3"]
                budget_here = remaining(args.budget) - (100 if "bench_ik_chain" in args.sections else 15)
                results["sections"][sec] = subprocess_section(cmd, max(60, budget_here), tmp)
                results["sections"][sec].update(check=check, all_pass=check["all_pass"])
            elif sec == "bench_ik_chain":
                tmp = out / "_bench_ik_chain.json"
                cmd = [py, str(HERE / "bench_ik.py"), "--backend", "chain", "--runs", "3", "--H", "1", "16", "1024",
                       "4096", "32768", "262144", "1048576", "--variants", "batch-last", "--out", str(tmp)]
                results["sections"][sec] = subprocess_section(cmd, min(240, max(30, remaining(args.budget) - 15)), tmp)
            elif sec == "bench_ik_mjx":
                tmp = out / "_bench_ik_mjx.json"
                cmd = [py, str(HERE / "bench_ik.py"), "--backend", "mjx", "--runs", "1", "--H", "1", "64", "1024",
                       "--mjx-max-H", "1024", "--out", str(tmp)]
                results["sections"][sec] = subprocess_section(cmd, max(30, remaining(args.budget) - 10), tmp)
            else:
                results["sections"][sec] = dict(error=f"unknown section {sec!r}")
        except Exception as e:  # noqa: BLE001
            results["sections"][sec] = dict(error=f"{type(e).__name__}: {e}", traceback=traceback.format_exc()[-3000:])
            ok = False if sec in ("pallas_check", "hybrid_cost") else ok
        results["sections"][sec]["section_wall_s"] = time.perf_counter() - t
        save()
    results["kernel_matches_chain"] = bool(ok)
    save()
    print("\n=== summary")
    for sec, res in results["sections"].items():
        print(sec, {k: v for k, v in res.items() if k in ("skipped", "error", "all_pass", "rc", "section_wall_s", "nvidia_smi")})
    pi = results["sections"].get("pallas_ik", {}).get("rows", [])
    for r in pi:
        if "run_s" in r:
            print(f"{r['variant']:7s} goals={r['goals']:5d} H={r['H']:8d} bl={r.get('block_lanes', '-')} nw={r.get('num_warps', '-')} "
                  f"compile={r['compile_s']:.1f}s run={r['run_s'] * 1e3:.2f}ms {r['rollout_steps_per_s']:.3g} steps/s")
        else:
            print(r)
    print("kernel matches chain:", ok)
    sys.exit(0 if ok else 1)


if __name__ == "__main__":
    main()
