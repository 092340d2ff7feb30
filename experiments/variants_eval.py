"""Every comparator, the ``hybrid_residual`` variant and ``fusion`` on the teacher families and on the
Sawyer leave-one-out; writes ``variants_eval.json`` and ``variants_eval.md``.

    python experiments/variants_eval.py --out docs/results            # defaults below
    python experiments/variants_eval.py --quick                        # a smoke run (minutes)

Teacher families (jaxhybrid.paper.teacher): per family ``--sets`` demonstration sets (demonstrator
``person = i``, demo seed i), each fitted on its own, ``--goals-per-set`` random reachable goals per
set (one run each, all goals of a set and method in one jitted call), ground truth = the set's
teacher demonstrating that goal. Sawyer: leave-one-demo-out on the 15 participant demos
(:func:`jaxhybrid.app.evaluate.leave_one_out`). Joint score: RMS over samples and joints, degrees.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from jaxhybrid.demos import datasets
from jaxhybrid.methods import hybrid
from jaxhybrid.methods import variants
from jaxhybrid.demos.demonstrations import make_demonstrations
from jaxhybrid.app.evaluate import leave_one_out
from jaxhybrid.methods.registry import MethodSettings
from jaxhybrid.paper.coman import coman
from jaxhybrid.paper.experiment import sample_reachable_goals
from jaxhybrid.paper.teacher import FAMILIES, demo_sets
from jaxhybrid.app.policy import HybridPolicy

BASELINES = ("theta0", "joint_prior", "mean_of_demos")
COLUMNS = ("theta0", "joint_prior", "mean_of_demos", "joint_pdmp", "hybrid", "hybrid_residual", "fusion")
#: the references ``fusion`` is judged against: the best of these per goal
REFERENCES = ("theta0", "joint_prior", "mean_of_demos", "joint_pdmp")


def rms_deg(q, truth):
    return np.degrees(np.sqrt(np.mean((np.asarray(q) - truth) ** 2, axis=(-2, -1))))


def beyond(q, lo, hi):
    return np.sum(np.any((q < lo - 1e-9) | (q > hi + 1e-9), axis=-1), axis=-1)


def summarise(eq: dict, eg: dict, nb: dict, variant: str = "hybrid_residual") -> dict:
    """Per-goal arrays -> the issue's target numbers."""
    best = np.min(np.stack([eq[b] for b in BASELINES]), axis=0)
    v, jp = eq[variant], eq["joint_prior"]
    return {
        "num": int(v.shape[0]),
        "median_E_q_deg": {m: float(np.median(x)) for m, x in eq.items()},
        "max_E_g_mm": {m: float(np.max(x)) for m, x in eg.items()},
        "samples_beyond_limits": {m: int(np.sum(x)) for m, x in nb.items()},
        "frac_variant_le_best_baseline": float(np.mean(v <= best + 1e-6)),
        "frac_variant_goal_le_1mm": float(np.mean(eg[variant] <= 1.0)),
        "frac_variant_strictly_better_than_joint_prior": float(np.mean(v < jp - 1e-6)),
        "median_gain_vs_joint_prior_deg": float(np.median(jp - v)),
        "frac_hybrid_le_best_baseline": float(np.mean(eq["hybrid"] <= best + 1e-6)) if "hybrid" in eq else None,
        **({"frac_fusion_le_best_reference": float(np.mean(eq["fusion"] <= np.min(np.stack([eq[b] for b in REFERENCES]), 0)
                                                          + 1e-6)),
            "frac_fusion_goal_le_1mm": float(np.mean(eg["fusion"] <= 1.0))} if "fusion" in eq else {}),
    }


