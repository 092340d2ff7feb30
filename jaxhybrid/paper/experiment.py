"""The paper's experiment end to end (hydra-free; ``experiments/run.py`` is the hydra front end).

:func:`run_experiment` takes a plain nested dict (the composed hydra config), builds the robot, the
teacher's demonstrations, the hybrid model, then for every goal runs the reward-weighted search
(all goals x runs x rollouts of an update in one jitted call), the theta = 0 baseline, the gradient
variant and CMA-ES, and writes figures and ``metrics.json`` (atomically) into ``out_dir``.
"""

from __future__ import annotations

import json
import logging
import time
from pathlib import Path
from functools import partial
from types import SimpleNamespace
from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np
import optax

from jaxhybrid.app import checkpoint
from jaxhybrid.methods import hybrid
from jaxhybrid.kinematics import nullspace as ns
from jaxhybrid.app import progress as progress_
from jaxhybrid.paper import plots
from jaxhybrid.app.config import defaults
from jaxhybrid._files import atomic_write
from jaxhybrid.app.provenance import versions  # noqa: F401 (part of this module's API)
from jaxhybrid.demos.demonstrations import make_demonstrations
from jaxhybrid.errors import InvalidInputError
from jaxhybrid.primitives.gmm import EMConfig
from jaxhybrid.methods.gradient import GradientTrace, run_gradient
from jaxhybrid.paper.coman import coman
from jaxhybrid.methods.search import SearchConfig, SearchTrace, make_search_params, run_search
from jaxhybrid.paper.teacher import coman_teacher

#: The schema's defaults (:class:`jaxhybrid.app.config.RunConfig`): the paper's hand-shake on COMAN.
DEFAULTS = defaults()
#: The settings the paper's experiment reads (the command line hands it only these).
PAPER_KEYS = ("robot", "task", "optimizer", "gradient", "cmaes", "methods", "nullspace", "cost", "ik", "seed", "figures",
              "media")
#: Settings that change only what is drawn, not any result (left out of the checkpoint's hash).
OUTPUT_ONLY_KEYS = ("figures", "media")
#: The run folder's checkpoint (see :mod:`jaxhybrid.app.checkpoint`).
CHECKPOINT = "checkpoint.npz"
_log = logging.getLogger("jaxhybrid.experiment")


def merge(base: dict, override: dict | None, _path: str = "config") -> dict:
    """Recursive dict merge (override wins); unknown keys are rejected with their dotted path."""
    out = {k: (dict(v) if isinstance(v, dict) else v) for k, v in base.items()}
    for k, v in (override or {}).items():
        if k not in out:
            raise InvalidInputError(f"{_path}.{k}", f"unknown setting; known: {sorted(out)}")
        out[k] = merge(out[k], v, f"{_path}.{k}") if isinstance(out[k], dict) and isinstance(v, dict) else v
    return out


def make_nullspace(cfg: dict, robot):
    kind = cfg["kind"]
    d = robot.num_dofs
    if kind == "constant":
        return ns.ConstantVelocity(d)
    if kind == "rbf":
        return ns.RBFVelocity(d, int(cfg["num_basis"]))
    if kind == "attractor":
        return ns.PostureAttractor(d, float(cfg["gain"]), tuple(float(v) for v in robot.q_start))
    raise InvalidInputError("nullspace.kind", f"must be constant, rbf or attractor, got {kind!r}")


def write_json_atomic(path: Path, data) -> None:
    """Write JSON through a temporary file in the same folder and rename (never a half file)."""
    path = Path(path)
    with atomic_write(path) as tmp:
        tmp.write_text(json.dumps(data, indent=2, default=float))


def make_goal_search(kin, model, nspace, params, hconfig, sparams, sconfig) -> Callable:
    """``search(key, theta0, problem) -> (theta, trace)``: eq. 15 for one goal, vmappable over goals/seeds.

    The cost is :func:`jaxhybrid.methods.hybrid.batch_cost_parts`, so ``trace.parts`` (U, 3) holds J_e,
    J_l, J_s of the mean theta before every update (``trace.cost = trace.parts @ gamma``).
    """
    def search(key, theta, problem):
        cost = lambda th: hybrid.batch_cost_parts(kin, model, problem, th, nspace, params, hconfig)  # noqa: E731
        return run_search(key, cost, theta, sparams, sconfig)
    return search


def _timed(fn, *args, label: str = "function", compiled=None):
    """(compile seconds, run seconds, result, compiled) of jit-compiled ``fn`` (both in a worker thread);
    ``compiled``: an already compiled ``(program, seconds)`` (see :func:`jaxhybrid.app.progress.compile_many`)."""
    compiled, c = compiled if compiled is not None else progress_.compile_call(fn, *args, label=label)
    t1 = time.perf_counter()
    out = progress_.call(compiled, *args)
    return c, time.perf_counter() - t1, out, compiled


def _stats(x) -> dict:
    x = np.asarray(x, dtype=float)
    return {"mean": float(x.mean()), "std": float(x.std()), "min": float(x.min()), "max": float(x.max())}


def joint_rms(q, q_ref) -> np.ndarray:
    """RMS over time of the joint-space distance ||q_n - q_ref_n|| (rad)."""
    return np.sqrt(np.mean(np.sum((np.asarray(q) - np.asarray(q_ref)) ** 2, axis=-1), axis=-1))


def make_robot(cfg: dict):
    if cfg["robot"]["name"] != "coman":
        raise InvalidInputError("robot.name", f"the paper's tasks are scripted for COMAN only, got {cfg['robot']['name']!r}")
    return coman()


