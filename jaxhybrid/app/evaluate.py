"""Leave-one-demonstration-out evaluation: every method scored the same way against held-out demos.

For each demonstration k of a set of M: fit on the other M - 1; the goal is demo k's last
Cartesian point and the start its first joint posture; run every chosen method for every seed;
score against demo k. All M folds are fitted in one compiled call (``vmap`` of
:func:`jaxhybrid.methods.hybrid.fit_model_arrays` over stacked training sets), and each method runs over all
folds and seeds in one compiled call.

Scores (per fold and seed):

* ``E_q_deg`` -- the primary joint metric: the root of the mean over samples and joints of the squared
  difference to the held-out joint demo, in degrees (both on the common, linearly time-normalised
  time base). ``E_q_norm_rad`` is the norm-over-joints variant in rad (``sqrt(D)`` times larger in
  the same units) kept for the paper's COMAN figures.
* ``E_g_mm`` -- |fk(q_N) - goal| in mm; ``final_posture_deg`` -- RMS over joints at the last sample;
* ``path_rms_mm`` -- RMS distance of the executed hand path to the held-out Cartesian demo;
* ``samples_beyond_limits`` -- samples with some joint beyond its limits; ``cost_ratio`` -- J(theta*)/J(0);
* per method: ``compile_s`` and ``wall_s`` of its one call over all folds and seeds.

References without a goal input, scored the same way: ``mean_of_demos`` (the mean joint trajectory
of the other demos) and ``joint_pdmp`` (the joint probabilistic DMP rolled out alone from the
held-out start towards the others' mean final posture; it ignores the Cartesian goal).

Full-pose policies (``orientation=True``) are scored on the orientation too, against the held-out
demo's recorded hand orientations (the goal orientation is the held-out demo's last one):

* ``E_angle_deg`` -- angle between the executed final hand orientation and the goal's (degrees);
* ``path_angle_rms_deg`` -- RMS angle between the executed and the held-out demo's orientations;
* ``cone_fraction`` (with ``cone_deg``) -- fraction of samples whose hand axis ``cone_axis`` lies
  within ``cone_deg`` of the reference orientation's, the reference being the mean of the
  demonstrations' first orientations (:func:`jaxhybrid.methods.scores.reference_from_first_samples`);
  the held-out demonstrations' own fraction is reported beside it (``demos_cone_fraction``).

The summary holds medians of every score, the win rate on E_q of every ordered pair of methods
(fraction of folds where the first is strictly lower, seeds averaged per fold) and the paired
Wilcoxon signed-rank p-value (scipy).
"""

from __future__ import annotations

import csv
import functools
import json
import os
import time
import warnings
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from jaxhybrid.methods import hybrid
from jaxhybrid.methods import registry as _methods
from jaxhybrid._files import atomic_write
from jaxhybrid.errors import GoalNotReachedWarning, InvalidInputError

REFERENCES = ("mean_of_demos", "joint_pdmp")
SCORES = ("E_q_deg", "E_q_norm_rad", "E_g_mm", "final_posture_deg", "path_rms_mm", "samples_beyond_limits",
          "cost_ratio")
POSE_SCORES = ("E_angle_deg", "path_angle_rms_deg", "cone_fraction")


def fold_arrays(demos, quats: bool = False):
    """Training sets of the M folds: (M, M-1, N, 3) Cartesian and (M, M-1, N, D) joint arrays
    (and, with ``quats``, the (M, M-1, N, 4) orientations)."""
    m = demos.cartesian.shape[0]
    idx = np.array([[j for j in range(m) if j != k] for k in range(m)])
    out = (np.asarray(demos.cartesian)[idx], np.asarray(demos.joints)[idx])
    return out + (np.asarray(demos.quats)[idx],) if quats else out


def _pose_quats(policy, demos) -> np.ndarray:
    """The validated, sign-continuous (M, N, 4) wxyz orientations of a full-pose evaluation."""
    return hybrid.check_demo_quats(demos, policy.kin)