def run_families(robot, families, args, vs: variants.ResidualSettings, say) -> dict:
    """Every set of every family: fitted one by one, then each method runs over all sets and goals
    in one jitted call (vmap over sets of vmap over goals)."""
    from jaxhybrid.methods.registry import get_method

    lo, hi = np.asarray(robot.lower), np.asarray(robot.upper)
    hyb = MethodSettings(num_updates=args.family_updates, num_rollouts=args.rollouts)
    labels, models, problems, truths, goal_list, demo_means, pols = [], [], [], [], [], [], []
    t0 = time.perf_counter()
    for fam in families:
        for i, (teacher, (t, x, q, _)) in enumerate(demo_sets(robot, fam, num_sets=args.sets, num_demos=args.num_demos,
                                                             num_steps=args.num_steps)):
            goals, truth = sample_reachable_goals(teacher, args.goals_per_set, seed=100 + i)
            pol = HybridPolicy.fit(make_demonstrations(list(t), list(x), list(q)), robot, settings=hyb)
            probs = [pol.problem(g) for g in goals]
            labels.append(fam), models.append(pol.model), truths.append(truth), goal_list.append(goals)
            problems.append(jax.tree.map(lambda *a: jnp.stack(a), *probs))
            demo_means.append(np.asarray(q).mean(0)), pols.append(pol)
    say(f"[families] {len(models)} sets generated and fitted ({time.perf_counter() - t0:.0f} s)")
    stack = lambda xs: jax.tree.map(lambda *a: jnp.stack(a), *xs)  # noqa: E731
    model_b, prob_b = stack(models), stack(problems)
    num_sets, num_goals = len(models), args.goals_per_set
    keys = jax.vmap(lambda k: jax.random.split(k, num_goals))(jax.random.split(jax.random.key(0), num_sets))
    ctx = pols[0].context(hyb)
    ctx_one_branch = pols[0].context(dataclasses.replace(hyb, branches=False))
    outs = {}
    extra = ("hybrid_residual_one_branch",) if getattr(args, "compare_branches", False) else ()
    for m in ("theta0", "joint_prior", "hybrid", "hybrid_residual", "fusion", *extra):
        t1 = time.perf_counter()
        if m == "hybrid_residual":
            one = lambda mdl, p, k: variants.run_residual(ctx, mdl, p, k, vs)  # noqa: E731
        elif m == "hybrid_residual_one_branch":  # the variant started from joint_prior (method.branches=false)
            one = lambda mdl, p, k: variants.run_residual(ctx_one_branch, mdl, p, k, vs)  # noqa: E731
        else:
            fn = get_method(m)
            one = lambda mdl, p, k, fn=fn: (fn(ctx, mdl, p, k), jnp.zeros((1,)))  # noqa: E731
        run = jax.jit(jax.vmap(jax.vmap(one, in_axes=(None, 0, 0))))
        outs[m] = jax.tree.map(np.asarray, jax.device_get(run(model_b, prob_b, keys)))
        say(f"[families] {m}: {time.perf_counter() - t1:.0f} s (compile included)")
    fk = jax.jit(jax.vmap(pols[0].kin.fk))
    pdmp = np.asarray(jax.vmap(lambda mdl: hybrid._towards(mdl.joint_affine, mdl.q_start, mdl.q_final_mean,
                                                           pols[0].config.exact_endpoint))(model_b))
    results = {}
    for fam in families:
        idx = [j for j, l in enumerate(labels) if l == fam]
        truth = np.concatenate([truths[j] for j in idx])
        goals = np.concatenate([goal_list[j] for j in idx])
        eq, eg, nb = {}, {}, {}
        for m, (r, _) in outs.items():
            qm = np.concatenate([r.q[j] for j in idx])
            eq[m], nb[m] = rms_deg(qm, truth), beyond(qm, lo, hi)
            eg[m] = np.concatenate([r.goal_error[j] for j in idx]) * 1e3
        for m, refs in (("mean_of_demos", demo_means), ("joint_pdmp", list(pdmp))):
            rq = np.concatenate([np.broadcast_to(refs[j], (num_goals, *refs[j].shape)) for j in idx])
            ee_end = np.asarray(fk(jnp.asarray(rq[:, -1], jnp.float32)))
            eq[m], nb[m] = rms_deg(rq, truth), beyond(rq, lo, hi)
            eg[m] = np.linalg.norm(ee_end - goals, axis=-1) * 1e3
        res = summarise(eq, eg, nb)
        ess = np.concatenate([outs["hybrid_residual"][1][j] for j in idx])  # (goals, updates)
        res["variant_ess"] = {"median_first_update": float(np.median(ess[:, 0])), "median_all": float(np.median(ess)),
                              "min": float(np.min(ess)), "of": args.rollouts}
        res["per_goal_E_q_deg"] = {m: v.tolist() for m, v in eq.items()}
        results[f"teacher_{fam}"] = res
        say(f"[{fam}] median E_q " + ", ".join(f"{m} {np.median(v):.2f}" for m, v in eq.items()))
    return results