def setup(cfg: dict, robot=None):
    """Robot, kinematics, teacher, demos, hybrid model (everything before the optimisation)."""
    robot = robot or make_robot(cfg)
    kin = robot.chain()
    task = cfg["task"]
    teacher = coman_teacher(robot, task["name"], duration=float(task["tau"]), num_steps=int(task["num_steps"]))
    t, x, q, demo_goals = teacher.demonstrations(task["demo_goal"], int(task["num_demos"]),
                                                  spread=float(task["spread"]), seed=int(task["demo_seed"]))
    demos = make_demonstrations(list(t), list(x), list(q))
    c = cfg["cost"]
    params = hybrid.make_hybrid_params(gamma=c["gamma"], d_floor=float(c["d_floor"]))
    # the paper's 4-state GMMs unless a number is given (cost.num_components=auto keeps the paper's setting here)
    k = c.get("num_components", "auto")
    hconfig = hybrid.HybridConfig(num_components=PAPER_NUM_COMPONENTS if str(k).lower() == "auto" else int(k),
                                  em=EMConfig(max_iter=int(c.get("em_max_iter", 1000)), tol=float(c.get("em_tol", 1e-6))),
                                  ik_feedback=bool(cfg["ik"]["feedback"]), cost_feedback=bool(c["cost_feedback"]),
                                  # the paper's baseline is eq. 6 as published unless ik.enforce_limits=true
                                  enforce_limits=cfg["ik"].get("enforce_limits") is True,
                                  exact_endpoint=bool(c["exact_endpoint"]))
    model, em_info = hybrid.fit_model(demos, robot, kin, tau=float(task["tau"]), config=hconfig, params=params)
    return robot, kin, teacher, demos, demo_goals, model, em_info, params, hconfig


#: GMM states of both probabilistic DMPs in the paper (Section IV).
PAPER_NUM_COMPONENTS = 4


class Stage(SimpleNamespace):
    """The record handed from one stage of the experiment to the next (prepare, optimise, evaluate, write)."""


def prepare(cfg: dict | None, out_dir, progress: Callable[[str], None] = _log.info, resume: bool = True) -> Stage:
    """Stage 1: validate every setting, build the robot, the teacher's demos, the model and the problems.

    With ``resume`` (default) a ``checkpoint.npz`` in ``out_dir`` is loaded (and refused with
    :class:`~jaxhybrid.app.checkpoint.CheckpointError` if it belongs to another configuration or is
    damaged) before any expensive work; :func:`optimise` goes on from it.
    """
    cfg = merge(DEFAULTS, cfg)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    cfg_hash = config_hash(cfg)
    checkpoint_path = out / CHECKPOINT
    resume = checkpoint.load(checkpoint_path, cfg_hash) if resume else None
    t_start = time.perf_counter()
    goals = jnp.asarray(hybrid.check_goals(cfg["task"]["goals"], "task.goals").reshape(-1, 3), jnp.float32)
    opt = cfg["optimizer"]
    num_updates = int(opt["num_updates"])
    sconfig = SearchConfig(int(opt["num_rollouts"]), int(opt["chunk"]), str(opt["weighting"]))
    chunk = search_chunk_size(num_updates, sconfig.num_updates)
    if chunk != sconfig.num_updates:
        _log.info("optimizer.chunk=%d does not divide optimizer.num_updates=%d: using chunks of %d updates",
                  sconfig.num_updates, num_updates, chunk)
        sconfig = SearchConfig(sconfig.num_rollouts, chunk, sconfig.weighting)

    # validate every setting before any expensive work
    robot = make_robot(cfg)
    nspace = make_nullspace(cfg["nullspace"], robot)
    sparams = make_search_params(nspace.num_params, c=float(opt["c"]), sigma_eps=opt["sigma_eps"])
    hybrid.make_hybrid_params(gamma=cfg["cost"]["gamma"], d_floor=float(cfg["cost"]["d_floor"]))
    tau = cfg["task"]["tau"]
    if tau is None or not np.isfinite(float(tau)) or float(tau) <= 0:
        raise InvalidInputError("task.tau", f"the paper's experiment needs a positive duration in seconds, got {tau!r}")
    progress(f"[setup] task={cfg['task']['name']}  goals={np.round(np.asarray(goals, dtype=float), 4).tolist()}  "
             f"device={jax.devices()[0]}")
    robot, kin, teacher, demos, demo_goals, model, em_info, params, hconfig = progress_.call(
        setup, cfg, robot, label="fitting the model (EM; compiles on a cold cache)")
    num_runs, num_goals = int(opt["num_runs"]), goals.shape[0]
    progress(f"[setup] demos {demos.joints.shape}, GMM log-lik cart {float(em_info[0].log_likelihood):.2f} "
             f"joint {float(em_info[1].log_likelihood):.2f}  ({time.perf_counter() - t_start:.1f} s)")

    truths = [teacher.demonstrate(np.asarray(g)) for g in np.asarray(goals)]
    truth_q = np.stack([tr[2] for tr in truths])
    truth_x = np.stack([tr[1] for tr in truths])
    problems = progress_.call(_make_problems, model, goals, hconfig)

    return Stage(**{k: v for k, v in locals().items() if k in _PREPARED})


@partial(jax.jit, static_argnums=2)
def _make_problems(model, goals, hconfig):
    return jax.vmap(hybrid.make_problem, in_axes=(None, 0, None))(model, goals, hconfig)