#: The folds' start hand poses as one compiled call each (eagerly, the chain walk was ~40 small compiles).
_fk_batch = jax.jit(lambda kin, q: jax.vmap(kin.fk)(q))
_fk_pose_batch = jax.jit(lambda kin, q: jax.vmap(kin.fk_pose)(q))


def fold_time_bases(policy, demos):
    """(M,) tau and dt of each fold's DMPs: from that fold's training demos only, when the policy took
    tau from the data (the mean recorded duration; dt keeps the policy's N samples); else the policy's own."""
    from jaxhybrid.app.policy import _durations

    tau, dt = float(policy.model.joint.params.tau), float(policy.model.joint.params.dt)
    m = demos.cartesian.shape[0]
    if policy.info.get("tau_source") != "mean demonstration duration":
        return np.full(m, tau), np.full(m, dt)
    durations = _durations(demos)
    taus = np.array([np.mean(np.delete(durations, k)) for k in range(m)])
    return taus, taus * (dt / tau)


def fit_folds(policy, demos):
    """All M leave-one-out models in one compiled call (leading axis M), with the EM diagnostics.

    Nothing of the held-out demonstration enters its fold's model: the DMPs' tau and dt come from the
    fold's training demos (:func:`fold_time_bases`), as do the GMMs and the demonstrations' means."""
    pose = policy.orientation
    dtype = policy.model.q_start.dtype
    p_cart0, p_joint0 = policy.model.cart.params, policy.model.joint.params
    taus, dts = (jnp.asarray(a, dtype) for a in fold_time_bases(policy, demos))
    p_carts = jax.vmap(lambda t, d: p_cart0._replace(tau=t, dt=d))(taus, dts)
    p_joints = jax.vmap(lambda t, d: p_joint0._replace(tau=t, dt=d))(taus, dts)
    starts = jnp.asarray(np.asarray(demos.joints)[:, 0], dtype)
    lower, upper = policy.model.lower, policy.model.upper
    kw = hybrid.gmm_kwargs(policy.config)  # "auto": each fold chooses its GMM states from its own training demos
    if pose:
        kw["orientation_chart"] = policy.config.orientation_chart
    if not pose:
        cart, joints = fold_arrays(demos)
        cart, joints = jnp.asarray(cart, dtype), jnp.asarray(joints, dtype)
        x_starts = _fk_batch(policy.kin, starts)
        choice = _fold_choices(kw, (p_carts, p_joints, cart, joints))
        fit = jax.jit(jax.vmap(
            lambda pc, pj, c, j, q, x, ch: hybrid.fit_model_arrays(pc, pj, c, j, q, x, lower, upper,
                                                                   policy.params.d_floor, gmm_choice=ch, **kw)))
        return fit(p_carts, p_joints, cart, joints, starts, x_starts, choice)
    cart, joints, quats = fold_arrays(demos._replace(quats=_pose_quats(policy, demos)), quats=True)
    cart, joints, quats = jnp.asarray(cart, dtype), jnp.asarray(joints, dtype), jnp.asarray(quats, dtype)
    x_starts, quat_starts = _fk_pose_batch(policy.kin, starts)
    choice = _fold_choices(kw, (p_carts, p_joints, cart, joints, None, quats))
    fit = jax.jit(jax.vmap(
        lambda pc, pj, c, j, q, x, qu, q0, ch: hybrid.fit_model_arrays(pc, pj, c, j, q, x, lower, upper,
                                                                       policy.params.d_floor, quats=qu, quat_start=q0,
                                                                       gmm_choice=ch, **kw)))
    models, infos = fit(p_carts, p_joints, cart, joints, starts, x_starts, quats, quat_starts, choice)
    cone = getattr(policy, "cone", None)
    if cone is not None:  # each fold's constraint from its own training demos (eager: flags and a mean)
        from jaxhybrid.methods.axis_cone import fit_cone

        m = quats.shape[0]
        flags = getattr(demos, "flags", None) or {}
        per = [fit_cone(cone, quats[k], {n: np.asarray(f)[[j for j in range(m) if j != k]] for n, f in flags.items()},
                        dtype=dtype) for k in range(m)]
        models = models._replace(cone=jax.tree.map(lambda *a: jnp.stack(a), *per))
    return models, infos


