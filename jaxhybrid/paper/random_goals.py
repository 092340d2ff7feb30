"""Every method on random reachable goals of the COMAN teacher (``jaxhybrid random-goals``).

:func:`run_random_goals` draws ``num_goals`` goals uniformly in a box that the teacher reaches
(:func:`jaxhybrid.paper.experiment.sample_reachable_goals`), fits the hybrid model once on the
task's demonstrations, and runs every comparator of :data:`METHODS` through the method registry
(:func:`jaxhybrid.methods.registry.get_method`): the no-search baselines ``theta0``, ``joint_prior`` and
``joint_dmp0``, the paper's ``hybrid`` (eq. 15) and the improved ``hybrid_residual``
(:mod:`jaxhybrid.methods.variants`). Each method is compiled once, vmapped over goals, and run over the
goals in batches of ``goal_batch`` (the last batch padded), with a progress line per batch; goal g
always gets the PRNG key ``fold_in(key(seed), g)``, so a result does not depend on the batching.

Scores against the teacher's own motion towards the goal (:func:`jaxhybrid.app.evaluate.score`, the
leave-one-out scores): ``E_q_deg`` (primary: RMS over samples and joints, degrees), ``E_g_mm``,
``samples_beyond_limits``, ``final_posture_deg`` and ``path_rms_mm`` (to the teacher's hand path).
The summary holds the median and quartiles of every score per method, the best baseline (lowest
median ``E_q_deg``), every method's win rate against it and against the per-goal best baseline,
and the paired Wilcoxon p-value.

After every method the finished methods' arrays go into ``random_goals_checkpoint.npz``
(:mod:`jaxhybrid.app.checkpoint`, atomic); a run started again on the folder with the same settings
loads them instead of running them again. ``random_goals.json`` and ``fig_random_goals.png`` are
written atomically at the end.
"""

from __future__ import annotations

import dataclasses
import logging
import time
from pathlib import Path
from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np

from jaxhybrid.app import checkpoint
from jaxhybrid.methods import hybrid
from jaxhybrid.methods import registry as _methods
from jaxhybrid.app import progress as progress_
from jaxhybrid.errors import InvalidInputError
from jaxhybrid.app.evaluate import score
from jaxhybrid.paper import plots

#: The comparators, in the order of the table and the figure.
METHODS = ("theta0", "joint_prior", "joint_dmp0", "hybrid", "hybrid_residual")
#: The methods without a search: the best of them (lowest median E_q) is "the best baseline".
BASELINES = ("theta0", "joint_prior", "joint_dmp0")
SCORES = ("E_q_deg", "E_g_mm", "samples_beyond_limits", "final_posture_deg", "path_rms_mm")
CHECKPOINT = "random_goals_checkpoint.npz"
#: What a checkpoint keeps of a method's :class:`~jaxhybrid.methods.registry.AdaptResult` (all (G, ...)).
_KEPT = ("q", "ee", "goal_error", "num_beyond_limits", "initial_cost")
_log = logging.getLogger("jaxhybrid.random_goals")


def method_settings(cfg: dict) -> _methods.MethodSettings:
    """The registered methods' settings from the run config (``optimizer`` and ``prior`` sections)."""
    opt, prior = cfg["optimizer"], cfg.get("prior") or {}
    sigma = opt["sigma_eps"]
    return _methods.MethodSettings(num_updates=int(opt["num_updates"]), num_rollouts=int(opt["num_rollouts"]),
                                   c=float(opt["c"]), sigma_eps=float(sigma) if np.ndim(sigma) == 0 else sigma,
                                   weighting=str(opt["weighting"]), prior=str(prior.get("kind", "pdmp")),
                                   prior_gain=float(prior.get("gain", 1.0)))


def method_functions(names, settings: _methods.MethodSettings) -> dict:
    """name -> method function; a residual variant gets the run's update and rollout counts."""
    from jaxhybrid.methods import variants

    out = {}
    for name in names:
        fn = _methods.get_method(name)  # an unknown name lists the registered ones
        vs = getattr(fn, "settings", None)
        if isinstance(vs, variants.ResidualSettings):
            fn = variants.make_residual_method(dataclasses.replace(
                vs, num_updates=settings.num_updates, num_rollouts=settings.num_rollouts))
        out[name] = fn
    return out


def _settings_record(name, fn, settings) -> dict:
    own = getattr(fn, "settings", None)
    src = own if own is not None else settings
    return {"name": name, **dataclasses.asdict(src)}