_PREPARED = {'cfg_hash', 'checkpoint_path', 'resume', 'cfg', 'out', 't_start', 'goals', 'opt', 'sconfig', 'num_updates', 'robot', 'nspace', 'sparams', 'kin', 'teacher', 'demos', 'demo_goals', 'model', 'em_info', 'params', 'hconfig', 'num_runs', 'num_goals', 'truths', 'truth_q', 'truth_x', 'problems'}


def config_hash(cfg: dict | None) -> str:
    """The hash a checkpoint of this experiment carries: the paper settings that change its results.

    ``figures`` (and settings outside :data:`PAPER_KEYS`) do not enter it, so a run resumed with
    figures switched on or off still finds its checkpoint.
    """
    full = merge(DEFAULTS, cfg)
    return checkpoint.config_hash({k: full[k] for k in PAPER_KEYS if k not in OUTPUT_ONLY_KEYS})


#: Settings that reach the stage programs only as traced numbers (arrays of fixed shapes): they are
#: left out of the key of the exported programs, so a multirun over them reuses one traced program.
TRACED_KEYS = {"optimizer": ("c",), "cost": ("gamma", "d_floor"), "task": ("goals", "demo_goal", "spread", "demo_seed"),
               "seed": None}


def program_key(cfg: dict | None) -> str:
    """The key of the exported stage programs: :func:`config_hash` without :data:`TRACED_KEYS` (the
    arguments' shapes, which the key of :func:`jaxhybrid.app.export_cache.compile_exported` holds too,
    cover the number of goals and the size of Sigma_eps)."""
    full = merge(DEFAULTS, cfg)
    kept = {k: (dict(full[k]) if isinstance(full[k], dict) else full[k]) for k in PAPER_KEYS if k not in OUTPUT_ONLY_KEYS}
    for group, names in TRACED_KEYS.items():
        if names is None:
            kept.pop(group, None)
        else:
            for n in names:
                kept[group].pop(n, None)
    kept["optimizer"]["sigma_eps_is_scalar"] = np.ndim(full["optimizer"]["sigma_eps"]) == 0
    kept["optimizer"].pop("sigma_eps", None)
    return checkpoint.config_hash(kept)


def traced_constants(st: Stage) -> tuple:
    """``(kin, model, params, sparams)``: the arrays every stage function takes as a jit *argument*.

    The chain's constants, the fitted model and the numeric settings (gamma, d_floor, the IK
    damping, c, Sigma_eps) are never closure constants: another goal, another robot of the same
    joint layout, or a multirun over c or gamma runs the same compiled program (or finds it in the
    persistent cache). Static settings (null-space class, HybridConfig, SearchConfig) stay closed.
    """
    return (st.kin, st.model, st.params, st.sparams)


def stage_functions(st: Stage) -> dict:
    """Every function :func:`optimise` compiles, with arguments of the shapes it is compiled for.

    Every function takes :func:`traced_constants` as its first argument.

    Returns:
        name -> ``(fn, args)`` for ``baseline``, ``search`` (one chunk of updates, goals x runs),
        ``gradient`` and ``cmaes`` (when enabled) and ``evaluation`` (every scored or drawn
        rollout in one call). ``experiments/benchmarks/bench_compile.py`` compiles these.
    """
    cfg, sconfig, num_updates, nspace, hconfig, num_runs, num_goals, problems = st.cfg, st.sconfig, st.num_updates, st.nspace, st.hconfig, st.num_runs, st.num_goals, st.problems
    consts = traced_constants(st)

    def baseline(consts, problems):
        kin, model, params, _ = consts
        return jax.vmap(lambda p: hybrid.baseline(kin, model, p, nspace, params, hconfig))(problems)

    out = {"baseline": (baseline, (consts, problems))}
    theta0 = jnp.zeros((num_goals, num_runs, nspace.num_params), jnp.float32)

    def search_chunk(consts, keys, thetas, problems):
        kin, model, params, sparams = consts
        one = make_goal_search(kin, model, nspace, params, hconfig, sparams, sconfig)
        return jax.vmap(jax.vmap(one, in_axes=(0, 0, None)), in_axes=(0, 0, 0))(keys, thetas, problems)

    key = jax.random.key(int(cfg["seed"]))
    num_chunks = num_updates // sconfig.num_updates
    keys = jax.random.split(key, num_chunks * num_goals * num_runs).reshape(num_chunks, num_goals, num_runs)
    out["search"] = (search_chunk, (consts, keys[0], theta0, problems))
    g_cfg, e_cfg = cfg["gradient"], cfg["cmaes"]
    if method_enabled(cfg, "gradient"):
        steps = int(g_cfg["num_steps"])
        lr = float(g_cfg["learning_rate"])

        def grad_all(consts, problems):
            kin, model, params, _ = consts

            def one(problem):
                fn = lambda th: hybrid.evaluate_rollout(kin, model, problem, th, nspace, params, hconfig).cost.total  # noqa: E731
                return run_gradient(fn, jnp.zeros(nspace.num_params), optax.adam(lr), steps)
            return jax.vmap(one)(problems)

        out["gradient"] = (grad_all, (consts, problems))
    if method_enabled(cfg, "cmaes"):
        from jaxhybrid.methods.cmaes import run_cmaes

        def cma_all(consts, keys, problems):
            kin, model, params, _ = consts

            def one(key, problem):
                fn = lambda th: hybrid.batch_cost(kin, model, problem, th, nspace, params, hconfig)  # noqa: E731
                return run_cmaes(key, fn, jnp.zeros(nspace.num_params), sigma0=float(e_cfg["sigma0"]),
                                 population_size=int(e_cfg["population"]), num_generations=num_updates)
            return jax.vmap(one)(keys, problems)

        out["cmaes"] = (cma_all, (consts, jax.random.split(jax.random.fold_in(key, 1), num_goals), problems))

    def evaluation(consts, problems, thetas):
        kin, model, params, _ = consts
        rollout = lambda problem, th: hybrid.evaluate_rollout(kin, model, problem, th, nspace, params, hconfig)  # noqa: E731
        return jax.vmap(jax.vmap(rollout, in_axes=(None, 0)), in_axes=(0, 0))(problems, thetas)

    # per goal: the R search runs, theta = 0, the gradient's and CMA-ES's theta, 6 of run 0's history
    batch = jnp.zeros((num_goals, num_runs + 3 + len(evolution_updates(num_updates)), nspace.num_params), jnp.float32)
    out["evaluation"] = (evaluation, (consts, problems, batch))
    return out