def _spread(ks) -> str:
    vals, counts = np.unique(np.asarray(ks).astype(int), return_counts=True)
    return ", ".join(f"{v} ({c} folds)" for v, c in zip(vals, counts))


def _fold_choices(kw: dict, args: tuple):
    """(M, 4) GMM choices of the M folds (``num_components="auto"``), one fold after another (lax.map; a
    vmapped choice waits on its slowest EM lane), or ``None`` when the number of states is fixed."""
    if kw.get("selection") is None:
        return None
    extra = {k: kw[k] for k in ("orientation_chart",) if k in kw}
    return _choose_folds(args, selection=kw["selection"], em_config=kw["em_config"], **extra)


@functools.partial(jax.jit, static_argnames=("selection", "em_config", "orientation_chart"))
def _choose_folds(args, *, selection, em_config, orientation_chart="start"):
    def one(a):
        pc, pj, c, j = a[:4]
        quats = a[5] if len(a) > 5 else None
        return hybrid.choose_gmm(pc, pj, c, j, None, selection=selection, em_config=em_config, quats=quats,
                                 orientation_chart=orientation_chart)

    return jax.lax.map(one, args)


def _rms_deg(a, b):
    return np.degrees(np.sqrt(np.mean((a - b) ** 2, axis=(-2, -1))))


def pose_score(ee_quat, held_quat, goal_quat, *, reference=None, cone_deg=None, cone_axis: int = 2) -> dict:
    """Orientation scores of executed hand orientations ``ee_quat`` (..., N, 4) against the held-out
    demo's (..., N, 4) and the goal orientation (..., 4) (all wxyz; module docstring)."""
    from jaxhybrid.methods import scores as osc

    ee_quat, held_quat = jnp.asarray(ee_quat), jnp.asarray(held_quat)
    goal_quat = jnp.broadcast_to(jnp.asarray(goal_quat), ee_quat.shape[:-2] + (4,))
    flat = lambda a, k: a.reshape((-1,) + a.shape[a.ndim - k:])  # noqa: E731
    lead = ee_quat.shape[:-2]
    held_quat = jnp.broadcast_to(held_quat, ee_quat.shape)
    out = {"E_angle_deg": np.asarray(jax.vmap(osc.goal_angle_error_deg)(flat(ee_quat, 2)[:, -1], flat(goal_quat, 1))),
           "path_angle_rms_deg": np.asarray(jax.vmap(osc.path_angle_rms_deg)(flat(ee_quat, 2), flat(held_quat, 2)))}
    if cone_deg is not None:
        out["cone_fraction"] = np.asarray(jax.vmap(lambda a: osc.axis_cone_fraction(a, reference, cone_axis, cone_deg))(
            flat(ee_quat, 2)))
    return {k: v.reshape(lead).astype(float) for k, v in out.items()}


def score(q, ee, held_q, held_x, goal, lower, upper):
    """Scores of executed trajectories ``q`` (..., N, D) with hand paths ``ee`` (..., N, 3)."""
    beyond = np.maximum(np.maximum(lower - q, q - upper), 0.0)
    return {
        "E_q_deg": _rms_deg(q, held_q),
        "E_q_norm_rad": np.sqrt(np.mean(np.sum((q - held_q) ** 2, axis=-1), axis=-1)),
        "E_g_mm": np.linalg.norm(ee[..., -1, :] - goal, axis=-1) * 1e3,
        "final_posture_deg": np.degrees(np.sqrt(np.mean((q[..., -1, :] - held_q[..., -1, :]) ** 2, axis=-1))),
        "path_rms_mm": np.sqrt(np.mean(np.sum((ee - held_x) ** 2, axis=-1), axis=-1)) * 1e3,
        "samples_beyond_limits": np.sum(np.any(beyond > 1e-9, axis=-1), axis=-1).astype(float),
    }


