"""Batched sweeps: every combination of the traced hyper-parameters in one compiled, vmapped call.

The reward-weighted search (eq. 15) and the cost (eq. 8-14) take their hyper-parameters as arrays
(:class:`jaxhybrid.methods.search.SearchParams`: ``c``, ``noise_chol``; :class:`jaxhybrid.methods.hybrid.HybridParams`:
``gamma``, ``d_floor``), so a sweep over them, over seeds and over Cartesian goals is one ``vmap``
over a flattened combination axis K instead of one compile (or one hydra job) per value:

* :func:`sweep_axes` validates the value lists eagerly, naming the setting (``sweep.c``, ...);
* :func:`make_grid` forms their cartesian product as arrays with a leading axis K;
* :func:`floor_precisions` computes the step precisions of every ``d_floor`` value once;
* :func:`make_sweep_fn` is the pure single-combination function (search + final rollout); the
  caller vmaps and jits it;
* :func:`run_sweep` is the eager shell: one compile, then the combination axis in chunks of
  ``batch_size`` (the last chunk padded, so every chunk runs the same compiled function);
* :func:`sweep_command` is ``jaxhybrid sweep``: it writes ``results.csv`` and ``results.json``, then
  a short ``metrics.json`` (timing, the lowest-cost row) whose presence marks the job finished.

The D floor ``rho`` enters the model through the regularised step precisions
(:func:`jaxhybrid.methods.costs.step_precisions`), which only depend on the fitted joint pDMP: one fit
serves every ``d_floor``; the precisions of each value are an input of the one compiled call, indexed
per combination (``d_floor`` itself is traced as ``HybridParams.d_floor``).

Hydra multirun stays the tool for structural settings (task, robot, method, shapes).
"""

from __future__ import annotations

import csv
import io
import itertools
import json
import logging
import math
import numbers
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, List, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxhybrid.methods import costs as _costs
from jaxhybrid.methods import hybrid
from jaxhybrid.app.config import RunConfig
from jaxhybrid._files import atomic_write
from jaxhybrid.app.provenance import versions
from jaxhybrid.errors import InvalidInputError
from jaxhybrid.methods.search import SearchConfig, SearchParams, make_search_params, run_search

log = logging.getLogger("jaxhybrid.app.sweep")

FORMAT = "jaxhybrid-sweep"
#: The swept axes, in the order of the combination axis (the last one varies fastest).
AXES = ("c", "sigma_eps", "gamma", "d_floor", "seeds", "goals")


# ------------------------------------------------------------------ the configuration schema


@dataclass
class SweepAxes:
    """Value lists of ``jaxhybrid sweep``; an empty list uses the single value of the normal config.

    Attributes:
        c: temperatures of eq. 15 (default ``[optimizer.c]``).
        sigma_eps: exploration variances, Sigma_eps = sigma_eps I (default ``[optimizer.sigma_eps]``).
        gamma: cost weights (3 values each; default ``[cost.gamma]``).
        d_floor: relative floors of the step covariances (default ``[cost.d_floor]``).
        seeds: PRNG seeds of the search (default ``[seed]``).
        goals: Cartesian goals (default ``task.goals``).
        batch_size: combinations per compiled call (0: all at once); bounds the memory of a large sweep.
    """

    c: List[float] = field(default_factory=list)
    sigma_eps: List[float] = field(default_factory=list)
    gamma: List[List[float]] = field(default_factory=list)
    d_floor: List[float] = field(default_factory=list)
    seeds: List[int] = field(default_factory=list)
    goals: List[List[float]] = field(default_factory=list)
    batch_size: int = 0


@dataclass
class SweepConfig(RunConfig):
    """:class:`jaxhybrid.app.config.RunConfig` plus the ``sweep`` section (hydra schema ``sweep_schema``)."""

    sweep: SweepAxes = field(default_factory=SweepAxes)


def register() -> None:
    """Store :class:`SweepConfig` in hydra's ConfigStore as ``sweep_schema`` (done at import)."""
    try:
        from hydra.core.config_store import ConfigStore
    except ImportError:  # hydra is only needed by the command line
        return
    ConfigStore.instance().store(name="sweep_schema", node=SweepConfig)