def search_chunk_size(num_updates: int, chunk: int) -> int:
    """The largest number of updates per compiled call that is at most ``chunk`` and divides
    ``num_updates`` (one program serves every call; a checkpoint is written after each)."""
    chunk = max(1, min(int(chunk), int(num_updates)))
    while num_updates % chunk:
        chunk -= 1
    return chunk


def export_folder() -> Path | None:
    """Where the traced stage programs are kept: ``exported/`` inside JAX's compilation cache folder
    (None when the cache is off: then nothing is written)."""
    folder = jax.config.jax_compilation_cache_dir
    return Path(folder) / "exported" if folder else None


def method_enabled(cfg: dict, name: str) -> bool:
    """Whether the paper experiment runs the ``gradient`` / ``cmaes`` variant: opt-in, by naming it in
    ``methods`` (``methods=[hybrid,theta0,joint_prior,gradient]``) or by ``<name>.enabled=true``."""
    return bool(cfg[name]["enabled"]) or name in list(cfg.get("methods") or ())


def optimise(st: Stage, progress: Callable[[str], None] = _log.info) -> Stage:
    """Stage 2: the theta = 0 baseline, the eq.-15 search (goals x runs, one call per chunk), Adam and CMA-ES.

    After every chunk of search updates and after the gradient and CMA-ES stages, ``checkpoint.npz``
    in the run folder is rewritten (atomically) with theta, the trace so far, the chunk index and
    the finished stages. A run started again on the same folder with the same configuration goes
    on from there (bitwise the same result on CPU). Every compiled call runs in a worker thread
    (:func:`jaxhybrid.app.progress.call`), so Ctrl-C stops the run at once; the last checkpoint stays.
    """
    cfg, goals, sconfig, num_updates, nspace, sparams, kin, model, params, hconfig, num_runs, num_goals, problems = st.cfg, st.goals, st.sconfig, st.num_updates, st.nspace, st.sparams, st.kin, st.model, st.params, st.hconfig, st.num_runs, st.num_goals, st.problems
    ck_arrays = dict(st.resume.arrays) if st.resume is not None else {}
    ck_stages = {k: dict(v) for k, v in st.resume.stages.items()} if st.resume is not None else {}

    def save_checkpoint():
        checkpoint.save(st.checkpoint_path, st.cfg_hash, ck_arrays, ck_stages, config=cfg)

    fns = stage_functions(st)
    # the independent programs compile concurrently (the search only if it still has chunks to run)
    rec = ck_stages.get("search", {})
    wanted = ["baseline", "evaluation"] + ([] if rec.get("done") else ["search"])
    wanted += [n for n in ("gradient", "cmaes") if n in fns and not ck_stages.get(n, {}).get("done")]
    precompiled = progress_.compile_many({n: fns[n] for n in wanted}, label="stages",
                                         export_folder=export_folder(), export_key=program_key(st.cfg))
    # ---- baseline (theta = 0): deterministic and quick, recomputed on a resume
    cbase, tbase, base, _ = _timed(fns["baseline"][0], *fns["baseline"][1], label="baseline",
                                   compiled=precompiled["baseline"])
    progress(f"[baseline] goal errors {np.round(np.asarray(np.asarray(base.goal_error) * 1e3, dtype=float), 3).tolist()} mm")

    # ---- reward-weighted policy search: goals x runs in one call per chunk of updates
    theta0 = jnp.zeros((num_goals, num_runs, nspace.num_params), jnp.float32)
    key = jax.random.key(int(cfg["seed"]))
    num_chunks = num_updates // sconfig.num_updates
    keys = jax.random.split(key, num_chunks * num_goals * num_runs).reshape(num_chunks, num_goals, num_runs)
    consts = traced_constants(st)
    start = int(rec.get("chunk", 0))
    theta, done_trace = theta0, None
    if start:
        if not np.array_equal(ck_arrays.get("search/key"), np.asarray(jax.random.key_data(key))):
            raise checkpoint.CheckpointError(f"checkpoint {st.checkpoint_path}: its PRNG key is not this run's; "
                                             "refusing to resume from it")
        theta = jnp.asarray(ck_arrays["search/theta"])
        done_trace = checkpoint.get_tree(ck_arrays, "search/trace", SearchTrace)
        progress(f"[resume] search from update {start * sconfig.num_updates}/{num_updates} ({st.checkpoint_path})")
    c_search, w_search = float(rec.get("compile_s", 0.0)), float(rec.get("wall_s", 0.0))
    if start < num_chunks:
        compiled, c_search = precompiled["search"]
        progress(f"[search] compiled in {c_search:.1f} s: {num_goals} goals x {num_runs} runs x "
                 f"{sconfig.num_rollouts + 1} rollouts x {sconfig.num_updates} updates per call")
        t0 = time.perf_counter()
        with progress_.bar(num_updates, "search", unit="update") as bar:
            bar.update(start * sconfig.num_updates)
            for i in range(start, num_chunks):
                theta, tr = progress_.call(compiled, consts, keys[i], theta, problems)
                tr = jax.device_get(tr)
                done_trace = tr if done_trace is None else jax.tree.map(
                    lambda a, b: np.concatenate([a, b], axis=2), done_trace, tr)
                ck_arrays["search/theta"] = np.asarray(theta)
                ck_arrays["search/key"] = np.asarray(jax.random.key_data(key))
                checkpoint.put_tree(ck_arrays, "search/trace", done_trace)
                ck_stages["search"] = {"chunk": i + 1, "num_chunks": num_chunks, "done": i + 1 == num_chunks,
                                       "compile_s": c_search, "wall_s": w_search + time.perf_counter() - t0}
                save_checkpoint()
                bar.update(sconfig.num_updates)
                costs = np.round(np.asarray(np.asarray(tr.cost[..., -1]).mean(-1), dtype=float), 2).tolist()
                bar.set_postfix_str(f"cost {costs}")
                progress(f"[search] update {(i + 1) * sconfig.num_updates}/{num_updates}: mean cost per goal "
                         f"{costs}  ({time.perf_counter() - t0:.1f} s)")
        w_search += time.perf_counter() - t0
    cost_curve = np.asarray(done_trace.cost)  # (G, R, U)
    parts_curve = np.asarray(done_trace.parts)  # (G, R, U, 3): J_e, J_l, J_s of the mean theta
    theta_hist = np.asarray(done_trace.theta)  # (G, R, U, P)
    theta = jnp.asarray(theta)

    # ---- gradient variant (Adam through the IK pass) and CMA-ES, one run per goal and seed
    grad_run = cma_run = None
    if "gradient" in fns:
        grad_run = _stage(ck_arrays, ck_stages, "gradient", GradientTrace, save_checkpoint, progress,
                          lambda: _timed(fns["gradient"][0], *fns["gradient"][1], label="gradient",
                                         compiled=precompiled.get("gradient")))
    if "cmaes" in fns:
        from jaxhybrid.methods.cmaes import CMAESTrace

        cma_run = _stage(ck_arrays, ck_stages, "cmaes", CMAESTrace, save_checkpoint, progress,
                         lambda: _timed(fns["cmaes"][0], *fns["cmaes"][1], label="CMA-ES",
                                        compiled=precompiled.get("cmaes")))

    # ---- every rollout that is scored or drawn, in one compiled call: per goal the R search runs,
    # theta = 0, the gradient's and CMA-ES's theta, and 6 thetas of run 0's history (Fig. 4)
    eval_runs = partial(jax.jit(fns["evaluation"][0]), consts)  # goals x thetas
    eval_goals = jax.jit(jax.vmap(lambda p, th: hybrid.evaluate_rollout(kin, model, p, th, nspace, params, hconfig)))
    pick = evolution_updates(num_updates)
    zeros = jnp.zeros((num_goals, 1, nspace.num_params), jnp.float32)
    extra = [zeros]
    for run in (grad_run, cma_run):
        extra.append(jnp.asarray(run[0])[:, None] if run is not None else zeros)
    batch = jnp.concatenate([theta, *extra, jnp.asarray(theta_hist[:, 0, pick])], axis=1)
    t0 = time.perf_counter()
    compiled_eval, c_eval = precompiled["evaluation"]
    allres = progress_.call(compiled_eval, consts, problems, batch)
    w_eval = time.perf_counter() - t0 - c_eval
    part = lambda lo, hi: jax.tree.map(lambda a: a[:, lo:hi], allres)  # noqa: E731
    final = part(0, num_runs)
    initial = jax.tree.map(lambda a: jnp.broadcast_to(a[:, num_runs:num_runs + 1], a[:, :num_runs].shape), allres)
    evolution = part(num_runs + 3, batch.shape[1])
    grad_res = cma_res = None
    if grad_run is not None:
        grad_final = jax.tree.map(lambda a: a[:, num_runs + 1], allres)
        grad_res = (grad_run[2], grad_run[3], grad_run[1], grad_final)
        progress(f"[gradient] final cost {np.round(np.asarray(np.asarray(grad_final.cost.total), dtype=float), 2).tolist()}  ({grad_run[3]:.1f} s)")
    if cma_run is not None:
        cma_final = jax.tree.map(lambda a: a[:, num_runs + 2], allres)
        cma_res = (cma_run[2], cma_run[3], cma_run[1], cma_final)
        progress(f"[cma-es] final cost {np.round(np.asarray(np.asarray(cma_final.cost.total), dtype=float), 2).tolist()}  ({cma_run[3]:.1f} s)")
    return Stage(**{**vars(st), **{k: v for k, v in locals().items() if k in _OPTIMISED}})