def leave_one_out(policy, demos, *, methods=("hybrid", "theta0", "joint_prior"), num_seeds: int = 5, seed: int = 0,
                  settings: _methods.MethodSettings | None = None, progress=None, cone_deg: float | None = None,
                  cone_axis: int = 2) -> dict:
    """Leave-one-demo-out evaluation of ``methods`` with the settings of ``policy``.

    Args:
        policy: a :class:`~jaxhybrid.app.policy.HybridPolicy` fitted on ``demos`` (its tau, dt, robot,
            kinematics, null space and cost settings are used for every fold).
        demos: the M >= 2 demonstrations it was fitted on.
        methods: registered method names.
        num_seeds: seeds per fold (batched).
        seed: base PRNG seed; fold k, seed r uses ``fold_in(fold_in(key(seed), k), r)``.
        settings: method settings (default: the policy's).
        progress: optional callable receiving one line of text per stage.
        cone_deg, cone_axis: full-pose policies: score the fraction of samples whose hand axis
            ``cone_axis`` lies within ``cone_deg`` degrees of the reference orientation (the mean of
            the demos' first orientations); ``None``: not scored.

    Returns:
        A JSON-ready dict: ``folds`` (per fold: name, goal, and per method the scores of every seed),
        ``summary`` (medians, win rates, Wilcoxon p), ``timing``, ``settings``; plus ``arrays``
        (NumPy, not JSON): executed trajectories per method (M, S, N, D).
    """
    say = progress or (lambda s: None)
    m = int(np.shape(demos.joints)[0])
    if m < 2:
        raise InvalidInputError("demos", f"leave-one-out needs at least 2 demonstrations, got {m}")
    if isinstance(num_seeds, bool) or not isinstance(num_seeds, (int, np.integer)) or num_seeds < 1:
        raise InvalidInputError("num_seeds", f"must be a positive integer, got {num_seeds!r}")
    for name in methods:
        _methods.get_method(name)
    settings = settings or policy.settings
    names = list(demos.names) if getattr(demos, "names", ()) else [f"demo{k}" for k in range(m)]
    held_q, held_x = np.asarray(demos.joints, float), np.asarray(demos.cartesian, float)
    goals, starts = held_x[:, -1], held_q[:, 0]
    lower, upper = np.asarray(policy.model.lower, float), np.asarray(policy.model.upper, float)
    pose = policy.orientation
    if cone_deg is not None:
        if not pose:
            raise InvalidInputError("cone_deg", "the cone score needs a full-pose policy (orientation=True)")
        if isinstance(cone_deg, bool) or not isinstance(cone_deg, (int, float, np.floating)) or not 0 < cone_deg <= 180:
            raise InvalidInputError("cone_deg", f"must be an angle in (0, 180] degrees, got {cone_deg!r}")
        if cone_axis not in (0, 1, 2):
            raise InvalidInputError("cone_axis", f"must be 0 (x), 1 (y) or 2 (z), got {cone_axis!r}")
    held_quat = reference = None
    if pose:
        from jaxhybrid.methods.scores import reference_from_first_samples

        held_quat = _pose_quats(policy, demos)
        reference = reference_from_first_samples(jnp.asarray(held_quat[:, 0]))

    t0 = time.perf_counter()
    models, (cart_info, joint_info) = fit_folds(policy, demos)
    jax.block_until_ready(models)
    fit_s = time.perf_counter() - t0
    say(f"[loo] fitted {m} folds in one call ({fit_s:.1f} s)")
    if models.gmm_choice is not None:
        ch = np.asarray(models.gmm_choice)
        say(f"[loo] GMM states chosen per fold from its training demos: Cartesian K {_spread(ch[:, 0])}, joint K "
            f"{_spread(ch[:, 2])}")
    dtype = policy.model.q_start.dtype
    # one compiled call each (eagerly these were ~20 small compiles)
    if pose:  # the goal orientation is the held-out demo's last one
        problems = jax.jit(jax.vmap(lambda mdl, g, gq: hybrid.make_problem(mdl, g, policy.config, goal_quat=gq)))(
            models, jnp.asarray(goals, dtype), jnp.asarray(held_quat[:, -1], dtype))
    else:
        problems = jax.jit(jax.vmap(lambda mdl, g: hybrid.make_problem(mdl, g, policy.config)))(
            models, jnp.asarray(goals, dtype))
    keys = jax.jit(lambda base: jax.vmap(lambda k: jax.vmap(lambda r: jax.random.fold_in(jax.random.fold_in(base, k), r))(
        jnp.arange(num_seeds)))(jnp.arange(m)))(jax.random.key(seed))

    results, timing, arrays = {}, {"fit_s": fit_s}, {}
    ctx = policy.context(settings)
    for name in methods:
        fn = _methods.get_method(name)
        per_seed = jax.vmap(fn, in_axes=(None, None, None, 0))
        batched = jax.jit(jax.vmap(per_seed, in_axes=(None, 0, 0, 0)))  # ctx is a traced argument
        t0 = time.perf_counter()
        compiled = batched.lower(ctx, models, problems, keys).compile()
        c_s = time.perf_counter() - t0
        t0 = time.perf_counter()
        out = jax.block_until_ready(compiled(ctx, models, problems, keys))
        w_s = time.perf_counter() - t0
        out = jax.tree.map(np.asarray, jax.device_get(out))
        sc = score(out.q, out.ee, held_q[:, None], held_x[:, None], goals[:, None], lower, upper)
        reached = np.asarray(out.reached if out.reached is not None
                             else out.goal_error <= policy.config.goal_tolerance, bool)
        sc["reached"] = reached.astype(float)  # (M, S): 1 where the goal was reached (as adapt's ``reached``)
        if not reached.all():
            missed = sorted({names[k] for k in np.argwhere(~reached)[:, 0]})
            warnings.warn(f"{name}: the goal was not reached on {int((~reached).sum())} of {reached.size} runs "
                          f"(folds {', '.join(missed)}); their scores are kept, with reached = 0",
                          GoalNotReachedWarning, stacklevel=2)
        init = out.initial_cost
        sc["cost_ratio"] = np.where(np.abs(init) > 0, out.cost.total / np.where(init == 0, 1, init), 1.0)
        if pose:
            sc.update(pose_score(out.ee_quat, held_quat[:, None], held_quat[:, None, -1], reference=reference,
                                 cone_deg=cone_deg, cone_axis=cone_axis))
        results[name] = sc
        arrays[name] = out.q
        timing[name] = {"compile_s": c_s, "wall_s": w_s}
        angle = f", max angle {np.max(sc['E_angle_deg']):.3f} deg" if pose else ""
        say(f"[loo] {name}: median E_q {np.median(sc['E_q_deg']):.2f} deg, max E_g {np.max(sc['E_g_mm']):.3f} mm{angle} "
            f"({w_s:.1f} s + {c_s:.1f} s compile)")

    # references that need no search and no goal
    others_mean = np.stack([held_q[[j for j in range(m) if j != k]].mean(0) for k in range(m)])  # (M, N, D)
    fk = jax.jit(jax.vmap(jax.vmap(hybrid.position_fk(policy.kin))))
    fk_pose = jax.jit(jax.vmap(jax.vmap(policy.kin.fk_pose))) if pose else None
    ref_q = {"mean_of_demos": others_mean,
             "joint_pdmp": np.asarray(jax.vmap(lambda mdl, q0: hybrid._towards(
                 mdl.joint_affine, q0, mdl.q_final_mean, policy.config.exact_endpoint))(models, jnp.asarray(starts, dtype)))}
    for name, q in ref_q.items():
        ee = np.asarray(fk(jnp.asarray(q, dtype)))
        sc = score(q[:, None], ee[:, None], held_q[:, None], held_x[:, None], goals[:, None], lower, upper)
        sc["cost_ratio"] = np.full((m, 1), np.nan)
        if pose:
            ref_quat = np.asarray(fk_pose(jnp.asarray(q, dtype))[1])
            sc.update(pose_score(ref_quat[:, None], held_quat[:, None], held_quat[:, None, -1], reference=reference,
                                 cone_deg=cone_deg, cone_axis=cone_axis))
        results[name] = sc
        arrays[name] = q[:, None]
    orientation = None
    if pose:
        orientation = {"goal": "the held-out demo's last recorded orientation",
                       "reference_wxyz": np.asarray(reference).tolist(),
                       "reference": "mean (chordal L2) of the demonstrations' first orientations"}
        if cone_deg is not None:
            from jaxhybrid.methods.scores import axis_cone_fraction

            own = np.asarray(jax.vmap(lambda a: axis_cone_fraction(a, reference, cone_axis, cone_deg))(
                jnp.asarray(held_quat)))
            orientation.update({"cone_deg": float(cone_deg), "cone_axis": int(cone_axis),
                                "demos_cone_fraction": own.tolist(), "demos_cone_fraction_median": float(np.median(own))})

    folds = []
    for k in range(m):
        folds.append({"name": names[k], "goal": goals[k].tolist(), "start": starts[k].tolist(),
                      "em_loglik": [float(cart_info.log_likelihood[k]), float(joint_info.log_likelihood[k])],
                      **({} if models.gmm_choice is None else {"gmm": dict(zip(
                          ("cartesian_k", "cartesian_reg", "joint_k", "joint_reg"),
                          (float(v) for v in np.asarray(models.gmm_choice[k]))))}),
                      "methods": {meth: {s: np.asarray(v[k]).tolist() for s, v in sc.items()} for meth, sc in results.items()}})
    return {"num_folds": m, "num_seeds": num_seeds, "methods": list(methods), "references": list(REFERENCES),
            "orientation": orientation, "folds": folds, "summary": summarise(results), "timing": timing,
            "settings": {k: getattr(settings, k) for k in settings.__dataclass_fields__},
            "policy": {k: policy.info.get(k) for k in ("tau", "dt", "num_steps", "q_start_source")},
            "arrays": arrays}


