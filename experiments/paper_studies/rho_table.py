"""The D floor rho swept on both paper goals, from ``jaxhybrid sweep`` results.

    jaxhybrid sweep [task=striking] 'sweep.d_floor=[1e-4,1e-3,1e-2,1e-1]' 'sweep.seeds=[0,1,2,3,4]' hydra.run.dir=DIR
    python experiments/paper_studies/rho_table.py DIR [DIR ...] --out docs/results/rho_sweep.md

For each task folder: the hybrid's joint RMS to the teacher (degrees; mean +- std over seeds), its
final/initial cost and the effective sample size of the last update per (rho, goal), next to the
rho-independent references theta0 and joint_prior computed here for the same goals and teacher.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import jax
import numpy as np

from jaxhybrid._files import atomic_write


def references(settings: dict, goals: np.ndarray) -> dict:
    """E_q (deg) of theta0 and joint_prior for ``goals`` with the sweep's own robot, demos and policy."""
    from jaxhybrid import cli
    from jaxhybrid.paper.teacher import coman_teacher

    robot = cli.make_robot(settings)
    demos = cli.make_demos(settings, robot)
    policy = cli.make_policy(settings, robot, demos)
    task = settings["task"]
    teacher = coman_teacher(robot, task["name"], duration=float(task["tau"] or 7.0), num_steps=int(task["num_steps"]))
    truth = np.stack([teacher.demonstrate(g)[2] for g in goals])
    out = {}
    for m in ("theta0", "joint_prior"):
        res = policy.adapt(goals, jax.random.key(0), method=m)
        out[m] = np.degrees(np.sqrt(np.mean((np.asarray(res.q) - truth) ** 2, axis=(-2, -1)))).tolist()
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("folders", nargs="+")
    ap.add_argument("--out", default="docs/results/rho_sweep.md")
    args = ap.parse_args(argv)
    lines, data = [], {}
    for folder in args.folders:
        res = json.loads((Path(folder) / "results.json").read_text())
        settings, rows = res["settings"], res["rows"]
        goals = np.unique(np.asarray([r["goal"] for r in rows], float), axis=0)
        goals = np.asarray(sorted(goals.tolist(), key=lambda g: -g[0]))
        refs = references(settings, goals)
        task = settings["task"]["name"]
        data[task] = {"references_E_q_deg": refs, "goals": goals.tolist(), "rows": rows, "timing": res.get("timing")}
        lines += [f"### {task}: hybrid (eq. 15, paper settings, {settings['optimizer']['num_updates']} updates, "
                  f"{len({r['seed'] for r in rows})} seeds) against the D floor rho", "",
                  "| rho | " + " | ".join(f"goal {np.round(g, 2).tolist()}: E_q deg / J final/initial / ESS last"
                                         for g in goals) + " |", "|---|" + "---|" * len(goals)]
        for rho in sorted({r["d_floor"] for r in rows}):
            cells = []
            for g in goals:
                sel = [r for r in rows if r["d_floor"] == rho and np.allclose(r["goal"], g)]
                eq = np.array([r["joint_rms_deg"] for r in sel])
                ratio = np.array([r["final_cost"] / r["initial_cost"] for r in sel])
                ess = np.array([r["ess_last"] for r in sel])
                cells.append(f"{eq.mean():.2f} +- {eq.std():.2f} / {ratio.mean():.2f} / {ess.mean():.2f}")
            lines.append(f"| {rho:g} | " + " | ".join(cells) + " |")
        for m, v in refs.items():
            lines.append(f"| {m} (no search, rho-free) | " + " | ".join(f"{x:.2f}" for x in v) + " |")
        lines.append("")
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    with atomic_write(out) as tmp:
        tmp.write_text("\n".join(lines))
    with atomic_write(out.with_suffix(".json")) as tmp:
        tmp.write_text(json.dumps(data, indent=1, default=float))
    print("\n".join(lines))


if __name__ == "__main__":
    main()