_OPTIMISED = {'cbase', 'tbase', 'base', 'theta0', 'key', 'c_search', 'w_search', 'theta', 'cost_curve', 'parts_curve', 'theta_hist', 'eval_runs', 'eval_goals', 'final', 'initial', 'grad_res', 'cma_res', 'evolution', 'c_eval', 'w_eval'}


def evolution_updates(num_updates: int) -> np.ndarray:
    """The 6 updates whose mean theta Fig. 4 draws (first to last, evenly spaced)."""
    return np.linspace(0, num_updates - 1, 6).astype(int)


def _stage(arrays: dict, stages: dict, name: str, trace_cls, save_fn, progress, run_fn):
    """A finished stage from the checkpoint, else ``run_fn()`` and a checkpoint after it.

    Returns:
        ``(theta, trace, compile_s, wall_s)``.
    """
    rec = stages.get(name, {})
    if rec.get("done"):
        progress(f"[resume] {name}: finished before, loaded from the checkpoint")
        return (jnp.asarray(arrays[f"{name}/theta"]), checkpoint.get_tree(arrays, f"{name}/trace", trace_cls),
                float(rec["compile_s"]), float(rec["wall_s"]))
    c, w, (th, trace), _ = run_fn()
    arrays[f"{name}/theta"] = np.asarray(th)
    checkpoint.put_tree(arrays, f"{name}/trace", jax.device_get(trace))
    stages[name] = {"done": True, "compile_s": c, "wall_s": w}
    save_fn()
    return th, trace, c, w