register()


# ------------------------------------------------------------------ eager validation of the axes


def _is_number(v) -> bool:
    return isinstance(v, numbers.Real) and not isinstance(v, bool) and math.isfinite(float(v))


def _as_list(name: str, values) -> list:
    if values is None:
        return []
    if isinstance(values, (str, bytes)) or not isinstance(values, (list, tuple)):
        raise InvalidInputError(name, f"must be a list of values (e.g. {name}=[1,3]), got {values!r}")
    return list(values)


def _positive_numbers(name: str, values) -> list[float]:
    out = []
    for v in values:
        if not _is_number(v) or float(v) <= 0:
            raise InvalidInputError(name, f"every value must be a positive finite number, got {v!r} in {list(values)}")
        out.append(float(v))
    return out


def _vectors(name: str, values, *, nonnegative: bool) -> list[list[float]]:
    out = []
    for v in values:
        if isinstance(v, (str, bytes)) or not isinstance(v, (list, tuple)) or len(v) != 3 \
                or not all(_is_number(x) for x in v) or (nonnegative and any(float(x) < 0 for x in v)):
            what = "3 finite non-negative weights" if nonnegative else "3 finite coordinates (m)"
            raise InvalidInputError(name, f"every entry must be {what}, got {v!r}")
        out.append([float(x) for x in v])
    return out


def sweep_axes(cfg: dict) -> dict[str, list]:
    """The validated value list of every axis (empty lists filled from the normal config).

    Args:
        cfg: the composed config (a plain dict); its ``sweep`` section may be absent.

    Returns:
        ``{"c": [...], "sigma_eps": [...], "gamma": [[...]], "d_floor": [...], "seeds": [...],
        "goals": [[...]]}``, every list non-empty.

    Raises:
        InvalidInputError: naming the setting (``sweep.c``, ...) for a value of the wrong type or
            range, or ``sweep.goals`` when neither it nor ``task.goals`` holds a goal.

    Examples:
        >>> from jaxhybrid.app.config import defaults
        >>> cfg = defaults()
        >>> cfg["sweep"] = {"c": [1, 3], "seeds": [0, 1, 2]}
        >>> axes = sweep_axes(cfg)
        >>> axes["c"], axes["d_floor"], len(axes["goals"]), len(combinations(axes))
        ([1.0, 3.0], [0.01], 2, 12)
        >>> cfg["sweep"] = {"c": "3"}
        >>> sweep_axes(cfg)
        Traceback (most recent call last):
        ...
        jaxhybrid.errors.InvalidInputError: sweep.c: must be a list of values (e.g. sweep.c=[1,3]), got '3'
    """
    sw = dict(cfg.get("sweep") or {})
    known = set(AXES) | {"batch_size"}
    for k in sw:
        if k not in known:
            raise InvalidInputError(f"sweep.{k}", f"unknown sweep setting; known: {sorted(known)}")
    raw = {a: _as_list(f"sweep.{a}", sw.get(a)) for a in AXES}
    opt, cost = cfg["optimizer"], cfg["cost"]
    axes = {
        "c": _positive_numbers("sweep.c", raw["c"]) or _positive_numbers("optimizer.c", [opt["c"]]),
        "sigma_eps": _positive_numbers("sweep.sigma_eps", raw["sigma_eps"])
        or _positive_numbers("optimizer.sigma_eps", [opt["sigma_eps"]]),
        "gamma": _vectors("sweep.gamma", raw["gamma"], nonnegative=True)
        or _vectors("cost.gamma", [cost["gamma"]], nonnegative=True),
        "d_floor": _positive_numbers("sweep.d_floor", raw["d_floor"])
        or _positive_numbers("cost.d_floor", [cost["d_floor"]]),
    }
    seeds = []
    for v in raw["seeds"] or [cfg.get("seed", 0)]:
        if isinstance(v, bool) or not isinstance(v, numbers.Integral) or v < 0:
            raise InvalidInputError("sweep.seeds", f"every seed must be a non-negative integer, got {v!r}")
        seeds.append(int(v))
    axes["seeds"] = seeds
    goals = _vectors("sweep.goals", raw["goals"], nonnegative=False)
    if not goals:
        task_goals = _as_list("task.goals", cfg["task"].get("goals"))
        if task_goals and _is_number(task_goals[0]):  # one goal given as (3,)
            task_goals = [task_goals]
        goals = _vectors("task.goals", task_goals, nonnegative=False)
    if not goals:
        raise InvalidInputError("sweep.goals", "no goal to sweep: give sweep.goals=[[x,y,z],...] or task.goals")
    axes["goals"] = goals
    return axes