def ablations(base: variants.ResidualSettings, updates: int) -> dict:
    b = dataclasses.replace(base, num_updates=updates)
    return {
        "abl_full": b,
        "abl_no_search": dataclasses.replace(b, residual=False),
        "abl_paper_weighting": dataclasses.replace(b, weighting="paper", temperature=3.0),
        "abl_limits_penalty": dataclasses.replace(b, limits="penalty"),
        "abl_no_limit_guard": dataclasses.replace(b, limit_gain=0.0),
        "abl_not_elitist": dataclasses.replace(b, elitist=False),
        "abl_step_mismatch": dataclasses.replace(b, mismatch="steps"),
        "abl_endpoint_reference": dataclasses.replace(b, reference="endpoint"),
        "abl_unbalanced_parts": dataclasses.replace(b, w_limits=0.0, w_smooth=0.0),
    }


def run_sawyer(args, vs, say) -> dict:
    robot = datasets.sawyer_robot()
    demos = datasets.sawyer_pouring(robot=robot)
    hyb = MethodSettings(num_updates=args.sawyer_hybrid_updates or args.sawyer_updates, num_rollouts=args.rollouts)
    pol = HybridPolicy.fit(demos, robot, settings=hyb)
    variants.register_variant("hybrid_residual_eval", dataclasses.replace(vs, num_updates=args.sawyer_updates))
    abl = ablations(vs, args.ablation_updates) if args.ablation_updates else {}
    for name, s in abl.items():
        variants.register_variant(name, s)
    methods = ("theta0", "joint_prior", "hybrid", "hybrid_residual_eval", *abl)
    r = leave_one_out(pol, demos, methods=methods, num_seeds=args.sawyer_seeds, progress=say)
    per = lambda m, s: np.array([np.mean(f["methods"][m][s]) for f in r["folds"]])  # noqa: E731
    maxg = lambda m: np.array([np.max(f["methods"][m]["E_g_mm"]) for f in r["folds"]])  # noqa: E731
    names = {"hybrid_residual_eval": "hybrid_residual"}
    ms = ("theta0", "joint_prior", "hybrid", "hybrid_residual_eval", "mean_of_demos", "joint_pdmp")
    eq = {names.get(m, m): per(m, "E_q_deg") for m in ms}
    eg = {names.get(m, m): maxg(m) for m in ms}
    nb = {names.get(m, m): per(m, "samples_beyond_limits") * args.sawyer_seeds for m in ms}
    out = summarise(eq, eg, nb)
    out["stretch_variant_median_le_joint_pdmp"] = bool(np.median(eq["hybrid_residual"]) <= np.median(eq["joint_pdmp"]))
    out["per_fold_E_q_deg"] = {m: v.tolist() for m, v in eq.items()}
    out["timing"] = r["timing"]
    if abl:
        jp = eq["joint_prior"]
        best = np.min(np.stack([eq[b] for b in BASELINES]), axis=0)
        out["ablation"] = {}
        for name in abl:
            e = per(name, "E_q_deg")
            out["ablation"][name] = {"median_E_q_deg": float(np.median(e)),
                                     "frac_le_best_baseline": float(np.mean(e <= best + 1e-6)),
                                     "frac_strictly_better_than_joint_prior": float(np.mean(e < jp - 1e-6)),
                                     "median_gain_vs_joint_prior_deg": float(np.median(jp - e)),
                                     "max_E_g_mm": float(np.max(maxg(name))),
                                     "samples_beyond_limits": int(np.sum(per(name, "samples_beyond_limits")
                                                                         * args.sawyer_seeds)),
                                     "median_cost_ratio": float(np.median(per(name, "cost_ratio")))}
    return out