def evaluate(st: Stage) -> dict:
    """Stage 3: every score of every method against the teacher's ground truth (a JSON-ready dict)."""
    cfg, goals, sconfig, num_updates, demo_goals, em_info, num_runs, num_goals, truth_q, cbase, tbase, base, c_search, w_search, theta, final, initial, grad_res, cma_res = st.cfg, st.goals, st.sconfig, st.num_updates, st.demo_goals, st.em_info, st.num_runs, st.num_goals, st.truth_q, st.cbase, st.tbase, st.base, st.c_search, st.w_search, st.theta, st.final, st.initial, st.grad_res, st.cma_res
    metrics = {"settings": cfg, "versions": versions(), "goals": {}, "timing": {}}
    metrics["timing"] = {
        "search": {"compile_s": c_search, "wall_s": w_search,
                   "rollouts": num_goals * num_runs * (sconfig.num_rollouts + 1) * num_updates},
        "baseline": {"compile_s": cbase, "wall_s": tbase},
    }
    if hasattr(st, "c_eval"):
        metrics["timing"]["evaluation"] = {"compile_s": st.c_eval, "wall_s": st.w_eval}
    if grad_res:
        metrics["timing"]["gradient"] = {"compile_s": grad_res[0], "wall_s": grad_res[1]}
    if cma_res:
        metrics["timing"]["cmaes"] = {"compile_s": cma_res[0], "wall_s": cma_res[1]}
    metrics["em"] = {"cartesian_loglik": float(em_info[0].log_likelihood), "joint_loglik": float(em_info[1].log_likelihood),
                     "cartesian_iters": int(em_info[0].num_iter), "joint_iters": int(em_info[1].num_iter)}
    metrics["demo_goals"] = np.asarray(demo_goals).tolist()
    for g in range(num_goals):
        gm = {"goal": np.asarray(goals[g]).tolist()}
        base_rms = float(joint_rms(base.q[g], truth_q[g]))
        gm["baseline"] = {
            "cost": float(base.cost.total[g]),
            "goal_error_mm": float(base.goal_error[g]) * 1e3,
            "joint_rms_to_teacher_rad": base_rms,
            "cartesian_rms_to_dmp_mm": float(base.cartesian_rms[g]) * 1e3,
            "min_singular_value": float(base.min_sigma[g]),
        }
        hyb_rms = joint_rms(final.q[g], truth_q[g][None])
        gm["hybrid"] = {
            "initial_cost": _stats(initial.cost.total[g]),
            "final_cost": _stats(final.cost.total[g]),
            "final_cost_parts": {k: _stats(getattr(final.cost, k)[g]) for k in ("mismatch", "limits", "smoothness")},
            "goal_error_mm": _stats(np.asarray(final.goal_error[g]) * 1e3),
            "ik_goal_error_mm": _stats(np.asarray(final.ik_goal_error[g]) * 1e3),
            "joint_rms_to_teacher_rad": _stats(hyb_rms),
            "joint_rms_improvement_vs_baseline": float(1.0 - hyb_rms.mean() / base_rms),
            # the joint DMP towards g_q*(0), before any search: what the search itself adds
            "joint_rms_to_teacher_at_theta0_rad": float(joint_rms(initial.q[g][0], truth_q[g])),
            "cartesian_rms_to_dmp_mm": _stats(np.asarray(final.cartesian_rms[g]) * 1e3),
            "min_singular_value": float(np.min(final.min_sigma[g])),
            "theta_norm": _stats(np.linalg.norm(np.asarray(theta[g]), axis=-1)),
        }
        initial_mean = float(np.mean(initial.cost.total[g]))
        gm["hybrid"]["final_over_initial_cost"] = float(np.mean(final.cost.total[g]) / initial_mean)
        gm["hybrid"]["cost_parts_per_update"] = parts_per_update(st.parts_curve[g], st.cost_curve[g], cfg["cost"]["gamma"])
        for name, res in (("gradient", grad_res), ("cmaes", cma_res)):
            if res:
                fr = res[3]
                gm[name] = {"final_cost": float(fr.cost.total[g]), "goal_error_mm": float(fr.goal_error[g]) * 1e3,
                            "joint_rms_to_teacher_rad": float(joint_rms(fr.q[g], truth_q[g])),
                            "cartesian_rms_to_dmp_mm": float(fr.cartesian_rms[g]) * 1e3}
        metrics["goals"][f"goal{g}"] = gm
    for name, (res, c_s, w_s) in registry_methods(st).items():
        metrics["timing"][name] = {"compile_s": c_s, "wall_s": w_s}
        for g in range(num_goals):
            q = np.asarray(res.q[g])
            metrics["goals"][f"goal{g}"][name] = {
                "goal_error_mm": float(res.goal_error[g]) * 1e3,
                "joint_rms_to_teacher_rad": float(joint_rms(q, truth_q[g])),
                "joint_rms_to_teacher_deg": float(np.degrees(np.sqrt(np.mean((q - np.asarray(truth_q[g])) ** 2)))),
                "cartesian_rms_to_dmp_mm": float(res.path_rms[g]) * 1e3,
                "samples_beyond_limits": int(res.num_beyond_limits[g]), "reached": bool(res.reached[g])}
    return metrics