def batch_size(cfg: dict) -> int:
    """``sweep.batch_size`` validated (0: all combinations in one call)."""
    v = (cfg.get("sweep") or {}).get("batch_size", 0)
    if v is None:
        return 0
    if isinstance(v, bool) or not isinstance(v, numbers.Integral) or v < 0:
        raise InvalidInputError("sweep.batch_size", f"must be a non-negative integer (0: all at once), got {v!r}")
    return int(v)


# ------------------------------------------------------------------ the grid and the pure core


class SweepGrid(NamedTuple):
    """Every combination, flattened to a leading axis K (the cartesian product of the axes)."""

    c: jax.Array  # (K,) temperature of eq. 15
    noise_chol: jax.Array  # (K, P, P) Cholesky factor of Sigma_eps = sigma_eps I
    gamma: jax.Array  # (K, 3) cost weights
    d_floor: jax.Array  # (K,) relative floor of the step covariances
    key: jax.Array  # (K,) PRNG keys, jax.random.key(seed)
    goal: jax.Array  # (K, 3) Cartesian goal
    goal_index: jax.Array  # (K,) int32 index of the goal in the goal axis (for its reference)
    d_floor_index: jax.Array  # (K,) int32 index of d_floor in the d_floor axis (for its precisions)


class SweepOutcome(NamedTuple):
    """What one combination gives (leading axis K after vmap)."""

    theta: jax.Array  # (P,) final null-space parameters
    final_cost: jax.Array  # () J at the final theta (eq. 14)
    initial_cost: jax.Array  # () J at theta = 0
    goal_error: jax.Array  # () |fk(q_N) - goal| (m)
    joint_rms: jax.Array  # () RMS over time and joints of q - q_ref (rad)
    num_beyond_limits: jax.Array  # () samples of the executed trajectory beyond a joint limit
    limit_violation: jax.Array  # () largest distance beyond a limit (rad)
    ess_last: jax.Array  # () effective sample size of the last update's weights
    cost_trace: jax.Array  # (U,) cost of the mean theta before each update
    final_parts: jax.Array  # (3,) J_e, J_l, J_s (eq. 11-13, unweighted) at the final theta: final_cost = gamma @ them


def combinations(axes: dict[str, list]) -> list[dict]:
    """The cartesian product of ``axes`` as a list of settings dicts (the order of the grid)."""
    names = list(AXES)
    return [dict(zip(names, combo)) for combo in itertools.product(*(axes[n] for n in names))]


def make_grid(axes: dict[str, list], num_params: int, dtype=None) -> SweepGrid:
    """The arrays of every combination of ``axes`` (from :func:`sweep_axes`), leading axis K."""
    dtype = dtype or jnp.result_type(float)
    combos = combinations(axes)
    goal_pos = {tuple(g): i for i, g in reversed(list(enumerate(axes["goals"])))}
    floor_pos = {v: i for i, v in reversed(list(enumerate(axes["d_floor"])))}
    sp = {(c, s): make_search_params(num_params, c=c, sigma_eps=s) for c in axes["c"] for s in axes["sigma_eps"]}
    return SweepGrid(  # c and Sigma_eps's Cholesky factor exactly as make_search_params gives them
        c=jnp.asarray(np.stack([np.asarray(sp[k["c"], k["sigma_eps"]].c) for k in combos]), dtype),
        noise_chol=jnp.asarray(np.stack([np.asarray(sp[k["c"], k["sigma_eps"]].noise_chol) for k in combos]), dtype),
        gamma=jnp.asarray([k["gamma"] for k in combos], dtype),
        d_floor=jnp.asarray([k["d_floor"] for k in combos], dtype),
        key=jax.vmap(jax.random.key)(jnp.asarray([k["seeds"] for k in combos], jnp.uint32)),
        goal=jnp.asarray([k["goals"] for k in combos], dtype),
        goal_index=jnp.asarray([goal_pos[tuple(k["goals"])] for k in combos], jnp.int32),
        d_floor_index=jnp.asarray([floor_pos[k["d_floor"]] for k in combos], jnp.int32),
    )