def goal_keys(seed: int, num_goals: int) -> jax.Array:
    """(G,) PRNG keys, goal g: ``fold_in(key(seed), g)`` (independent of the batching)."""
    base = jax.random.key(int(seed))
    return jax.vmap(lambda g: jax.random.fold_in(base, g))(jnp.arange(num_goals))


def run_batched(fn, ctx, model, problems, keys, goal_batch: int, label: str, progress) -> tuple[dict, float, float]:
    """One compile of ``vmap(fn)`` over goals, run in batches of ``goal_batch`` (last one padded).

    Returns:
        The kept fields of the results (NumPy, leading axis G) plus ``cost`` parts, the compile and
        the run seconds.
    """
    num = int(keys.shape[0])
    b = num if goal_batch <= 0 else min(int(goal_batch), num)
    num_batches = -(-num // b)
    index = np.resize(np.arange(num), num_batches * b).reshape(num_batches, b)
    batched = jax.vmap(fn, in_axes=(None, None, 0, 0))  # ctx and model are traced arguments
    take = lambda i: (jax.tree.map(lambda a: a[index[i]], problems), keys[index[i]])  # noqa: E731
    compiled, compile_s = progress_.compile_call(batched, ctx, model, *take(0), label=label)
    outs, t0 = [], time.perf_counter()
    for i in range(num_batches):
        res = jax.device_get(progress_.call(compiled, ctx, model, *take(i)))
        outs.append({**{k: np.asarray(getattr(res, k)) for k in _KEPT},
                     **{f"cost/{k}": np.asarray(getattr(res.cost, k)) for k in res.cost._fields}})
        progress(f"[random goals] {label}: goals {min((i + 1) * b, num)}/{num}  ({time.perf_counter() - t0:.1f} s)")
    run_s = time.perf_counter() - t0
    return {k: np.concatenate([o[k] for o in outs])[:num] for k in outs[0]}, compile_s, run_s


def _quartiles(x) -> dict:
    x = np.asarray(x, float)
    return {"median": float(np.median(x)), "p25": float(np.percentile(x, 25)), "p75": float(np.percentile(x, 75)),
            "min": float(x.min()), "max": float(x.max()), "mean": float(x.mean())}


def summarise(scores: dict, baselines=BASELINES) -> dict:
    """Quartiles of every score, the best baseline, win rates and Wilcoxon p-values on ``E_q_deg``.

    Args:
        scores: method -> score name -> (G,) per-goal values.
        baselines: the methods among which the best baseline is chosen (those present).
    """
    from scipy.stats import wilcoxon

    eq = {m: np.asarray(s["E_q_deg"], float) for m, s in scores.items()}
    base = [m for m in baselines if m in eq]
    if not base:
        raise InvalidInputError("methods", f"need at least one baseline of {tuple(baselines)} to compare with")
    best = min(base, key=lambda m: float(np.median(eq[m])))
    per_goal_best = np.min(np.stack([eq[m] for m in base]), axis=0)
    out = {"stats": {m: {k: _quartiles(v) for k, v in s.items()} for m, s in scores.items()},
           "samples_beyond_limits_total": {m: int(np.sum(s["samples_beyond_limits"])) for m, s in scores.items()},
           "goals_with_samples_beyond_limits": {m: int(np.sum(np.asarray(s["samples_beyond_limits"]) > 0))
                                                for m, s in scores.items()},
           "best_baseline": best, "win_rate_vs_best_baseline": {}, "tie_rate_vs_best_baseline": {},
           "win_rate_vs_per_goal_best_baseline": {}, "wilcoxon_p_vs_best_baseline": {},
           "median_gain_vs_best_baseline_deg": {}}
    for m, v in eq.items():
        out["win_rate_vs_best_baseline"][m] = float(np.mean(v < eq[best]))
        out["tie_rate_vs_best_baseline"][m] = float(np.mean(v == eq[best]))
        out["win_rate_vs_per_goal_best_baseline"][m] = float(np.mean(v < per_goal_best))
        out["median_gain_vs_best_baseline_deg"][m] = float(np.median(eq[best] - v))
        diff = v - eq[best]
        out["wilcoxon_p_vs_best_baseline"][m] = 1.0 if np.allclose(diff, 0) or diff.size < 2 else \
            float(wilcoxon(v, eq[best]).pvalue)
    return out


def format_table(result: dict) -> str:
    """A Markdown table of the medians (IQR) per method and the win rates against the best baseline."""
    s = result["summary"]
    best = s["best_baseline"]
    lines = [f"| method | E_q median [deg] (IQR) | E_g median / max [mm] | final posture median [deg] | "
             f"samples beyond limits (goals) | wins vs {best} | wins vs per-goal best baseline | Wilcoxon p vs {best} |",
             "|---|---|---|---|---|---|---|---|"]
    for m in result["methods"]:
        st = s["stats"][m]
        eq, eg = st["E_q_deg"], st["E_g_mm"]
        lines.append(f"| {m} | {eq['median']:.2f} ({eq['p25']:.2f}-{eq['p75']:.2f}) | {eg['median']:.4f} / {eg['max']:.4f} "
                     f"| {st['final_posture_deg']['median']:.2f} | {s['samples_beyond_limits_total'][m]} "
                     f"({s['goals_with_samples_beyond_limits'][m]}) | {s['win_rate_vs_best_baseline'][m] * 100:.0f} % "
                     f"| {s['win_rate_vs_per_goal_best_baseline'][m] * 100:.0f} % | {s['wilcoxon_p_vs_best_baseline'][m]:.3g} |")
    return "\n".join(lines)


def write_figure(result: dict, path) -> Path:
    """``fig_random_goals.png`` from a result (or its saved JSON): every method's per-goal E_q, then
    ``hybrid_residual`` against the best baseline and the paper's ``hybrid`` against ``theta0``."""
    methods, best = result["methods"], result["summary"]["best_baseline"]
    eq = {m: [row["methods"][m]["E_q_deg"] for row in result["goals"]] for m in methods}
    pairs = [(x, y) for x, y in ((best, "hybrid_residual"), ("theta0", "hybrid")) if x in methods and y in methods and x != y]
    return plots.random_goals_figure(path, eq, pairs=pairs, baselines=result["baselines"], title=(
        f"{result['num_goals']} random reachable goals, {result['settings']['task']['name']}: joint RMS to the teacher"))


def run_random_goals(cfg: dict | None, out_dir, num_goals: int = 100, seed: int = 0,
                     progress: Callable[[str], None] = _log.info, *, methods=METHODS, goal_batch: int = 25,
                     resume: bool = True) -> dict:
    """Every method of ``methods`` on ``num_goals`` random reachable goals; see the module docstring.

    Args:
        cfg: run settings (merged over :data:`jaxhybrid.paper.experiment.DEFAULTS`); the methods'
            update and rollout counts, ``c``, ``sigma_eps`` and weighting come from ``optimizer``.
        out_dir: folder of ``random_goals.json``, ``fig_random_goals.png`` and the checkpoint.
        num_goals: goals (>= 1); seed: seed of the goals (the methods' keys come from ``cfg["seed"]``).
        methods: registered method names (at least one of :data:`BASELINES`).
        goal_batch: goals per compiled call (0: all at once).
        resume: load the finished methods of a checkpoint of the same settings.

    Returns:
        The JSON-ready result (also written) plus ``arrays``: per method the executed joint
        trajectories (G, N, D), and ``truth_q`` (G, N, D) (NumPy, not in the JSON).
    """
    from jaxhybrid.paper import experiment as ex

    cfg = ex.merge(ex.DEFAULTS, cfg)
    if isinstance(num_goals, bool) or not isinstance(num_goals, (int, np.integer)) or num_goals < 1:
        raise InvalidInputError("num_goals", f"must be a positive integer, got {num_goals!r}")
    if isinstance(goal_batch, bool) or not isinstance(goal_batch, (int, np.integer)) or goal_batch < 0:
        raise InvalidInputError("goal_batch", f"must be a non-negative integer (0: all at once), got {goal_batch!r}")
    methods = tuple(methods)
    if not any(m in BASELINES for m in methods):
        raise InvalidInputError("methods", f"need at least one baseline of {BASELINES}, got {methods}")
    settings = method_settings(cfg)
    fns = method_functions(methods, settings)
    robot = ex.make_robot(cfg)
    nspace = ex.make_nullspace(cfg["nullspace"], robot)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    t_start = time.perf_counter()
    cfg_hash = checkpoint.config_hash({"cfg": {k: cfg[k] for k in ex.PAPER_KEYS + ("prior",) if k not in ex.OUTPUT_ONLY_KEYS},
                                       "num_goals": int(num_goals), "seed": int(seed)})
    ck_path = out / CHECKPOINT
    ck = checkpoint.load(ck_path, cfg_hash) if resume else None
    arrays = dict(ck.arrays) if ck is not None else {}
    stages = {k: dict(v) for k, v in ck.stages.items()} if ck is not None else {}

    robot, kin, teacher, demos, demo_goals, model, em_info, params, hconfig = progress_.call(
        ex.setup, cfg, robot, label="fitting the model (EM; compiles on a cold cache)")
    goals_np, truth_q = ex.sample_reachable_goals(teacher, int(num_goals), int(seed))
    dtype = model.q_start.dtype
    goals = jnp.asarray(goals_np, dtype)
    problems = jax.jit(jax.vmap(hybrid.make_problem, in_axes=(None, 0, None)), static_argnums=2)(model, goals, hconfig)
    truth_x = np.asarray(jax.jit(jax.vmap(jax.vmap(kin.fk)))(jnp.asarray(truth_q, dtype)))
    keys = goal_keys(int(cfg["seed"]), int(num_goals))
    ctx = _methods.MethodContext(kin, nspace, params, hconfig, settings)
    progress(f"[random goals] {num_goals} goals, methods {', '.join(methods)}; {settings.num_updates} updates x "
             f"{settings.num_rollouts} rollouts for the searches; device {jax.devices()[0]}")

    lower, upper = np.asarray(model.lower, float), np.asarray(model.upper, float)
    results, timing = {}, {}
    for name in methods:
        if stages.get(name, {}).get("done"):
            res = {k[len(name) + 1:]: v for k, v in arrays.items() if k.startswith(name + "/")}
            timing[name] = {k: stages[name][k] for k in ("compile_s", "wall_s")}
            progress(f"[resume] {name}: finished before, loaded from {ck_path}")
        else:
            res, c_s, w_s = run_batched(fns[name], ctx, model, problems, keys, goal_batch, name, progress)
            timing[name] = {"compile_s": c_s, "wall_s": w_s}
            arrays.update({f"{name}/{k}": v for k, v in res.items()})
            stages[name] = {"done": True, **timing[name]}
            checkpoint.save(ck_path, cfg_hash, arrays, stages, config=cfg)
        results[name] = res

    scores = {}
    for name, res in results.items():
        sc = score(res["q"].astype(float), res["ee"].astype(float), truth_q, truth_x, goals_np, lower, upper)
        scores[name] = {k: np.asarray(sc[k], float) for k in SCORES}
    summary = summarise(scores)
    rows = []
    for g in range(int(num_goals)):
        row = {"goal": goals_np[g].tolist(), "methods": {}}
        for name, res in results.items():
            r = {k: float(scores[name][k][g]) for k in SCORES}
            r["cost"] = {k: float(res[f"cost/{k}"][g]) for k in ("total", "mismatch", "limits", "smoothness")}
            r["initial_cost"] = float(res["initial_cost"][g])
            row["methods"][name] = r
        rows.append(row)
    result = {
        "format": "jaxhybrid-random-goals", "num_goals": int(num_goals), "goal_seed": int(seed),
        "methods": list(methods), "baselines": [m for m in BASELINES if m in methods],
        "reference": "the teacher's joint motion towards each goal (sample_reachable_goals)",
        "scores": {"E_q_deg": "RMS over samples and joints of q - q_teacher [deg] (primary)",
                   "E_g_mm": "|fk(q_N) - goal| [mm]", "samples_beyond_limits": "samples with a joint beyond its limits",
                   "final_posture_deg": "RMS over joints at the last sample [deg]",
                   "path_rms_mm": "RMS distance of the hand path to the teacher's [mm]",
                   "cost": "each method's own cost at its result (not comparable across methods)"},
        "summary": summary,
        "method_settings": {m: _settings_record(m, fns[m], settings) for m in methods},
        "timing": {**timing, "total_wall_s": None},
        "goals": rows, "settings": cfg, "versions": ex.versions(),
        "dtype": str(np.dtype(dtype)),
    }
    write_figure(result, out / "fig_random_goals.png")
    result["timing"]["total_wall_s"] = time.perf_counter() - t_start
    ex.write_json_atomic(out / "random_goals.json", result)
    best, wins = summary["best_baseline"], summary["win_rate_vs_best_baseline"]
    progress(f"[random goals] best baseline {best}; median E_q " + ", ".join(
        f"{m} {summary['stats'][m]['E_q_deg']['median']:.2f}" for m in methods) + " deg; wins vs best baseline "
        + ", ".join(f"{m} {wins[m] * 100:.0f}%" for m in methods if m != best) + f"; written {out}")
    return {**result, "arrays": {m: results[m]["q"] for m in methods}, "truth_q": truth_q}