#: Methods of the registry the experiment runs beside the paper's, when named in ``methods`` (no search:
#: one compiled call over the goals each).
REGISTRY_METHODS = ("fusion", "joint_prior", "joint_dmp0")


def registry_methods(st: Stage) -> dict:
    """name -> (AdaptResult over the goals, compile s, run s) for the :data:`REGISTRY_METHODS` in ``methods``."""
    from jaxhybrid.methods.registry import MethodContext, MethodSettings, get_method

    out = {}
    names = [m for m in REGISTRY_METHODS if m in list(st.cfg.get("methods") or ())]
    if not names:
        return out
    ctx = MethodContext(st.kin, st.nspace, st.params, st.hconfig, MethodSettings())
    key = jax.random.key(int(st.cfg["seed"]))
    for name in names:
        fn = get_method(name)
        run = jax.jit(lambda ctx, model, problems, fn=fn: jax.vmap(lambda p: fn(ctx, model, p, key))(problems))
        t0 = time.perf_counter()
        compiled = run.lower(ctx, st.model, st.problems).compile()
        c_s = time.perf_counter() - t0
        t0 = time.perf_counter()
        res = jax.tree.map(np.asarray, jax.block_until_ready(compiled(ctx, st.model, st.problems)))
        out[name] = (res, c_s, time.perf_counter() - t0)
    return out


PART_NAMES = ("J_e", "J_l", "J_s")


def parts_per_update(parts, cost, gamma) -> dict:
    """JSON-ready parts of J per update, mean over runs: ``parts`` (R, U, 3), ``cost`` (R, U).

    ``J_e``, ``J_l``, ``J_s`` are unweighted (eq. 11-13); ``gamma`` weighs them into ``cost`` (eq. 14).
    """
    parts, cost = np.asarray(parts, float), np.asarray(cost, float)
    out = {"gamma": [float(v) for v in gamma], "note": "mean theta before each update, mean over runs; "
                                                       "cost = gamma[0] J_e + gamma[1] J_l + gamma[2] J_s"}
    for i, name in enumerate(PART_NAMES):
        out[name] = parts[..., i].mean(axis=0).tolist()
    out["cost"] = cost.mean(axis=0).tolist()
    return out


def write(st: Stage, metrics: dict, progress: Callable[[str], None] = _log.info) -> dict:
    """Stage 4: ``metrics.json`` (atomically) and the figures into the run folder."""
    cfg, out, t_start, sconfig, robot, nspace, kin, demos, model, params, hconfig, truth_q, truth_x, problems, base, cost_curve, theta_hist, final, grad_res, cma_res = st.cfg, st.out, st.t_start, st.sconfig, st.robot, st.nspace, st.kin, st.demos, st.model, st.params, st.hconfig, st.truth_q, st.truth_x, st.problems, st.base, st.cost_curve, st.theta_hist, st.final, st.grad_res, st.cma_res
    if cfg["figures"]:
        t0 = time.perf_counter()
        _figures(out, cfg, robot, kin, model, demos, problems, base, final, truth_q, truth_x, cost_curve,
                 theta_hist, nspace, params, hconfig, sconfig, grad_res, cma_res, evolution=getattr(st, "evolution", None))
        metrics["timing"]["figures"] = {"wall_s": time.perf_counter() - t0}
        progress(f"[figures] written into {out} ({time.perf_counter() - t0:.1f} s)")
    if cfg.get("media"):
        metrics["media"] = write_media(st, progress)
    # metrics.json last: its presence marks the run folder as finished
    metrics["total_wall_s"] = time.perf_counter() - t_start
    write_json_atomic(out / "metrics.json", metrics)
    progress(f"[metrics] written {out / 'metrics.json'} (total {metrics['total_wall_s']:.1f} s)")
    return metrics


def write_media(st: Stage, progress: Callable[[str], None] = _log.info) -> dict:
    """The video of run 0 of the hybrid, the theta = 0 baseline and the teacher for every goal, with
    the goal marked, and the 3-D hand-path figure (:func:`jaxhybrid.paper.media.write_run_media`).

    Without a working offscreen GL the video is skipped with a logged warning (the figure is still
    written); rendering time is reported per goal apart from the optimisation's.
    """
    from jaxhybrid.paper import media

    out = {}
    for g in range(st.num_goals):
        folder = st.out if st.num_goals == 1 else st.out / f"media_goal{g}"
        motions = {"hybrid": np.asarray(st.final.q[g, 0]), "theta0": np.asarray(st.base.q[g]),
                   "teacher": np.asarray(st.truth_q[g])}
        out[f"goal{g}"] = media.write_run_media(folder, st.robot, motions, np.asarray(st.goals[g]),
                                                float(st.model.joint.params.dt), demos_x=np.asarray(st.demos.cartesian),
                                                progress=progress)
    return out