def with_d_floor(model: hybrid.HybridModel, d_floor) -> hybrid.HybridModel:
    """``model`` with its step precisions regularised by ``d_floor`` instead (pure, traceable)."""
    p = model.joint.params
    prec = _costs.step_precisions(model.joint.forcing_cov, model.joint.phase, p.tau, p.dt, d_floor)
    return model._replace(precisions=prec.astype(model.precisions.dtype))


def floor_precisions(model: hybrid.HybridModel, d_floors) -> jax.Array:
    """(F, N, D, D) the step precisions of every value of the d_floor axis, computed eagerly.

    Computed once per value (not per combination) and the same way :func:`jaxhybrid.methods.hybrid.fit_model`
    computes them, so a combination's cost is the one of a model fitted with its ``d_floor``: these
    precisions reach ~1e8 at small floors, where a jitted recomputation would round differently.
    """
    dtype = model.precisions.dtype
    return jnp.stack([with_d_floor(model, jnp.asarray(v, dtype)).precisions for v in d_floors])


def make_sweep_fn(kin, model: hybrid.HybridModel, nullspace, params: hybrid.HybridParams,
                  config: hybrid.HybridConfig, search_config: SearchConfig, references: jax.Array,
                  precisions: jax.Array | None = None) -> Callable:
    """The single-combination function ``fn(combo: SweepGrid row) -> SweepOutcome`` (pure; vmap it).

    For one combination: the model with the precisions of its ``d_floor``, the problem of its goal,
    the eq.-15 search (:func:`jaxhybrid.methods.search.run_search`, ``search_config.num_updates`` updates
    from theta = 0 with its key, ``c`` and ``noise_chol``) on :func:`jaxhybrid.methods.hybrid.batch_cost`
    with its ``gamma`` and ``d_floor``, then :func:`jaxhybrid.methods.hybrid.evaluate_rollout` at the final theta.

    Args:
        references: (G, N, D) joint reference per goal of the goal axis (the joint RMS is to it).
        precisions: (F, N, D, D) step precisions per value of the d_floor axis
            (:func:`floor_precisions`); ``None`` recomputes them inside the call from ``combo.d_floor``.
    """
    def one(combo: SweepGrid) -> SweepOutcome:
        hp = params._replace(gamma=combo.gamma.astype(params.gamma.dtype), d_floor=combo.d_floor.astype(params.d_floor.dtype))
        if precisions is None:
            m = with_d_floor(model, hp.d_floor)
        else:
            m = model._replace(precisions=precisions[combo.d_floor_index])
        problem = hybrid.make_problem(m, combo.goal, config)
        theta0 = jnp.zeros((nullspace.num_params,), model.q_start.dtype)
        sparams = SearchParams(c=combo.c.astype(theta0.dtype), noise_chol=combo.noise_chol.astype(theta0.dtype))
        cost = lambda th: hybrid.batch_cost(kin, m, problem, th, nullspace, hp, config)  # noqa: E731
        theta, trace = run_search(combo.key, cost, theta0, sparams, search_config)
        res = hybrid.evaluate_rollout(kin, m, problem, theta, nullspace, hp, config)
        ref = references[combo.goal_index]
        return SweepOutcome(theta=theta, final_cost=res.cost.total, initial_cost=trace.cost[0],
                            goal_error=res.goal_error, joint_rms=jnp.sqrt(jnp.mean(jnp.square(res.q - ref))),
                            num_beyond_limits=res.num_beyond_limits, limit_violation=res.limit_violation,
                            ess_last=trace.ess[-1], cost_trace=trace.cost,
                            final_parts=jnp.stack([res.cost.mismatch, res.cost.limits, res.cost.smoothness]))

    return one