def summarise(results: dict) -> dict:
    """Medians of every score, pairwise E_q win rates and paired Wilcoxon p-values (per-fold means)."""
    from scipy.stats import wilcoxon

    med = {meth: {s: float(np.nanmedian(v)) if np.any(np.isfinite(v)) else None for s, v in sc.items()}
           for meth, sc in results.items()}
    per_fold = {meth: np.mean(sc["E_q_deg"], axis=-1) for meth, sc in results.items()}
    wins, pvals = {}, {}
    for a in per_fold:
        for b in per_fold:
            if a == b:
                continue
            wins[f"{a}<{b}"] = float(np.mean(per_fold[a] < per_fold[b]))
            diff = per_fold[a] - per_fold[b]
            if np.allclose(diff, 0) or len(diff) < 2:
                pvals[f"{a}|{b}"] = 1.0
            else:
                pvals[f"{a}|{b}"] = float(wilcoxon(per_fold[a], per_fold[b]).pvalue)
    spread = {meth: {"E_q_deg_p25": float(np.percentile(per_fold[meth], 25)),
                     "E_q_deg_p75": float(np.percentile(per_fold[meth], 75))} for meth in per_fold}
    return {"median": med, "E_q_deg_quartiles": spread, "win_rate_E_q": wins, "wilcoxon_p_E_q": pvals}