def run_experiment(cfg: dict | None = None, out_dir: str | Path = "outputs", progress: Callable[[str], None] = _log.info,
                   resume: bool = True) -> dict:
    """Run the configured experiment (prepare, optimise, evaluate, write) into ``out_dir``.

    ``resume``: go on from ``out_dir/checkpoint.npz`` when it holds this configuration's
    unfinished run (see :func:`optimise`); a checkpoint of another configuration is refused.
    """
    st = prepare(cfg, out_dir, progress, resume=resume)
    st = optimise(st, progress)
    return write(st, evaluate(st), progress)


def _figures(out, cfg, robot, kin, model, demos, problems, base, final, truth_q, truth_x, cost_curve,
             theta_hist, nspace, params, hconfig, sconfig, grad_res, cma_res, evolution=None):
    time_axis = np.asarray(demos.time[0])
    names = list(robot.joint_names)
    joint_idx = tuple(names.index(n) for n in ("WaistYaw", "RShLat", "RElbj") if n in names) or (0, 1, 2)
    num_updates = cost_curve.shape[-1]
    pick = evolution_updates(num_updates)
    if evolution is None:  # computed by optimise() in the same compiled call as the scores
        evo_fn = jax.jit(jax.vmap(jax.vmap(lambda p, th: hybrid.evaluate_rollout(kin, model, p, th, nspace, params, hconfig),
                                           in_axes=(None, 0))))
        evolution = evo_fn(problems, jnp.asarray(theta_hist[:, 0, pick]))
    for g in range(truth_q.shape[0]):
        prob = jax.tree.map(lambda a: a[g], problems)
        evo = jax.tree.map(lambda a: a[g], evolution)
        plots.trajectories_figure(
            out / f"fig4_trajectories_goal{g}.png", time_axis, np.asarray(demos.cartesian), np.asarray(demos.joints),
            np.asarray(final.ee[g, 0]), np.asarray(final.q[g, 0]), np.asarray(base.ee[g]), np.asarray(base.q[g]),
            truth_x[g], truth_q[g], evolution_q=np.asarray(evo.q), evolution_x=np.asarray(evo.ee),
            joint_idx=joint_idx, joint_names=names,
            title=f"{cfg['task']['name']}: goal {np.array2string(np.asarray(prob.goal), precision=3)} (run 0)")
    # Fig. 5: GMM over (s, f) with GMR, one Cartesian and one joint dimension
    from jaxhybrid.primitives.pdmp import forcing_dataset

    panels = []
    for pd, data_pos, dim, label in ((model.cart, demos.cartesian, 2, "Cartesian z forcing"),
                                     (model.joint, demos.joints, joint_idx[-1], f"joint {names[joint_idx[-1]]} forcing")):
        data = np.asarray(forcing_dataset(pd.params, jnp.asarray(data_pos, jnp.float32)))
        idx = [0, 1 + dim]
        panels.append({
            "data": data[:, idx], "means": np.asarray(pd.gmm.means)[:, idx],
            "covs": np.asarray(pd.gmm.covariances)[:, idx][:, :, idx], "phase": np.asarray(pd.phase),
            "gmr_mean": np.asarray(pd.forcing_mean)[:, dim], "gmr_std": np.sqrt(np.asarray(pd.forcing_cov)[:, dim, dim]),
            "label": label, "time": float(pd.params.dt) * np.arange(np.asarray(pd.phase).shape[0])})
    plots.gmm_figure(out / "fig5_gmm_gmr.png", panels, title="GMM over (s, f) and GMR")
    curves = {f"goal {g}": cost_curve[g] for g in range(cost_curve.shape[0])}
    plots.cost_figure(out / "fig6_cost.png", curves, title="reward-weighted search: cost of the mean theta (mean +- std over runs)")
    for g in range(cost_curve.shape[0]):
        per_update = sconfig.num_rollouts + 1
        comp = {"policy search (eq. 15)": (np.arange(1, num_updates + 1) * per_update, cost_curve[g])}
        notes = {"policy search (eq. 15)": f"H + 1 = {per_update} rollouts per update"}
        if grad_res:
            g_cost = np.asarray(grad_res[2].cost)[g]
            comp["gradient (Adam)"] = (2 * np.arange(1, g_cost.shape[-1] + 1), g_cost[None])
            notes["gradient (Adam)"] = "2 per Adam step (1 forward + 1 backward pass of J)"
        if cma_res:
            e_cost = np.asarray(cma_res[2].cost)[g]
            pop = int(cfg["cmaes"]["population"]) + 1
            comp["CMA-ES (evosax)"] = (np.arange(1, e_cost.shape[-1] + 1) * pop, e_cost[None])
            notes["CMA-ES (evosax)"] = f"population + 1 = {pop} rollouts per generation"
        plots.comparison_figure(out / f"fig_optimisers_goal{g}.png", comp, notes=notes, title=f"goal {g}: cost against evaluations")


def sample_reachable_goals(teacher, num: int, seed: int = 0, low=(0.12, -0.30, 0.05), high=(0.38, -0.10, 0.25)):
    """``num`` goals drawn uniformly in a box (Waist frame, m) that the teacher reaches within 1 mm."""
    rng = np.random.default_rng(seed)
    goals, truths = [], []
    while len(goals) < num:
        g = rng.uniform(low, high)
        try:
            truths.append(teacher.joint_trajectory(g))
        except InvalidInputError:
            continue
        goals.append(g)
    return np.asarray(goals), np.asarray(truths)
