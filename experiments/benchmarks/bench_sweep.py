"""One sweep two ways: ``jaxhybrid sweep`` (one vmapped call) against a hydra multirun of ``jaxhybrid run``.

    python experiments/benchmarks/bench_sweep.py [--updates 20] [--num-steps 200] [--out results/bench_sweep_cpu.json]

The same sweep - c in {1, 3, 10} x seeds {0, 1} x both paper goals (hand-shake on COMAN, the
scripted teacher), ``--updates`` updates of H = 32 rollouts - is run as

* ``jaxhybrid run -m optimizer.c=1,3,10 seed=0,1`` (one run per goal: ``optimizer.num_runs=1``;
  gradient, CMA-ES and figures off), six hydra jobs that each fit, compile and run their own search;
* ``jaxhybrid sweep sweep.c=[1,3,10] sweep.seeds=[0,1]``: 12 combinations in one compiled call.

Both are timed as whole commands (wall, from a fresh process each) in the same session, one after
the other; compile times come from their own records (``metrics.json`` ``timing.*.compile_s`` of
every job; ``results.json`` ``timing.compile_s``). Each command gets its own empty persistent
compile cache (``$JAXHYBRID_CACHE_DIR``; the command line caches compiled programs by default), so
the first pass is cold and neither reuses the other's programs; the multirun's later jobs do reuse
its earlier jobs' cache entries, as a user's multirun would. ``--warm`` runs both a second time on
their now-filled caches. Writes a JSON with the machine, the versions and both sets of final costs.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
REPO = HERE.parents[1]


def _run(args, cwd, cache):
    env = dict(os.environ, MPLBACKEND="Agg", PYTHONPATH=str(REPO), JAXHYBRID_CACHE_DIR=str(cache))
    t0 = time.perf_counter()
    res = subprocess.run([sys.executable, "-m", "jaxhybrid.cli", *args], cwd=cwd, env=env, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if res.returncode != 0:
        raise SystemExit(f"{' '.join(args[:3])} failed:\n{res.stderr[-4000:]}")
    return wall


def _machine() -> dict:
    cpu = ""
    try:
        cpu = next(line.split(":", 1)[1].strip() for line in Path("/proc/cpuinfo").read_text().splitlines()
                   if line.startswith("model name"))
    except (OSError, StopIteration):
        pass
    return {"cpu": cpu or platform.processor(), "cores": os.cpu_count(), "load_average_at_start": os.getloadavg(),
            "platform": platform.platform(), "python": platform.python_version()}


def _pass(common, work, label) -> dict:
    """Both commands once, each on its own compile cache (empty on the first pass)."""
    out = {}
    sweep_dir = work / f"sweep_{label}"
    wall = _run(["sweep", *common, "sweep.c=[1,3,10]", "sweep.seeds=[0,1]", f"hydra.run.dir={sweep_dir}"], work,
                work / "cache_sweep")
    res = json.loads((sweep_dir / "results.json").read_text())
    out["sweep"] = {"wall_s": wall, "compile_s": res["timing"]["compile_s"], "run_s": res["timing"]["run_s"],
                    "combinations": res["timing"]["combinations"], "rollouts": res["timing"]["rollouts"],
                    "compiled_calls": res["timing"]["calls"],
                    "final_cost": {f"c={r['c']:g} seed={r['seed']} goal={r['goal']}": r["final_cost"] for r in res["rows"]}}
    print(f"[{label}] sweep: {wall:.1f} s wall, compile {res['timing']['compile_s']:.1f} s, "
          f"run {res['timing']['run_s']:.2f} s", flush=True)
    mr_dir = work / f"multirun_{label}"
    wall = _run(["run", "-m", *common, "optimizer.num_runs=1", "gradient.enabled=false", "cmaes.enabled=false",
                 "figures=false", "optimizer.c=1,3,10", "seed=0,1", f"hydra.sweep.dir={mr_dir}"], work,
                work / "cache_multirun")
    jobs = [json.loads(m.read_text()) for m in sorted(mr_dir.glob("*/metrics.json"))]
    if len(jobs) != 6:
        raise SystemExit(f"expected 6 finished jobs in {mr_dir}, found {len(jobs)}")
    compile_s = sum(sum(t.get("compile_s", 0.0) for t in j["timing"].values() if isinstance(t, dict)) for j in jobs)
    search_compile = sum(j["timing"]["search"]["compile_s"] for j in jobs)
    out["multirun"] = {
        "wall_s": wall, "compile_s": compile_s, "search_compile_s": search_compile,
        "search_run_s": sum(j["timing"]["search"]["wall_s"] for j in jobs),
        "jobs": len(jobs), "rollouts": sum(j["timing"]["search"]["rollouts"] for j in jobs),
        "job_total_wall_s": [j.get("total_wall_s") for j in jobs],
        "final_cost": {f"c={j['settings']['optimizer']['c']:g} seed={j['settings']['seed']} goal={g['goal']}":
                       g["hybrid"]["final_cost"]["mean"] for j in jobs for g in j["goals"].values()}}
    print(f"[{label}] multirun: {wall:.1f} s wall, compile {compile_s:.1f} s (search {search_compile:.1f} s) "
          f"over {len(jobs)} jobs", flush=True)
    out["speedup_wall"] = out["multirun"]["wall_s"] / out["sweep"]["wall_s"]
    return out


def main(argv=None) -> dict:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--updates", type=int, default=20)
    p.add_argument("--num-steps", type=int, default=200)
    p.add_argument("--out", default=str(HERE / "results" / "bench_sweep_cpu.json"))
    p.add_argument("--warm", action="store_true", help="run both a second time on their filled compile caches")
    a = p.parse_args(argv)
    common = [f"optimizer.num_updates={a.updates}", f"optimizer.chunk={a.updates}", f"task.num_steps={a.num_steps}"]
    work = Path(tempfile.mkdtemp(prefix="bench_sweep_"))
    from jaxhybrid.paper.experiment import versions

    result = {"machine": _machine(), "versions": versions(),
              "sweep_settings": {"c": [1, 3, 10], "seeds": [0, 1], "goals": "the two paper goals",
                                 "num_updates": a.updates, "num_rollouts": 32, "task.num_steps": a.num_steps},
              "note": ("whole-command wall times from fresh processes, run one after the other in one session "
                       "on a shared machine; the multirun's jobs also run the theta = 0 baseline and the final "
                       "evaluation, the sweep only the final rollout per combination")}

    for label in ("cold", "warm") if a.warm else ("cold",):
        result[label] = _pass(common, work, label)
        print(f"{label}: wall speed-up of the batched sweep {result[label]['speedup_wall']:.1f}x")
    result["compile_cache_files"] = {k: sum(1 for _ in (work / f"cache_{k}").rglob("*")) if (work / f"cache_{k}").exists()
                                     else 0 for k in ("sweep", "multirun")}
    out = Path(a.out)
    from jaxhybrid._files import atomic_write

    with atomic_write(out) as tmp:
        tmp.write_text(json.dumps(result, indent=2) + "\n")
    print(f"written {out}")
    return result


if __name__ == "__main__":
    main()