class SweepTiming(NamedTuple):
    compile_s: float
    run_s: float
    num_combinations: int
    num_batches: int
    batch_size: int


def run_sweep(sweep_fn: Callable, grid: SweepGrid, batch: int = 0,
              progress: Callable[[str], None] = log.info) -> tuple[SweepOutcome, SweepTiming]:
    """Compile ``jax.vmap(sweep_fn)`` once and run it over the K combinations of ``grid``.

    Args:
        sweep_fn: from :func:`make_sweep_fn`.
        grid: from :func:`make_grid` (K combinations).
        batch: combinations per call (0 or >= K: one call). The last chunk is padded by repeating
            combinations, so every chunk runs the same compiled function; padding is dropped.

    Returns:
        The outcomes (NumPy, leading axis K) and the timing (compile and run seconds apart).
    """
    k = int(grid.c.shape[0])
    b = k if batch <= 0 else min(int(batch), k)
    num_batches = -(-k // b)
    index = np.resize(np.arange(k), num_batches * b).reshape(num_batches, b)  # pads with the first combos
    batched = jax.jit(jax.vmap(sweep_fn))
    first = jax.tree.map(lambda a: a[index[0]], grid)
    progress(f"[sweep] compiling one call of {b} combinations ...")
    t0 = time.perf_counter()
    compiled = batched.lower(first).compile()
    compile_s = time.perf_counter() - t0
    progress(f"[sweep] compiled in {compile_s:.1f} s; {k} combinations in {num_batches} call(s)")
    outs = []
    t0 = time.perf_counter()
    for i in range(num_batches):
        out = jax.block_until_ready(compiled(jax.tree.map(lambda a: a[index[i]], grid)))
        outs.append(jax.device_get(out))
        progress(f"[sweep] call {i + 1}/{num_batches} done ({time.perf_counter() - t0:.1f} s)")
    run_s = time.perf_counter() - t0
    stacked = jax.tree.map(lambda *a: np.concatenate(a)[:k], *outs)
    return stacked, SweepTiming(compile_s, run_s, k, num_batches, b)


# ------------------------------------------------------------------ the command


COLUMNS = ("combination", "c", "sigma_eps", "gamma", "d_floor", "seed", "goal", "final_cost", "initial_cost",
           "goal_error_mm", "joint_rms_deg", "samples_beyond_limits", "limit_violation_rad", "ess_last",
           "final_J_e", "final_J_l", "final_J_s")


def result_rows(axes: dict, out: SweepOutcome) -> list[dict]:
    """One JSON-ready row per combination: its settings and its scores."""
    rows = []
    for i, combo in enumerate(combinations(axes)):
        rows.append({
            "combination": i, "c": combo["c"], "sigma_eps": combo["sigma_eps"], "gamma": combo["gamma"],
            "d_floor": combo["d_floor"], "seed": combo["seeds"], "goal": combo["goals"],
            "final_cost": float(out.final_cost[i]), "initial_cost": float(out.initial_cost[i]),
            "goal_error_mm": float(out.goal_error[i]) * 1e3, "joint_rms_deg": float(np.degrees(out.joint_rms[i])),
            "samples_beyond_limits": int(out.num_beyond_limits[i]),
            "limit_violation_rad": float(out.limit_violation[i]), "ess_last": float(out.ess_last[i]),
            **{f"final_{name}": float(out.final_parts[i, j]) for j, name in enumerate(("J_e", "J_l", "J_s"))},
        })
    return rows


def _csv_text(rows: list[dict]) -> str:
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=COLUMNS, lineterminator="\n")
    writer.writeheader()
    for r in rows:
        writer.writerow({k: (" ".join(f"{x:g}" for x in r[k]) if isinstance(r[k], list) else r[k]) for k in COLUMNS})
    return buf.getvalue()