def _atomic_text(path: Path, text: str) -> None:
    with atomic_write(path) as tmp:
        tmp.write_text(text)


def write_results(result: dict, out_dir, *, figure: bool = True, title: str = "") -> dict:
    """Write ``metrics.json``, ``folds.csv`` and (optionally) ``fig_loo_paired.png`` into ``out_dir``."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    doc = {k: v for k, v in result.items() if k != "arrays"}
    _atomic_text(out / "metrics.json", json.dumps(doc, indent=2))
    first = result["folds"][0]["methods"] if result["folds"] else {}
    extra = [s for s in POSE_SCORES if any(s in sc for sc in first.values())]
    rows = [["fold", "method", "seed", *SCORES, *extra, "reached"]]
    for fold in result["folds"]:
        for meth, sc in fold["methods"].items():
            for r in range(len(sc["E_q_deg"])):
                reached = int(sc["reached"][r]) if "reached" in sc else ""  # the references have no goal
                rows.append([fold["name"], meth, r, *[sc[s][r] for s in SCORES], *[sc[s][r] for s in extra], reached])
    import io

    buf = io.StringIO()
    csv.writer(buf).writerows(rows)
    _atomic_text(out / "folds.csv", buf.getvalue())
    paths = {"metrics": str(out / "metrics.json"), "csv": str(out / "folds.csv")}
    if figure:
        per_fold = {meth: [float(np.mean(f["methods"][meth]["E_q_deg"])) for f in result["folds"]]
                    for meth in result["methods"] + result["references"]}
        paired_dots_figure(out / "fig_loo_paired.png", per_fold, [f["name"] for f in result["folds"]],
                           ylabel="E_q: joint RMS to the held-out demo [deg]", title=title)
        paths["figure"] = str(out / "fig_loo_paired.png")
    return paths


def format_table(result: dict) -> str:
    """A Markdown table of the medians (and E_q quartiles) per method."""
    med, q = result["summary"]["median"], result["summary"]["E_q_deg_quartiles"]
    pose = bool(result.get("orientation"))
    cone = pose and result["orientation"].get("cone_deg") is not None
    head = ("| method | E_q median [deg] (IQR) | E_g median [mm] | E_g max [mm] | final posture [deg] | hand path RMS [mm] "
            "| samples beyond limits (total) | cost ratio |")
    if pose:
        head += " angle max [deg] | path angle RMS [deg] |" + (" in cone median [%] |" if cone else "")
    lines = [head, "|" + "---|" * (head.count("|") - 1)]
    for meth in result["methods"] + result["references"]:
        vals = lambda s: [v for f in result["folds"] for v in f["methods"][meth][s]]  # noqa: E731
        all_eg = vals("E_g_mm")
        beyond = sum(vals("samples_beyond_limits"))
        cr = med[meth]["cost_ratio"]
        line = (f"| {meth} | {med[meth]['E_q_deg']:.2f} ({q[meth]['E_q_deg_p25']:.2f}-{q[meth]['E_q_deg_p75']:.2f}) "
                f"| {med[meth]['E_g_mm']:.3f} | {max(all_eg):.3f} | {med[meth]['final_posture_deg']:.2f} "
                f"| {med[meth]['path_rms_mm']:.1f} | {int(beyond)} | {'-' if cr is None else f'{cr:.3f}'} |")
        if pose:
            line += f" {max(vals('E_angle_deg')):.3f} | {med[meth]['path_angle_rms_deg']:.2f} |"
            if cone:
                line += f" {100 * med[meth]['cone_fraction']:.1f} |"
        lines.append(line)
    if cone:
        o = result["orientation"]
        lines.append(f"\nThe held-out demonstrations themselves: median {100 * o['demos_cone_fraction_median']:.1f} % of "
                     f"samples within {o['cone_deg']:g} degrees (hand axis {'xyz'[o['cone_axis']]}) of the reference.")
    return "\n".join(lines)


def paired_dots_figure(path, per_fold: dict, fold_names, *, ylabel: str, title: str = "") -> None:
    """One column of dots per method, the folds joined by grey lines (paired comparison)."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    names = list(per_fold)
    fig, ax = plt.subplots(figsize=(1.6 * len(names) + 2, 4.5))
    vals = np.array([per_fold[n] for n in names])  # (methods, folds)
    for k in range(vals.shape[1]):
        ax.plot(range(len(names)), vals[:, k], color="0.8", lw=0.8, zorder=1)
    for i, n in enumerate(names):
        ax.scatter(np.full(vals.shape[1], i), vals[i], s=18, zorder=2, label=n)
        ax.plot([i - 0.25, i + 0.25], [np.median(vals[i])] * 2, color="k", lw=2, zorder=3)
    ax.set_xticks(range(len(names)))
    ax.set_xticklabels(names, rotation=20)
    ax.set_ylabel(ylabel)
    ax.set_title(title or f"leave-one-demo-out, {vals.shape[1]} folds (black: median)")
    fig.tight_layout()
    tmp = Path(str(path) + ".tmp.png")
    fig.savefig(tmp, dpi=110)
    plt.close(fig)
    os.replace(tmp, path)