def markdown(doc: dict) -> str:
    a = doc["args"]
    lines = ["# Comparators, `hybrid_residual` and `fusion`", "",
             f"Settings of `hybrid_residual` (one for all): `{doc['variant_settings']}`; the update count is "
             f"{a['family_updates']} on the teacher families and {a['sawyer_updates']} on the Sawyer set "
             f"(`hybrid`: {a['family_updates']} and {a.get('sawyer_hybrid_updates') or a['sawyer_updates']}; "
             f"H = {a['rollouts']}; one run per goal, {a['sawyer_seeds']} seed(s) per Sawyer fold).", "",
             "Median joint RMS to the ground truth [deg] (RMS over samples and joints):", "",
             "| set | n | " + " | ".join(COLUMNS) + " | variant <= best of theta0/joint_prior/mean | variant < joint_prior | "
             "median gain vs joint_prior [deg] | hybrid <= best | max E_g variant [mm] | beyond-limit samples (variant) |",
             "|---|---|" + "---|" * (len(COLUMNS) + 6)]
    for name, r in doc["results"].items():
        med = r["median_E_q_deg"]
        hb = r.get("frac_hybrid_le_best_baseline")
        lines.append(f"| {name} | {r['num']} | " + " | ".join(f"{med[m]:.2f}" for m in COLUMNS)
                     + f" | {r['frac_variant_le_best_baseline']:.2f} | {r['frac_variant_strictly_better_than_joint_prior']:.2f}"
                     f" | {r['median_gain_vs_joint_prior_deg']:.3f} | {hb:.2f} | {r['max_E_g_mm']['hybrid_residual']:.3f}"
                     f" | {r['samples_beyond_limits']['hybrid_residual']} |")
    lines += ["", "Goal error max [mm] and beyond-limit samples per method:", "",
              "| set | " + " | ".join(COLUMNS) + " |", "|---|" + "---|" * len(COLUMNS)]
    for name, r in doc["results"].items():
        lines.append(f"| {name} | " + " | ".join(f"{r['max_E_g_mm'][m]:.2f} / {r['samples_beyond_limits'][m]}"
                                                 for m in COLUMNS) + " |")
    fus = {n: r for n, r in doc["results"].items() if "frac_fusion_le_best_reference" in r}
    if fus:
        lines += ["", "`fusion` against the best reference per goal (theta0, joint_prior, mean of the demos, joint pDMP):", "",
                  "| set | n | fusion median E_q [deg] | fusion <= best reference | fusion goal <= 1 mm | beyond-limit samples |",
                  "|---|---|---|---|---|---|"]
        for n, r in fus.items():
            lines.append(f"| {n} | {r['num']} | {r['median_E_q_deg']['fusion']:.2f} | {r['frac_fusion_le_best_reference']:.2f} | "
                         f"{r['frac_fusion_goal_le_1mm']:.2f} | {r['samples_beyond_limits']['fusion']} |")
    ess = {n: r["variant_ess"] for n, r in doc["results"].items() if "variant_ess" in r}
    if ess:
        lines += ["", "ESS of the variant's weights (of H): " + "; ".join(
            f"{n}: first update {e['median_first_update']:.1f}, all updates median {e['median_all']:.1f}, min {e['min']:.1f}"
            for n, e in ess.items())]
    saw = doc["results"].get("sawyer_loo", {})
    if "ablation" in saw:
        lines += ["", f"Ablation on the Sawyer leave-one-out ({a['ablation_updates']} updates each, "
                  f"{a['sawyer_seeds']} seed(s)):", "",
                  "| ablation | median E_q [deg] | <= best baseline | < joint_prior | median gain [deg] | max E_g [mm] "
                  "| beyond-limit samples | median J/J(0) |", "|---|---|---|---|---|---|---|---|"]
        for n, r in saw["ablation"].items():
            lines.append(f"| {n} | {r['median_E_q_deg']:.2f} | {r['frac_le_best_baseline']:.2f} | "
                         f"{r['frac_strictly_better_than_joint_prior']:.2f} | {r['median_gain_vs_joint_prior_deg']:.3f} | "
                         f"{r['max_E_g_mm']:.3f} | {r['samples_beyond_limits']} | {r['median_cost_ratio']:.3f} |")
    return "\n".join(lines) + "\n"


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--out", default="docs/results")
    ap.add_argument("--families", default=",".join(FAMILIES))
    ap.add_argument("--sets", type=int, default=3)
    ap.add_argument("--goals-per-set", type=int, default=34)
    ap.add_argument("--num-demos", type=int, default=6)
    ap.add_argument("--num-steps", type=int, default=100)
    ap.add_argument("--family-updates", type=int, default=30)
    ap.add_argument("--sawyer-updates", type=int, default=250)
    ap.add_argument("--sawyer-hybrid-updates", type=int, default=0, help="updates of `hybrid` (default: --sawyer-updates)")
    ap.add_argument("--sawyer-seeds", type=int, default=1)
    ap.add_argument("--ablation-updates", type=int, default=50)
    ap.add_argument("--rollouts", type=int, default=32)
    ap.add_argument("--skip-sawyer", action="store_true")
    ap.add_argument("--compare-branches", action="store_true",
                    help="families: also hybrid_residual with method.branches=false (started from joint_prior)")
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--tag", default="", help="write variants_eval_<tag>.json (parts run in parallel)")
    ap.add_argument("--merge", nargs="*", default=None, help="merge these part JSONs into variants_eval.json/.md")
    args = ap.parse_args(argv)
    out = Path(args.out)
    if args.merge is not None:
        docs = [json.loads(Path(f).read_text()) for f in args.merge]
        doc = dict(docs[0])
        doc["args"] = {**docs[0]["args"], **{k: v for d in docs[1:] for k, v in d["args"].items()
                                               if k in ("sawyer_updates", "sawyer_hybrid_updates", "sawyer_seeds", "ablation_updates")
                                               and "sawyer_loo" in d["results"]}}
        doc["results"] = {k: v for d in docs for k, v in d["results"].items()}
        doc["wall_s"] = {f: d["wall_s"] for f, d in zip(args.merge, docs)}
        (out / "variants_eval.json").write_text(json.dumps(doc, indent=1))
        (out / "variants_eval.md").write_text(markdown(doc))
        print(markdown(doc))
        return
    if args.quick:
        args.sets, args.goals_per_set, args.num_steps, args.family_updates = 1, 4, 60, 5
        args.sawyer_updates, args.ablation_updates = 5, 0
    vs = variants.DEFAULT_SETTINGS
    out.mkdir(parents=True, exist_ok=True)
    say = lambda s: print(s, flush=True)  # noqa: E731
    results = {}
    robot = coman()
    t0 = time.perf_counter()
    fams = [f for f in args.families.split(",") if f]
    if fams:
        results.update(run_families(robot, fams, args, dataclasses.replace(vs, num_updates=args.family_updates), say))
    if not args.skip_sawyer:
        results["sawyer_loo"] = run_sawyer(args, vs, say)
    doc = {"args": vars(args), "variant_settings": dataclasses.asdict(vs), "results": results,
           "wall_s": time.perf_counter() - t0, "device": str(jax.devices()[0])}
    name = f"variants_eval_{args.tag}" if args.tag else "variants_eval"
    (out / f"{name}.json").write_text(json.dumps(doc, indent=1))
    (out / f"{name}.md").write_text(markdown(doc))
    print(markdown(doc))


if __name__ == "__main__":
    main()