def sweep_job(cfg: dict, out_dir: str, build: Callable, progress: Callable[[str], None] = log.info) -> dict:
    """One sweep job: every combination of ``cfg["sweep"]`` in one compiled call; writes
    ``results.csv`` and ``results.json`` (rows, timing, versions, settings) into ``out_dir``.

    ``build(cfg, goals)`` returns ``(robot, demos, policy, references, reference_kind)``: the fitted
    :class:`~jaxhybrid.app.policy.HybridPolicy` and the (G, N, D) joint reference each goal is scored
    against (the command line's :func:`jaxhybrid.cli.sweep_command` builds them from the config).
    Every value list is validated before anything is built or compiled.
    """
    t_start = time.perf_counter()
    axes = sweep_axes(cfg)
    batch = batch_size(cfg)
    opt = cfg["optimizer"]
    sconfig = SearchConfig(int(opt["num_rollouts"]), int(opt["num_updates"]), str(opt["weighting"]))
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    num = int(np.prod([len(v) for v in axes.values()]))
    progress(f"[sweep] {num} combinations: " + ", ".join(f"{a} x{len(axes[a])}" for a in AXES))
    robot, demos, policy, refs, ref_kind = build(cfg, axes["goals"])
    progress(f"[fit] {robot.name}: {demos.joints.shape[0]} demos x {demos.joints.shape[1]} samples; "
             f"joint RMS against the {ref_kind.replace('_', ' ')}")
    dtype = policy.model.q_start.dtype
    grid = make_grid(axes, policy.nullspace.num_params, dtype)
    fn = make_sweep_fn(policy.kin, policy.model, policy.nullspace, policy.params, policy.config, sconfig,
                       jnp.asarray(refs, dtype), floor_precisions(policy.model, axes["d_floor"]))
    outcome, timing = run_sweep(fn, grid, batch, progress)
    rows = result_rows(axes, outcome)
    result = {
        "format": FORMAT, "axes": axes, "reference": ref_kind, "rows": rows,
        "timing": {"compile_s": timing.compile_s, "run_s": timing.run_s, "combinations": timing.num_combinations,
                   "calls": timing.num_batches, "batch_size": timing.batch_size,
                   "rollouts": timing.num_combinations * (sconfig.num_rollouts + 1) * sconfig.num_updates,
                   "total_wall_s": time.perf_counter() - t_start},
        "versions": versions(), "settings": cfg,
    }
    with atomic_write(out / "results.csv") as tmp:
        tmp.write_text(_csv_text(rows))
    with atomic_write(out / "results.json") as tmp:
        tmp.write_text(json.dumps(result, indent=2, default=float))
    best = min(rows, key=lambda r: r["final_cost"] if math.isfinite(r["final_cost"]) else math.inf)
    # last: its presence marks a finished job (a re-run multirun over the same sweep dir skips it)
    summary = {"format": FORMAT + "-summary", "results": "results.json", "timing": result["timing"],
               "combinations": len(rows), "lowest_final_cost": best}
    with atomic_write(out / "metrics.json") as tmp:
        tmp.write_text(json.dumps(summary, indent=2, default=float))
    progress(f"[sweep] written {out / 'results.json'}: {num} combinations, compile {timing.compile_s:.1f} s, "
             f"run {timing.run_s:.1f} s; lowest final cost {best['final_cost']:.4g} at c={best['c']:g} "
             f"sigma_eps={best['sigma_eps']:g} d_floor={best['d_floor']:g} seed={best['seed']}")
    return result


__all__ = ["SweepAxes", "SweepConfig", "SweepGrid", "SweepOutcome", "SweepTiming", "sweep_axes", "batch_size",
           "combinations", "make_grid", "with_d_floor", "floor_precisions", "make_sweep_fn", "run_sweep", "result_rows", "sweep_job"]
