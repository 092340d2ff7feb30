"""The striking task with 4, 8 and 12 GMM states and phase decay alpha 4, 8 and 16.

For every (K, alpha) both probabilistic DMPs are refitted on the same 4 teacher demonstrations;
every method then adapts to both paper goals, ``--seeds`` runs each (one batched call per method).
Score: joint RMS to the teacher's own motion towards that goal (degrees, RMS over samples and
joints), goal error (mm) and samples beyond the joint limits. Writes ``striking_table.json`` and
``striking_table.md``.

    python experiments/paper_studies/striking_table.py --out docs/results        # paper settings
    python experiments/paper_studies/striking_table.py --updates 20 --seeds 1    # smoke run
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import jax
import numpy as np

import jaxhybrid  # noqa: F401  (registers the variants)
from jaxhybrid.demos.demonstrations import make_demonstrations
from jaxhybrid._files import atomic_write
from jaxhybrid.methods.registry import MethodSettings
from jaxhybrid.paper.coman import COMAN_GOALS, coman
from jaxhybrid.paper.teacher import coman_teacher
from jaxhybrid.app.policy import HybridPolicy

METHODS = ("theta0", "joint_prior", "joint_dmp0", "hybrid", "hybrid_residual")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="docs/results")
    ap.add_argument("--states", type=int, nargs="+", default=[4, 8, 12])
    ap.add_argument("--alphas", type=float, nargs="+", default=[4.0, 8.0, 16.0])
    ap.add_argument("--updates", type=int, default=250)
    ap.add_argument("--seeds", type=int, default=5)
    args = ap.parse_args(argv)

    robot = coman()
    teacher = coman_teacher(robot, "striking", duration=7.0, num_steps=700)
    t, x, q, _ = teacher.demonstrations([0.25, -0.20, 0.15], 4, spread=0.04, seed=0)
    demos = make_demonstrations(list(t), list(x), list(q))
    goals = np.asarray(COMAN_GOALS, float).reshape(-1, 3)
    truth = np.stack([teacher.demonstrate(g)[2] for g in goals])  # (G, N, D)
    lo, hi = np.asarray(robot.lower), np.asarray(robot.upper)
    settings = MethodSettings(num_updates=args.updates)
    batch_goals = np.repeat(goals, args.seeds, axis=0)  # goal-major: (G * S, 3)
    def write(rows):
        result = {"task": "striking", "goals": goals.tolist(), "num_updates": args.updates, "num_seeds": args.seeds,
                  "demo_goal": [0.25, -0.20, 0.15], "rows": rows, "jax": jax.__version__, "device": str(jax.devices()[0])}
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        with atomic_write(out / "striking_table.json") as tmp:
            tmp.write_text(json.dumps(result, indent=2))
        lines = [f"Striking, {args.updates} updates, {args.seeds} seed(s) per goal: joint RMS to the teacher (deg, mean "
                 f"+- std over seeds), goal 0 = {goals[0].tolist()} / goal 1 = {goals[1].tolist()}", "",
                 "| K | alpha | " + " | ".join(METHODS) + " |", "|---|---|" + "---|" * len(METHODS)]
        for r in rows:
            cells = []
            for m in METHODS:
                v = r["methods"][m]
                cells.append(" / ".join(f"{a:.2f}" + (f"+-{s:.2f}" if s > 0 else "") for a, s in zip(v["E_q_deg_mean"], v["E_q_deg_std"])))
            lines.append(f"| {r['num_states']} | {r['alpha']:g} | " + " | ".join(cells) + " |")
        with atomic_write(out / "striking_table.md") as tmp:
            tmp.write_text("\n".join(lines) + "\n")
        return lines

    rows = []
    for k in args.states:
        for alpha in args.alphas:
            t0 = time.perf_counter()
            policy = HybridPolicy.fit(demos, robot, tau=7.0, q_start="robot", num_components=k,
                                      dmp_kwargs={"alpha": alpha})
            row = {"num_states": k, "alpha": alpha, "methods": {}}
            for name in METHODS:
                res = policy.adapt(batch_goals, jax.random.key(0), method=name, settings=settings)
                qq = np.asarray(res.q).reshape(len(goals), args.seeds, *res.q.shape[1:])
                eq = np.degrees(np.sqrt(np.mean((qq - truth[:, None]) ** 2, axis=(-2, -1))))  # (G, S)
                eg = np.asarray(res.goal_error).reshape(len(goals), args.seeds) * 1e3
                nb = np.sum(np.any((qq < lo - 1e-9) | (qq > hi + 1e-9), axis=-1), axis=-1)
                row["methods"][name] = {"E_q_deg_mean": eq.mean(1).tolist(), "E_q_deg_std": eq.std(1).tolist(),
                                        "E_g_mm_max": eg.max(1).tolist(), "samples_beyond_limits": nb.sum(1).tolist()}
            row["wall_s"] = time.perf_counter() - t0
            rows.append(row)
            print(f"K={k} alpha={alpha:g}: " + "  ".join(
                f"{m} {np.round(v['E_q_deg_mean'], 2).tolist()}" for m, v in row["methods"].items()), flush=True)
            lines = write(rows)  # after every row: a cut-short run keeps what it measured
    print("\n".join(lines))


if __name__ == "__main__":
    main()
